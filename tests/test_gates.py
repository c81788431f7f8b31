"""The encoder build's gates (zero-shot states, naming the masked object, the Robotic-CLIP clip gates) and the
probes (ridge probe, probe inputs, the text-state report), on synthetic scenes and clips.
"""

from __future__ import annotations

import numpy as np
import pytest

from rclip_policy.encoders import build_encoder
from rclip_policy.pretrain import gates as G
from rclip_policy.pretrain.clips import ACTIONS, all_instructions
from rclip_policy.pretrain.datasets import ClipSet, SceneSet
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.scenes import state_caption
from rclip_policy.pretrain.stage3_robotic import RoboticStageConfig, fresh_robotic

from fakes import TINY
from fakes import SceneStateEncoder as FakeEncoder  # the shared fake (tests/fakes.py)

K = len(OBJECTS)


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


def test_the_text_span_check_catches_a_collapsed_adapter():
    import torch

    clips = _synthetic_clips()
    enc = build_encoder("robotic", weights=TINY)
    r = G.robotic_gates(enc, clips)
    assert r["text_span"] > 0 and r["image_span"] > 0  # a random adapter: the frames move the text
    with torch.no_grad():
        enc.adapter.vit.proj.zero_()  # the adapter's output is 0 for every frame: its text no longer follows them
    collapsed = G.robotic_gates(enc, clips)
    assert collapsed["text_span"] == pytest.approx(0.0, abs=1e-6) and collapsed["text_span_ratio"] < 1e-5
    assert collapsed["text_span_ok"] is False and collapsed["image_span"] == pytest.approx(r["image_span"])
    assert "collapsed" in G.gates_markdown({"robotic": {"robotic": collapsed}})
    # the threshold is the ratio's: the same clips pass it when it is lowered below the measured ratio
    assert G.robotic_gates(enc, clips, span_gate=-1.0)["text_span_ok"] is True
    clip = G.robotic_gates(build_encoder("clip", weights=TINY), clips)  # a frame-independent text: not applicable
    assert clip["text_span_ok"] is None and np.isnan(clip["text_span_ratio"])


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
