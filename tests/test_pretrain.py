"""The encoder build: multi-positive loss, captions, shipped (deduplicated fp16) format, gates, smoke build.

Unit tests use RCLIP-Tiny with random weights or hand-made features; ``test_smoke_build_end_to_end`` renders the
smoke data into a tmp dir and runs every stage for a few steps (~1-2 minutes on 2 shared cores).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from rclip_policy.encoders import CheckpointError, build_encoder, load_encoder, save_encoder
from rclip_policy.encoders import weights as weights_mod
from rclip_policy.encoders.checkpoint import read_full_state_dict
from rclip_policy.pretrain import gates as G
from rclip_policy.pretrain.clips import ACTIONS, all_instructions
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.cache import content_key
from rclip_policy.pretrain.scenes import SceneRecipe, state_caption
from rclip_policy.pretrain.train import (
    Caption,
    ClipPairStream,
    ClipSet,
    ClipStageConfig,
    SceneSet,
    as_additive,
    caption_positives,
    counterfactual,
    crop_positives,
    encode_text_fast,
    merge_caption_columns,
    multi_positive_contrastive_loss,
    object_crop,
    region_caption,
    sample_object_crops,
    scene_caption,
    train_clip_stage,
    unique_captions,
)

from fakes import SceneStateEncoder as FakeEncoder  # the shared fake (tests/fakes.py)

TINY = "random:RCLIP-Tiny"
K = len(OBJECTS)


# ------------------------------------------------------------------------------------------ multi-positive loss
def test_multi_positive_loss_equals_clip_loss_for_a_permutation():
    g = torch.Generator().manual_seed(0)
    img, txt = torch.randn(5, 8, generator=g), torch.randn(5, 8, generator=g)
    logits = 10.0 * F.normalize(img, dim=-1) @ F.normalize(txt, dim=-1).T
    target = torch.arange(5)
    clip = (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target)) / 2
    ours = multi_positive_contrastive_loss(img, txt, torch.eye(5, dtype=torch.bool), 10.0)
    torch.testing.assert_close(ours, clip)


def test_multi_positive_loss_by_hand():
    # 2 images, 2 captions: caption 0 is true of both images, caption 1 of none (a counterfactual).
    img = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    txt = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    pos = torch.tensor([[True, False], [True, False]])
    s = 2.0
    logits = s * img @ txt.T  # [[2, 0], [0, 2]]
    i2t = -(torch.log_softmax(logits, 1)[:, 0]).mean()
    t2i = -(torch.log_softmax(logits.T[0], 0)).mean()  # caption 0 only: uniform target over both images
    torch.testing.assert_close(multi_positive_contrastive_loss(img, txt, pos, s), (i2t + t2i) / 2)
    # a duplicated caption marked positive is not pushed away from its image (i2t target spread over both)
    dup = multi_positive_contrastive_loss(img, torch.cat([txt[:1], txt[:1]]), torch.ones(2, 2, dtype=torch.bool), s)
    p = torch.softmax(torch.tensor([2.0, 0.0]), 0)
    assert dup.item() == pytest.approx((np.log(2) - 0.5 * torch.log(p).sum().item()) / 2, abs=1e-6)
    with pytest.raises(ValueError, match="at least one positive"):
        multi_positive_contrastive_loss(img, txt, torch.tensor([[True, False], [False, False]]), s)


def test_loss_has_gradients():
    img = torch.randn(4, 6, requires_grad=True)
    txt = torch.randn(3, 6, requires_grad=True)
    pos = torch.tensor([[1, 0, 0], [1, 1, 0], [0, 0, 1], [0, 1, 1]], dtype=torch.bool)
    multi_positive_contrastive_loss(img, txt, pos, torch.tensor(5.0)).backward()
    assert img.grad.abs().sum() > 0 and txt.grad.abs().sum() > 0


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

def test_clip_stage_trains_with_crops():
    enc = build_encoder("clip", weights=TINY)
    rng = np.random.default_rng(0)
    scenes = SceneSet(rng.integers(0, 255, (12, 64, 64, 3), dtype=np.uint8),
                      np.full((12, 64, 64), 0b1111111, np.uint8), rng.random((12, K)) < 0.5)
    out = train_clip_stage(enc, scenes, ClipStageConfig(steps=2, batch_size=8, warmup=1, crop_share=0.25,
                                                        log_every=1), progress=False)
    assert out["steps"] == 2 and np.isfinite(out["last"]["loss"])
    cfg = ClipStageConfig(steps=1, batch_size=8, warmup=1, crop_share=0.5, crop_weights=(0,) * 4 + (1,) + (0,) * (K - 5),
                          crop_min_side=16, log_every=1)
    assert np.isfinite(train_clip_stage(enc, scenes, cfg, progress=False)["last"]["loss"])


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


def test_default_stage_configs_match_the_shipped_build_tags():
    """Adding a stage option must not make the shipped checkpoints look stale to ``encoders build``."""
    from dataclasses import replace

    from rclip_policy.pretrain.build import FULL_STAGE_CONFIGS, _cfg_tag, _tag_json

    shipped = json.loads((Path(weights_mod.__file__).parent.parent / "weights" / "clip-mini.json").read_text())
    tag = shipped["provenance"]["build_tag"]["cfg"]
    full = FULL_STAGE_CONFIGS["clip"]
    assert _tag_json(_cfg_tag(full)) == _tag_json(tag)
    assert _tag_json(_cfg_tag(replace(full, object_weights=(1.0,) * K))) != _tag_json(tag)
    assert _tag_json(_cfg_tag(ClipStageConfig())) != _tag_json(tag)  # the shipped build uses the crops


def test_encode_text_fast_matches_encode_text():
    enc = build_encoder("clip", weights=TINY)
    tok = enc.tokenize(["the microwave is open", "a photo of a kitchen: the light is off and an open cabinet", "x"])
    with torch.no_grad():
        torch.testing.assert_close(encode_text_fast(enc.model, tok), enc.model.encode_text(tok), atol=1e-5, rtol=0)


def test_clip_pair_stream_is_deterministic_and_has_distinct_instructions():
    rng = np.random.default_rng(0)
    n, t = 12, 8
    rgb = rng.integers(0, 255, (n, t, 8, 8, 3), dtype=np.uint8)
    rgb[:, :, 0, 0, 0] = np.arange(t)  # frame index readable from the pixels
    clips = ClipSet(rgb, np.ones((n, t, 8, 8), np.uint8), np.arange(n) % len(ACTIONS))
    stream = ClipPairStream(clips, steps=5, seed=3)
    b1, b2 = list(stream), list(ClipPairStream(clips, steps=5, seed=3))
    assert len(b1) == 5
    for x, y in zip(b1, b2):
        np.testing.assert_array_equal(x.rgb_t1, y.rgb_t1)
        assert x.instructions == y.instructions
    for b in b1:
        assert len(set(b.instructions)) == len(b.instructions) == 2 * len(ACTIONS)
        for i, instr in enumerate(b.instructions):
            f1, f2 = int(b.rgb_t1[i, 0, 0, 0]), int(b.rgb_t2[i, 0, 0, 0])
            forward = any(instr == a.forward for a in ACTIONS)
            assert (f1 < f2) if forward else (f1 > f2)


# ------------------------------------------------------------------------------------------ shipped format
def _rounded_copy(enc):
    """The encoder with its weights rounded to fp16 and back (what the shipped format stores)."""
    import copy

    out = copy.deepcopy(enc)
    with torch.no_grad():
        for t in out.state_dict().values():
            if t.is_floating_point():
                t.copy_(t.half().float())
    return out


def _trained_chain():
    from rclip_policy.encoders import robotic_from_alpha
    from rclip_policy.encoders.factory import make_encoder

    clip = build_encoder("clip", weights=TINY, seed=3)
    alpha = make_encoder("alpha", "alpha", _rounded_copy(clip).model, clip.backbone, clip.model_cfg)
    with torch.no_grad():
        g = torch.Generator().manual_seed(1)
        for p in alpha.model.visual.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.01)
    alpha.freeze()
    robotic = robotic_from_alpha(_rounded_copy(alpha), seed=5)
    with torch.no_grad():
        robotic.adapter.vit.proj.add_(0.05)
    return clip, alpha, robotic


def test_shipped_format_round_trip_and_dedup(tmp_path):
    clip, alpha, robotic = _trained_chain()
    c = save_encoder(clip, tmp_path / "clip-mini", storage_dtype=torch.float16)
    a = save_encoder(alpha, tmp_path / "alpha-mini", base=c, storage_dtype=torch.float16)
    r = save_encoder(robotic, tmp_path / "robotic-mini", base=a, storage_dtype=torch.float16)
    from safetensors import safe_open

    keys = {p.stem: list(safe_open(str(p), "pt").keys()) for p in (c, a, r)}
    assert all(k.startswith("model.visual.") for k in keys["alpha-mini"]) and "model.visual.conv1_alpha.weight" in keys["alpha-mini"]
    assert all(k.startswith("adapter.") for k in keys["robotic-mini"])
    assert a.stat().st_size < c.stat().st_size / 2 and r.stat().st_size < c.stat().st_size / 2
    cfg = json.loads(r.with_suffix(".json").read_text())
    assert cfg["base"]["file"] == "alpha-mini.safetensors" and cfg["storage_dtype"] == "float16"
    rgb = np.random.default_rng(0).integers(0, 255, (3, 40, 40, 3), dtype=np.uint8)
    mask = np.zeros((3, 40, 40), np.uint8)
    mask[:, 5:20, 10:30] = 1
    texts = ["open microwave", "switch on light", "turn on stove"]
    for name, src, path in (("clip", clip, c), ("alpha", alpha, a), ("robotic", robotic, r)):
        ref = _rounded_copy(src)
        loaded = build_encoder(name, weights=f"file:{path}")
        assert loaded.dtype == torch.float32
        torch.testing.assert_close(loaded.encode_image(rgb, mask), ref.encode_image(rgb, mask), rtol=0, atol=0)
        torch.testing.assert_close(loaded.encode_text_with_frames(texts, rgb, mask, rgb[::-1].copy(), mask),
                                   ref.encode_text_with_frames(texts, rgb, mask, rgb[::-1].copy(), mask),
                                   rtol=0, atol=0)
    full = read_full_state_dict(r)
    assert set(full) == set(robotic.state_dict())


def test_shipped_format_base_errors(tmp_path, monkeypatch):
    clip, alpha, _ = _trained_chain()
    c = save_encoder(clip, tmp_path / "clip-mini", storage_dtype=torch.float16)
    a = save_encoder(alpha, tmp_path / "alpha-mini", base=c, storage_dtype=torch.float16)
    monkeypatch.setattr(weights_mod, "WEIGHTS_DIR", tmp_path)
    assert weights_mod.weights_available("shipped:alpha-mini")
    assert build_encoder("alpha").kind == "alpha"  # through the registry's shipped: path
    # a retrained base invalidates the file built on it
    save_encoder(build_encoder("clip", weights=TINY, seed=9), c, storage_dtype=torch.float16)
    with pytest.raises(CheckpointError, match="different clip-mini"):
        load_encoder(a)
    for p in (c, c.with_suffix(".json")):
        p.unlink()
    assert not weights_mod.weights_available("shipped:alpha-mini")
    with pytest.raises(CheckpointError, match="missing beside it"):
        load_encoder(a)
    other = tmp_path / "elsewhere"
    other.mkdir()
    with pytest.raises(CheckpointError, match="same folder"):
        save_encoder(alpha, other / "x", base=a)


# ------------------------------------------------------------------------------------------------------ gates
def _synthetic_scenes(n: int = 6) -> SceneSet:
    rng = np.random.default_rng(0)
    states = rng.random((n, K)) < 0.5
    rgb = np.zeros((n, 16, 16, 3), np.uint8)
    rgb[:, 0, :K, 0] = states
    bits = np.zeros((n, 16, 16), np.uint8)
    for k in range(K):
        bits[:, :, k] |= np.uint8(1 << k)  # object k = column k (so the first row tells the fake which)
    return SceneSet(rgb, bits, states)


def test_zero_shot_and_naming_gates_on_synthetic_data():
    scenes = _synthetic_scenes()
    z = G.zero_shot_state_gate(FakeEncoder(), scenes)
    assert z["mean"] == 1.0 and z["failing"] == []
    z = G.zero_shot_state_gate(FakeEncoder(wrong_object=3), scenes)
    assert z["per_object"][OBJECTS[3].name] == 0.0 and z["failing"] == [OBJECTS[3].name]
    a = G.alpha_naming_gate(FakeEncoder(), scenes, min_pixels_at_128=1)
    assert a["masked"] == 1.0 and a["n_items"] == len(scenes) * K
    assert a["whole"] < 0.5  # a whole-image mask does not say which object is asked about
    assert "naming the masked object" in G.gates_markdown({"alpha_naming": a})


def test_spearman_rho():
    assert G.spearman_rho(np.arange(5), np.arange(5) ** 2) == pytest.approx(1.0)
    assert G.spearman_rho(np.arange(5), -np.arange(5.0)) == pytest.approx(-1.0)
    assert np.isnan(G.spearman_rho(np.arange(5), np.ones(5)))


def _synthetic_clips(n: int = 6, t: int = 4, size: int = 32) -> ClipSet:
    rng = np.random.default_rng(1)
    rgb = np.zeros((n, t, size, size, 3), np.uint8)
    for i in range(t):
        rgb[:, i] = rng.integers(0, 255, (n, 1, 1, 3)) if i == 0 else np.clip(rgb[:, i - 1].astype(int) + 40, 0, 255)
    mask = np.zeros((n, t, size, size), np.uint8)
    mask[:, :, 4:20, 4:20] = 1
    return ClipSet(rgb, mask, np.arange(n) % len(ACTIONS))


def test_robotic_gates_shapes_and_the_replacement_tie():
    clips = _synthetic_clips()
    enc = build_encoder("robotic", weights=TINY)
    r = G.robotic_gates(enc, clips)
    assert r["n_items"] == 2 * len(clips) and r["candidates"] == len(all_instructions())
    assert len(r["curves"]["forward"]) == clips.rgb.shape[1]
    # With the paper's replacement the forward and reverse instruction of an object become the same prompt
    # (their action tokens are replaced by the same order-free mean), so every choice ties with its twin.
    assert r["ties"] == r["n_items"] and r["choice"] <= 0.5
    # ... and a clip and its reverse get the same prompt, so exactly one of the two has its later frame closer.
    fwd, rev = r["by_direction"]["forward"]["later"], r["by_direction"]["reverse"]["later"]
    assert fwd + rev == pytest.approx(1.0) and r["later_closer"] == pytest.approx(0.5)
    # The additive variant keeps the verb: no exact ties.
    r_add = G.robotic_gates(as_additive(build_encoder("robotic", weights=TINY)), clips)
    assert r_add["ties"] == 0
    clip = build_encoder("clip", weights=TINY)
    for mode in ("last", "delta"):
        out = G.robotic_gates(clip, clips, image_mode=mode)
        assert 0 <= out["choice"] <= 1 and -1 <= out["spearman"] <= 1
    md = G.gates_markdown({"robotic": {"robotic": r, "clip": out}})
    assert "12-way choice" in md


# ------------------------------------------------------------------------------------------------ smoke build
def test_smoke_build_end_to_end(tmp_path):
    from rclip_policy.pretrain.build import BuildConfig, build_encoders, load_built

    cfg = BuildConfig(smoke=True, out=tmp_path / "weights", work=tmp_path / "work", data_root=tmp_path / "data",
                      threads=None)
    result = build_encoders(cfg, progress=False)
    paths = {k: Path(v) for k, v in result["paths"].items()}
    assert set(paths) == {"clip", "alpha", "robotic", "robotic-notriplet"}
    assert sum(result["sizes"].values()) < 40e6
    for name, path in paths.items():
        config = json.loads(path.with_suffix(".json").read_text())
        prov = config["provenance"]
        assert {"data", "seed", "commit", "stage_config", "train_seconds", "build_seconds"} <= set(prov)
        enc = build_encoder(name, weights=f"file:{path}")
        assert enc.kind == ("robotic" if name.startswith("robotic") else name) and not enc.training
        assert enc.encode_image(np.zeros((2, 64, 64, 3), np.uint8)).shape == (2, 256)
    assert "metrics" in json.loads(paths["clip"].with_suffix(".json").read_text())["provenance"]
    g = result["gates"]
    assert set(g["clip_zero_shot"]["per_object"]) == {o.name for o in OBJECTS}
    assert 0 <= g["alpha_naming"]["masked"] <= 1
    assert {"robotic", "robotic-notriplet", "clip (last)", "alpha (last-first)"} <= set(g["robotic"])
    assert Path(g["similarity_plot"]).is_file()
    # the stages' outputs chain: alpha on clip-mini, robotic on alpha-mini (stored as differences)
    assert json.loads(paths["robotic"].with_suffix(".json").read_text())["base"]["file"] == "alpha-mini.safetensors"
    # a finished build reruns without training, and without rewriting the checkpoints' JSON
    jsons = {name: path.with_suffix(".json").read_bytes() for name, path in paths.items()}
    again = build_encoders(BuildConfig(smoke=True, out=tmp_path / "weights", work=tmp_path / "work",
                                       data_root=tmp_path / "data", threads=None, gates=False), progress=False)
    assert again["seconds"]["clip"] < 5 and again["seconds"]["robotic"] < 5
    assert {name: path.with_suffix(".json").read_bytes() for name, path in paths.items()} == jsons
    assert load_built(paths["robotic"]).kind == "robotic"
    # the build rendered in 2 worker processes; one process finds the same content keys (nothing re-rendered)
    from rclip_policy.pretrain.data import render_pretraining_data

    before = sorted(p.name for p in (tmp_path / "data").iterdir())
    data = render_pretraining_data(tmp_path / "data", "smoke", progress=False, workers=1)
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == before
    assert data.scenes.name in before and data.heldout_clips.name in before
    # the build's camera jitter (default 0, the fixed benchmark camera) reaches the training scenes and clips;
    # the canonical held-out scenes keep the key of the default recipe whatever the jitter
    recipe = {k: json.loads((Path(f) / "manifest.json").read_text())["recipe"] for k, f in vars(data).items()}
    assert recipe["scenes"]["camera_jitter"] == 0.0 == cfg.camera_jitter
    assert recipe["clips"]["scene"]["camera_jitter"] == 0.0 == recipe["heldout_clips"]["scene"]["camera_jitter"]
    jittered = content_key({**asdict(SceneRecipe(image_size=64)), "n": 12, "seed": 1})
    assert not data.scenes.name.endswith(jittered)
    canonical = SceneRecipe(image_size=64, canonical=True)
    assert data.heldout_scenes.name.endswith(content_key({**asdict(canonical), "n": 8, "seed": 2}))



def test_clipset_of_tasks_and_select():
    """``ClipSet.load(exclude=...)`` drops a task's clips through these two."""
    actions = np.arange(len(ACTIONS))
    clips = ClipSet(np.zeros((len(actions), 2, 4, 4, 3), np.uint8), np.zeros((len(actions), 2, 4, 4), np.uint8),
                    actions, actions * 10)
    slug = ACTIONS[0].task.slug
    mine = clips.of_tasks([slug])
    assert mine.tolist() == [a.task.slug == slug for a in ACTIONS] and mine.any() and not mine.all()
    rest = clips.select(~mine)
    assert len(rest) == int((~mine).sum()) and rest.seed.tolist() == (actions[~mine] * 10).tolist()


def test_provenance_dirty_flag_ignores_the_weights_folder(tmp_path):
    """A build writes the shipped weights itself; only other tracked changes mark its provenance dirty."""
    import subprocess

    from rclip_policy.pretrain.build import _git_commit

    git = lambda *a: subprocess.run(["git", *a], cwd=tmp_path, check=True, capture_output=True)  # noqa: E731
    (tmp_path / "weights").mkdir()
    (tmp_path / "weights" / "w.json").write_text("{}")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    clean = _git_commit(tmp_path, tmp_path / "weights")
    assert len(clean["commit"]) == 40 and clean["dirty"] is False
    (tmp_path / "weights" / "w.json").write_text('{"new": 1}')
    assert _git_commit(tmp_path, tmp_path / "weights")["dirty"] is False
    (tmp_path / "code.py").write_text("x = 2\n")
    assert _git_commit(tmp_path, tmp_path / "weights")["dirty"] is True
