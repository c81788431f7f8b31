"""The encoder build's training: the CLIP stage (the loss goes down, determinism, crop weights), the shared
loop (resume to the uninterrupted result, refused states of other settings, the schedule), the fast text
encoder and the stage-3 clip pair stream.

RCLIP-Tiny with random weights, or a toy regression for the loop.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rclip_policy.encoders import build_encoder
from rclip_policy.pretrain.loop import LoopConfig, TrainingStateError, tag_changes, train_loop, warmup_cosine
from rclip_policy.pretrain.captions import Caption, caption_positives
from rclip_policy.pretrain.clips import ACTIONS
from rclip_policy.pretrain.datasets import ClipSet, SceneSet
from rclip_policy.pretrain.losses import multi_positive_contrastive_loss
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.scenes import state_caption
from rclip_policy.pretrain.stage1_clip import ClipStageConfig, train_clip_stage
from rclip_policy.pretrain.stage3_robotic import ClipPairStream
from rclip_policy.pretrain.towers import encode_text_fast

from fakes import TINY

K = len(OBJECTS)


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


def test_clip_stage_with_frozen_text_and_two_augmented_views_trains_the_image_tower_only():
    """Build v3's stage 1: ``train_text=False`` leaves the text tower and logit scale bit-identical, the image tower
    moves; two augmented views per scene give a consistency term in the history."""
    from rclip_policy.pretrain.presets import V3_AUGMENT  # noqa: PLC0415

    torch.set_num_threads(1)
    enc = build_encoder("clip", weights=TINY)
    before = {k: v.clone() for k, v in enc.model.state_dict().items()}
    cfg = ClipStageConfig(steps=3, batch_size=8, warmup=1, crop_share=0.25, log_every=1, train_text=False,
                          augment=V3_AUGMENT, views=2, consistency=1.0)
    hist = train_clip_stage(enc, _tiny_scenes(8), cfg, progress=False)["history"]
    after = enc.model.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith("visual.") for k in changed)
    assert all(r["consistency"] > 0 for r in hist)
    with pytest.raises(ValueError, match="views >= 2"):
        train_clip_stage(enc, _tiny_scenes(8), ClipStageConfig(steps=1, batch_size=8, consistency=1.0), progress=False)


def _stage(kind: str):
    """(encoder name, train function, config class, the config's extra settings) of stage 1 or 2."""
    from rclip_policy.pretrain.stage2_alpha import AlphaStageConfig, train_alpha_stage  # noqa: PLC0415

    if kind == "clip":
        return "clip", train_clip_stage, ClipStageConfig, {"train_text": False}
    return "alpha", train_alpha_stage, AlphaStageConfig, {"rest_scale": 1.0}


@pytest.mark.parametrize("kind", ["clip", "alpha"])
def test_distillation_starts_at_zero_against_its_own_copy_and_leaves_the_teacher_unchanged(kind):
    """A teacher equal to the student and no augmentation: the distillation term is 0 at the first step (the same
    images, and for stage 2 the same masks, through the same weights) and grows as the student moves; the teacher's
    weights do not move; a distillation weight without a teacher is refused."""
    name, train, config, extra = _stage(kind)
    torch.set_num_threads(1)
    enc, teacher = build_encoder(name, weights=TINY), build_encoder(name, weights=TINY)
    frozen = {k: v.clone() for k, v in teacher.model.state_dict().items()}
    cfg = config(steps=4, batch_size=8, lr=3e-3, warmup=1, log_every=1, distill=1.0, teacher=TINY, **extra)
    hist = train(enc, _tiny_scenes(8), cfg, progress=False, teacher=teacher)["history"]
    assert hist[0]["distill"] == pytest.approx(0.0, abs=1e-6)
    assert hist[-1]["distill"] > 1e-5
    assert all(torch.equal(frozen[k], v) for k, v in teacher.model.state_dict().items())
    with pytest.raises(ValueError, match="needs a teacher"):
        train(enc, _tiny_scenes(8), config(steps=1, batch_size=8, distill=1.0), progress=False)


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

