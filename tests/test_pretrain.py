"""The encoder build: multi-positive loss, captions, the training loop, build tags, shipped (deduplicated fp16)
format, gates, probes, smoke build.

Unit tests use RCLIP-Tiny with random weights or hand-made features; ``test_smoke_build_end_to_end`` (slow) renders
the smoke data into a tmp dir and runs every stage for a few steps (66-142 s measured on 2 shared cores).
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
from rclip_policy.pretrain.cache import content_key
from rclip_policy.pretrain.captions import (
    Caption,
    caption_positives,
    counterfactual,
    merge_caption_columns,
    region_caption,
    scene_caption,
    unique_captions,
)
from rclip_policy.pretrain.clips import ACTIONS, all_instructions
from rclip_policy.pretrain.crops import crop_positives, object_crop, sample_object_crops
from rclip_policy.pretrain.datasets import ClipSet, SceneSet
from rclip_policy.encoders.loop import LoopConfig, TrainingStateError, tag_changes, train_loop, warmup_cosine
from rclip_policy.pretrain.losses import multi_positive_contrastive_loss
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.scenes import SceneRecipe, state_caption
from rclip_policy.pretrain.stage1_clip import ClipStageConfig, train_clip_stage
from rclip_policy.pretrain.stage3_robotic import ClipPairStream, RoboticStageConfig, fresh_robotic
from rclip_policy.pretrain.towers import encode_text_fast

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

def _tiny_scenes(n: int) -> SceneSet:
    rng = np.random.default_rng(0)
    return SceneSet(rng.integers(0, 255, (n, 64, 64, 3), dtype=np.uint8), np.full((n, 64, 64), 0b1111111, np.uint8),
                    rng.random((n, K)) < 0.5)


def test_clip_stage_with_crops_lowers_the_loss_on_a_fixed_problem():
    """8 scenes, every one in every batch: the loss over all 2K state captions (fixed scale) must go down."""
    torch.set_num_threads(1)
    enc = build_encoder("clip", weights=TINY)
    scenes = _tiny_scenes(8)
    caps = [Caption(state_caption(k, s), ((k, s),)) for k in range(K) for s in (True, False)]
    pos = torch.from_numpy(caption_positives(caps, scenes.states, np.full(len(scenes), -1)))

    def loss() -> float:
        img, txt = enc.encode_image(scenes.rgb), enc.encode_text([c.text for c in caps])
        return multi_positive_contrastive_loss(img, txt, pos, 10.0).item()

    before = loss()
    cfg = ClipStageConfig(steps=30, batch_size=8, lr=2e-3, warmup=1, p_single=1.0, crop_share=0.25, log_every=10)
    out = train_clip_stage(enc, scenes, cfg, progress=False)
    assert out["steps"] == 30 and [r["step"] for r in out["history"]] == [10, 20, 30]
    assert loss() < 0.95 * before
    assert not enc.training and not any(p.requires_grad for p in enc.parameters())  # frozen again


def test_clip_stage_is_deterministic_and_the_crop_weights_reach_it():
    scenes = _tiny_scenes(12)
    only_light = (0,) * 4 + (1,) + (0,) * (K - 5)

    def losses(crop_weights) -> list[float]:
        cfg = ClipStageConfig(steps=2, batch_size=8, warmup=1, crop_share=0.5, crop_weights=crop_weights,
                              crop_min_side=16, log_every=1)
        hist = train_clip_stage(build_encoder("clip", weights=TINY), scenes, cfg, progress=False)["history"]
        return [r["loss"] for r in hist]

    light = losses(only_light)
    assert light == losses(only_light)
    assert light != losses(None)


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


def _shipped_json(name: str) -> dict:
    return json.loads((weights_mod.WEIGHTS_DIR / f"{name}.json").read_text())


def test_default_build_finds_the_shipped_checkpoints_up_to_date():
    """The build's staleness inputs for the default config (data folders, base checkpoints, every stage setting
    including defaults) are those the shipped checkpoints were built from: ``rclip-bench encoders build`` on the
    shipped weights trains nothing (checked without rendering: the folder names are computed, not made)."""
    from dataclasses import replace

    from rclip_policy.pretrain.config import SHIPPED_NAMES, BuildConfig
    from rclip_policy.pretrain.data import pretraining_data_folders
    from rclip_policy.pretrain.presets import FULL_STAGE_CONFIGS
    from rclip_policy.pretrain.tags import cfg_tag, stage_tag, tag_json, up_to_date

    cfg = BuildConfig().resolved()
    assert cfg.out.resolve() == weights_mod.WEIGHTS_DIR.resolve()
    data = pretraining_data_folders(cfg.data_root, "full", camera_jitter=cfg.camera_jitter)
    for name, shipped in SHIPPED_NAMES.items():
        tag = stage_tag(name, cfg, data)
        assert tag_json(tag) == tag_json(_shipped_json(shipped)["provenance"]["build_tag"]), name
        assert up_to_date(cfg.out / shipped, tag), name
    # a changed setting, seed or input is a different tag
    tag = _shipped_json("clip-mini")["provenance"]["build_tag"]["cfg"]
    full = FULL_STAGE_CONFIGS["clip"]
    assert tag_json(cfg_tag(full)) == tag_json(tag)
    assert tag_json(cfg_tag(replace(full, object_weights=(1.0,) * K))) != tag_json(tag)
    assert tag_json(cfg_tag(ClipStageConfig())) != tag_json(tag)  # the shipped build uses the crops
    for other in (BuildConfig(seed=1), BuildConfig(camera_jitter=1.0), BuildConfig(substitution="add")):
        other = other.resolved()
        data = pretraining_data_folders(other.data_root, "full", camera_jitter=other.camera_jitter)
        assert not up_to_date(other.out / "robotic-mini", stage_tag("robotic", other, data))


def test_content_key_keeps_the_values_of_stored_datasets():
    # computed by the code that rendered the shipped build's data (commit eea60b1)
    assert content_key({"a": 1, "b": [1, 2]}) == "8c33385614de"
    recipe = {**asdict(SceneRecipe(image_size=64)), "n": 12, "seed": 1}
    assert content_key(recipe) == content_key(dict(reversed(list(recipe.items()))))  # key order does not matter


def test_build_config_names_bad_options():
    from rclip_policy.pretrain.config import BuildConfig

    with pytest.raises(ValueError, match="unknown stage 'robot'; valid stages: clip, alpha, robotic, all"):
        BuildConfig(stage="robot").resolved()
    with pytest.raises(ValueError, match="unknown substitution 'swap'; valid: replace, add"):
        BuildConfig(substitution="swap").validate()
    resolved = BuildConfig(smoke=True, seed=4, substitution="add", work=Path("w")).resolved()
    assert resolved.out == Path("w/smoke/smoke-weights") and resolved.results == Path("w/smoke")
    assert {c.seed for c in resolved.stage_configs.values()} == {4}
    assert resolved.stage_configs["robotic"].substitution == "add"
    from typer.testing import CliRunner

    from rclip_policy.cli import app

    for args, message in ((["--stage", "robot"], "unknown stage 'robot'"), (["--exclude", "nope"], "unknown task 'nope'"),
                          (["--substitution", "swap"], "unknown substitution 'swap'")):
        res = CliRunner().invoke(app, ["encoders", "build", *args], env={"COLUMNS": "200"})
        assert res.exit_code == 2 and message in res.output, res.output


# ------------------------------------------------------------------------------------------------ the loop
def _toy_problem(seed: int = 0):
    """A 3-d linear regression, batches drawn from the step: (model, optimizer, step_fn)."""
    g = torch.Generator().manual_seed(seed)
    model = torch.nn.Linear(3, 1)
    with torch.no_grad():
        model.weight.copy_(torch.randn(1, 3, generator=g))
        model.bias.zero_()
    opt = torch.optim.AdamW(model.parameters(), lr=0.05)
    x = torch.randn(32, 3, generator=g)
    y = x @ torch.tensor([[1.0], [-2.0], [0.5]])

    def step_fn(step: int) -> dict[str, float]:
        idx = torch.randint(0, 32, (8,), generator=torch.Generator().manual_seed(step))
        loss = ((model(x[idx]) - y[idx]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        return {"loss": loss.item()}

    return model, opt, step_fn


def test_train_loop_resumes_to_the_result_of_an_uninterrupted_run(tmp_path):
    loop = LoopConfig(steps=12, lr_factor=warmup_cosine(12, 2), ckpt_every=4, log_every=1, progress=False)
    model, opt, step_fn = _toy_problem()
    whole = train_loop("toy", model, opt, step_fn, loop)
    assert whole.history[-1]["loss"] < whole.history[0]["loss"]

    model2, opt2, step_fn2 = _toy_problem()

    def interrupted(step: int) -> dict[str, float]:
        if step == 6:
            raise KeyboardInterrupt
        return step_fn2(step)

    state = tmp_path / "toy.train.pt"
    with pytest.raises(KeyboardInterrupt):
        train_loop("toy", model2, opt2, interrupted, loop, state_path=state, tag={"x": 1})
    model3, opt3, step_fn3 = _toy_problem()  # a fresh process: same init, state from disk
    resumed = train_loop("toy", model3, opt3, step_fn3, loop, state_path=state, tag={"x": 1})
    assert resumed.resumed_from == 4 and resumed.steps == 12
    for a, b in zip(model.parameters(), model3.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert [r["loss"] for r in resumed.history] == [r["loss"] for r in whole.history]
    assert not list(tmp_path.glob(".*tmp*"))  # atomic writes leave no temp files


def test_train_loop_refuses_a_state_of_other_settings(tmp_path):
    state = tmp_path / "toy.train.pt"
    loop = LoopConfig(steps=3, progress=False)
    train_loop("toy", *_toy_problem(), loop, state_path=state, tag={"cfg": {"lr": 0.05, "steps": 3}, "data": "a"})
    with pytest.raises(TrainingStateError, match=r"cfg\.lr: 0\.05 -> 0\.1; data: \"a\" -> \"b\".*--restart"):
        train_loop("toy", *_toy_problem(), loop, state_path=state, tag={"cfg": {"lr": 0.1, "steps": 3}, "data": "b"})
    again = train_loop("toy", *_toy_problem(), LoopConfig(steps=2, progress=False), state_path=state,
                       tag={"cfg": {"lr": 0.1}}, restart=True)
    assert again.resumed_from == 0 and again.steps == 2
    assert torch.load(state, weights_only=True)["tag"] == {"cfg": {"lr": 0.1}}
    torch.save({"module": {}, "step": 1}, state)  # a state written before states recorded their settings
    with pytest.raises(TrainingStateError, match="without its settings"):
        train_loop("toy", *_toy_problem(), loop, state_path=state, tag={})


def test_tag_changes_and_warmup_cosine():
    assert tag_changes({"a": 1, "b": {"c": (1, 2)}}, {"a": 1, "b": {"c": [1, 2]}}) == []
    assert tag_changes({"a": 1}, {"a": 1, "n": None}) == ["n: (not set) -> null"]
    f = warmup_cosine(steps=10, warmup=2, floor=0.1)
    assert [f(0), f(1), f(2)] == [0.5, 1.0, 1.0]
    assert f(6) == pytest.approx(0.55) and f(10) == pytest.approx(0.1)  # halfway down the cosine; the floor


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
    alpha = build_encoder("alpha", weights=TINY)
    added = fresh_robotic(alpha, RoboticStageConfig(substitution="add"))
    assert added.adapter_cfg.substitution == "add"
    r_add = G.robotic_gates(added, clips)
    assert r_add["ties"] == 0
    clip = build_encoder("clip", weights=TINY)
    for mode in ("last", "delta"):
        out = G.robotic_gates(clip, clips, image_mode=mode)
        assert 0 <= out["choice"] <= 1 and -1 <= out["spearman"] <= 1
    md = G.gates_markdown({"robotic": {"robotic": r, "clip": out}})
    assert "12-way choice" in md


# ------------------------------------------------------------------------------------------------ smoke build
@pytest.mark.slow  # 66-142 s on 2 shared cores (rendering the smoke data, 4 trainings, the gates, 2 reruns)
def test_smoke_build_end_to_end(tmp_path):
    from typer.testing import CliRunner

    from rclip_policy.cli import app
    from rclip_policy.pretrain.build import BuildConfig, build_encoders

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
    # a finished build reruns without training, and without rewriting the checkpoints' JSON (through the CLI)
    jsons = {name: path.with_suffix(".json").read_bytes() for name, path in paths.items()}
    args = ["encoders", "build", "--smoke", "--out", str(tmp_path / "weights"), "--work", str(tmp_path / "work"),
            "--data-root", str(tmp_path / "data"), "--no-gates", "--no-progress"]
    again = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert again.exit_code == 0, again.output
    assert {name: path.with_suffix(".json").read_bytes() for name, path in paths.items()} == jsons
    assert load_encoder(paths["robotic"]).kind == "robotic"
    # another seed is another build: its training states (from seed 0) are refused, naming what changed
    other = CliRunner().invoke(app, [*args, "--seed", "1"], env={"COLUMNS": "200"})
    assert other.exit_code == 1 and "cfg.seed: 0 -> 1" in " ".join(other.output.split()), other.output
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

    from rclip_policy.common.provenance import git_commit, git_state

    git = lambda *a: subprocess.run(["git", *a], cwd=tmp_path, check=True, capture_output=True)  # noqa: E731
    (tmp_path / "weights").mkdir()
    (tmp_path / "weights" / "w.json").write_text("{}")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    clean = git_state(tmp_path, exclude=[tmp_path / "weights"])
    assert len(clean["commit"]) == 40 and clean["dirty"] is False and git_commit(tmp_path) == clean["commit"]
    (tmp_path / "weights" / "w.json").write_text('{"new": 1}')
    assert git_state(tmp_path, exclude=[tmp_path / "weights"])["dirty"] is False
    assert git_commit(tmp_path) == clean["commit"] + "-dirty"  # without the exclusion it counts
    (tmp_path / "code.py").write_text("x = 2\n")
    assert git_state(tmp_path, exclude=[tmp_path / "weights"])["dirty"] is True
    assert git_state(tmp_path / "weights" / "nowhere") == {"commit": None, "dirty": None}
    assert git_commit(tmp_path.parent / "not-a-repo-here") == "unknown"


# ------------------------------------------------------------------------------------------------------ probes
def test_ridge_probe_reads_a_linear_label_and_not_noise():
    from rclip_policy.pretrain.probes import ridge_probe

    rng = np.random.default_rng(0)
    x = rng.normal(size=(600, 10))
    y = x[:, 3] - 0.5 * x[:, 7] > 0  # a linear rule of two of the ten inputs
    pred = ridge_probe(x[:400], y[:400], x[400:], lam=1e-3)
    assert pred.dtype == bool and (pred == y[400:]).mean() > 0.9
    noise = rng.random(600) < 0.5  # labels unrelated to the inputs: chance on held-out rows (n = 200)
    assert abs((ridge_probe(x[:400], noise[:400], x[400:], 1e-3) == noise[400:]).mean() - 0.5) < 0.1


def test_probe_inputs_pixels_tokens_and_text_report():
    from rclip_policy.pretrain.probes import resized_pixels, state_caption_cosines, text_state_report, vit_block_tokens

    rgb = np.zeros((2, 64, 64, 3), np.uint8)
    rgb[:, :32] = 255  # top half white
    px = resized_pixels(rgb, 32)
    assert px.shape == (2, 3 * 32 * 32) and px.dtype == np.float64 and px.min() >= 0 and px.max() <= 1
    assert px.reshape(2, 3, 32, 32)[:, :, :8].min() == pytest.approx(1.0)  # still white after the resize
    enc = build_encoder("clip", weights=TINY)
    layers = len(enc.model.visual.transformer.resblocks)
    tokens = vit_block_tokens(enc, rgb)
    assert len(tokens) == layers + 1 and tokens[f"class token after block {layers}"].shape[0] == 2
    cos = state_caption_cosines(enc)
    t = enc.encode_text([state_caption(0, True), state_caption(0, False)])
    assert list(cos) == [o.name for o in OBJECTS] and cos[OBJECTS[0].name] == pytest.approx(float(t[0] @ t[1]))
    assert f"{cos[OBJECTS[0].name]:+.4f}" in text_state_report(enc)


def test_exclude_build_trains_only_stage_3_on_the_shipped_stages(tmp_path):
    """--exclude changes stage 3 only: with the default --stage all it copies the shipped clip-mini / alpha-mini
    into its own output folder instead of retraining them (~40 min)."""
    from rclip_policy.pretrain.build import _stages_to_run
    from rclip_policy.pretrain.config import SHIPPED_NAMES, BuildConfig

    cfg = BuildConfig(exclude=("open_microwave",), work=tmp_path / "work").resolved()
    assert cfg.out == tmp_path / "work" / "exclude-open_microwave" / "weights"
    cfg.out.mkdir(parents=True)
    assert _stages_to_run(cfg) == {"robotic"}
    for stage in ("clip", "alpha"):
        assert (cfg.out / f"{SHIPPED_NAMES[stage]}.safetensors").is_file()
