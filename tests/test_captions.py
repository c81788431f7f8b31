"""The encoder build's captions and crops: which captions are positives of which image (scene, region and crop
captions, counterfactuals), caption object weights, merged caption columns, and object crops.
"""

from __future__ import annotations

import numpy as np

from rclip_policy.pretrain.captions import (Caption, caption_positives, counterfactual, merge_caption_columns,
                                            region_caption, scene_caption, unique_captions)
from rclip_policy.pretrain.crops import crop_positives, object_crop, sample_object_crops
from rclip_policy.pretrain.datasets import SceneSet
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.scenes import state_caption

K = len(OBJECTS)


# --------------------------------------------------------------------------------------------------- captions
def test_captions_positives_and_counterfactuals():
    rng = np.random.default_rng(0)
    states = rng.random((40, K)) < 0.5
    for j in range(40):
        c = scene_caption(states[j], rng, p_single=0.5)
        assert caption_positives([c], states[j:j + 1], np.array([-1]))[0, 0]  # true of its own image
        cf = counterfactual(c, rng)
        assert cf is not None and not caption_positives([cf], states[j:j + 1], np.array([-1]))[0, 0]
        assert sum(a != b for a, b in zip(c.clauses, cf.clauses)) == 1
    single = Caption(state_caption(0, True), ((0, True),))
    pos = caption_positives([single], states, np.full(40, -1))[:, 0]
    np.testing.assert_array_equal(pos, states[:, 0])
    assert counterfactual(single, rng).text == state_caption(0, False)
    # region captions are about the masked object only; whole-image samples are not their positives
    r = region_caption(2, True, np.random.default_rng(1))
    regions = np.array([2, 2, 3, -1])
    st = np.ones((4, K), bool)
    st[1, 2] = False
    expect = [True, r.clauses[0][1] is None, False, False]
    assert caption_positives([r], st, regions)[:, 0].tolist() == expect


def test_scene_caption_object_weights():
    states = np.random.default_rng(0).random((300, K)) < 0.5
    named = lambda c: {k for k, _ in c.clauses}  # noqa: E731
    # None: uniform, every object gets named
    caps = [scene_caption(s, np.random.default_rng(i)) for i, s in enumerate(states)]
    assert set().union(*map(named, caps)) == set(range(K))
    # all weight on one object (light): every single-object caption is about it; zero weight: never named
    w = [0.0] * K
    w[4] = 1.0
    for i, s in enumerate(states):
        c = scene_caption(s, np.random.default_rng(i), p_single=1.0, object_weights=w)
        assert named(c) == {4} and caption_positives([c], s[None], np.array([-1]))[0, 0]
    w = [1.0] * K
    w[0] = 0.0
    caps = [scene_caption(s, np.random.default_rng(i), max_clauses=3, object_weights=w) for i, s in enumerate(states)]
    assert 0 not in set().union(*map(named, caps))
    # weight 4 on the light: it is named about 4/10 of the time in single captions (binomial, n = 300)
    w = [1.0] * K
    w[4] = 4.0
    share = np.mean([named(scene_caption(s, np.random.default_rng(i), p_single=1.0, object_weights=w)) == {4}
                     for i, s in enumerate(states)])
    assert abs(share - 0.4) < 0.1


def test_object_crop_and_crop_positives():
    rgb = np.zeros((128, 128, 3), np.uint8)
    mask = np.zeros((128, 128), np.uint8)
    mask[60:66, 50:56] = 1  # a 6x6 object: window max(32, 3*5+3) = 32 px, upsampled to the model size
    rgb[60:66, 50:56] = 255
    view = object_crop(rgb, mask, np.random.default_rng(0), 96)
    assert view.shape == (96, 96, 3) and view.dtype == np.uint8
    assert 0.02 < (view > 128).mean() < 0.06  # the 6x6 white patch is (6/32)^2 = 3.5% of the window
    tight = object_crop(rgb, mask, np.random.default_rng(0), 96, min_side=16)  # window max(16, 18) = 18 px
    assert 0.08 < (tight > 128).mean() < 0.14  # (6/18)^2 = 11%
    assert object_crop(rgb, np.zeros_like(mask), np.random.default_rng(0), 96) is None
    states = np.zeros((2, K), bool)
    states[0, 4] = True
    caps = [Caption(state_caption(4, True), ((4, True),)), Caption(state_caption(4, False), ((4, False),)),
            Caption("the light is on and the microwave is open", ((4, True), (0, True))),
            Caption("the light", ((4, None),))]
    pos = crop_positives(caps, [4, 4], states)
    # only single-object, stated, true captions about the cropped object are positives
    assert pos.tolist() == [[True, False, False, False], [False, True, False, False]]


def test_same_text_as_whole_image_and_region_caption_keeps_both_positives():
    """Stage 2 can draw "the light is on" as a scene's caption and as the light region's: one text column,
    positive for both images (keeping only one meaning left the other image without a positive)."""
    whole = Caption(state_caption(4, True), ((4, True),))
    region = Caption(state_caption(4, True), ((4, True),), 4)
    caps = unique_captions([whole, region, Caption(state_caption(4, False), ((4, False),), 4), whole])
    assert len(caps) == 3
    states = np.zeros((2, K), bool)
    states[:, 4] = True
    texts, pos = merge_caption_columns(caps, caption_positives(caps, states, np.array([-1, 4])))
    assert texts == [state_caption(4, True), state_caption(4, False)]
    assert pos.tolist() == [[True, False], [True, False]]


def test_sample_object_crops_follows_the_weights():
    rng = np.random.default_rng(0)
    scenes = SceneSet(rng.integers(0, 255, (6, 64, 64, 3), dtype=np.uint8),
                      np.full((6, 64, 64), 0b1111111, np.uint8), rng.random((6, K)) < 0.5)
    only_light = (0,) * 4 + (1,) + (0,) * (K - 5)
    views, objs, rows, caps = sample_object_crops(scenes, 5, np.random.default_rng(1), 32, only_light, 16)
    assert objs == [4] * 5 and len(views) == 5 and views[0].shape == (32, 32, 3) and rows.shape == (5, K)
    assert [c.text for c in caps] == [state_caption(4, bool(r[4])) for r in rows]
    _, uniform, _, _ = sample_object_crops(scenes, 40, np.random.default_rng(1), 32)
    assert len(set(uniform)) == K
