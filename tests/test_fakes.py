"""The shared fakes (tests/fakes.py) follow the contracts they stand in for: the encoder contract and the env API."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from rclip_policy.encoders.contract import FrameTextEncoder, TextEncoder, check_encoder, probe_batch

from fakes import FakeEncoder, FakeKitchenEnv, FakePixelEnv, SceneStateEncoder


@pytest.mark.parametrize("make", [FakeEncoder, lambda: FakeEncoder(frame_text=True), SceneStateEncoder],
                         ids=["frame-free", "frame-dependent", "scene-state"])
def test_fake_encoders_pass_the_contract_probe(make) -> None:
    enc = make()
    check_encoder(enc, need_text=True)
    assert isinstance(enc, TextEncoder) and isinstance(enc, FrameTextEncoder)


def test_fixtures_are_the_two_text_modes(fake_encoder, frame_text_encoder) -> None:
    assert not fake_encoder.text_depends_on_frames and frame_text_encoder.text_depends_on_frames
    rgb, mask = probe_batch(2, 16)
    rgb_b = 255 - rgb
    texts = ["open microwave"] * 2
    for enc in (fake_encoder, frame_text_encoder):
        moved = enc.encode_text_with_frames(texts, rgb, mask, rgb_b, mask)
        still = enc.encode_text_with_frames(texts, rgb, mask, rgb, mask)
        # frame-free text ignores the frames; frame-dependent text moves with frame b
        assert torch.allclose(moved, still) != enc.text_depends_on_frames
        assert torch.allclose(still, enc.encode_text(texts))


def test_fingerprint_tells_encoders_apart() -> None:
    base = FakeEncoder().fingerprint
    assert FakeEncoder().fingerprint == base  # a new object with the same weights and config
    assert FakeEncoder(seed=1).fingerprint != base
    assert FakeEncoder(frame_text=True).fingerprint != base
    assert SceneStateEncoder().fingerprint != SceneStateEncoder(wrong_object=1).fingerprint


def test_call_counters() -> None:
    enc = FakeEncoder()
    rgb, mask = probe_batch(3, 8)
    enc.encode_image(rgb, mask)
    enc.encode_image(rgb)
    enc.encode_text(["a", "b"])
    assert enc.image_calls == 6 and enc.text_calls == 1
    assert enc.masks[0] is mask and enc.masks[1] is None


@pytest.mark.parametrize("make", [lambda: FakeKitchenEnv(proprio_bound=10.0), FakePixelEnv],
                         ids=["FakeKitchenEnv", "FakePixelEnv"])
def test_fake_envs_pass_check_env(make) -> None:
    env = make()
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs) and hasattr(env, "instruction")
    steps = 0
    truncated = False
    while not truncated:
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        assert not terminated
    assert steps == env.horizon


def test_progress_env_renders_its_progress() -> None:
    env = FakePixelEnv()
    obs, _ = env.reset(seed=1)
    x0 = env.x
    obs, reward, *_ = env.step(np.ones(9, np.float32))
    assert env.x == pytest.approx(x0 + 0.1) and reward == env.x
    assert np.all(obs["pixels"] == round(255 * env.x)) and np.all(obs["proprio"] == np.float32(env.x))
