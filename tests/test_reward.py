"""LIV reward: the pure function, the gymnasium wrapper (fake pixel env + fake encoder), reward quality."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from rclip_policy.baselines.reward import (
    LIVReward,
    liv_reward,
    plot_similarity_curves,
    reward_quality,
    similarity_curves,
)

from fakes import FakeEncoder, FakePixelEnv


def angle(rgb: np.ndarray) -> np.ndarray:
    """The angle encoder's image angle: mean grey level in [0, 1] mapped to [0, pi/2]."""
    return np.asarray(rgb, np.float64).mean(axis=(1, 2, 3)) / 255.0 * (math.pi / 2)


class AngleEncoder(FakeEncoder):
    """phi(image) = (cos a, sin a); psi(text) = (0, 1): similarity to the text is sin a.

    ``frame_text=True``: psi = phi(frame b) rotated by +90 deg, so S(phi(a), psi(b)) ~ sin(a - b).
    """

    def __init__(self, frame_text: bool = False) -> None:
        super().__init__(frame_text=frame_text, embed_dim=2)

    def image_features(self, rgb, mask) -> torch.Tensor:
        a = angle(rgb)
        return torch.tensor(np.stack([np.cos(a), np.sin(a)], axis=1), dtype=torch.float32)

    def text_features(self, texts) -> torch.Tensor:
        return torch.tensor([[0.0, 1.0]] * len(texts))

    def frame_text_features(self, texts, rgb_a, mask_a, rgb_b, mask_b) -> torch.Tensor:
        b = angle(rgb_b)
        return torch.tensor(np.stack([-np.sin(b), np.cos(b)], axis=1), dtype=torch.float32)


class SwapHead:
    """image(x) swaps the two coordinates: similarity to (0, 1) becomes cos a."""

    def image(self, x: torch.Tensor) -> torch.Tensor:
        return x.flip(-1)

    def text(self, x: torch.Tensor) -> torch.Tensor:
        return x


def test_liv_reward_hand_values() -> None:
    # text (0,1); o_t = (1,0): cos 0; o_t+1 = (1,1): cos 1/sqrt2 -> R = 50/sqrt2 with gamma 0.98, sqrt2 with 0.5
    img_t, img_t1, text = torch.tensor([[1.0, 0.0]]), torch.tensor([[1.0, 1.0]]), torch.tensor([[0.0, 1.0]])
    assert liv_reward(img_t, img_t1, text).item() == pytest.approx(50 / math.sqrt(2), rel=1e-6)
    assert liv_reward(img_t, img_t1, text, gamma=0.5).item() == pytest.approx(math.sqrt(2), rel=1e-6)
    # potential-based: rewards along a trajectory telescope to S(o_T) - S(o_0) = 2 * (cos(o_T, l) - 1)
    traj = torch.tensor([[0.0, 1.0], [1.0, 2.0], [3.0, 1.0], [1.0, 0.0]])
    total = liv_reward(traj[:-1], traj[1:], text, gamma=0.5).sum().item()
    assert total == pytest.approx(2 * (0.0 - 1.0), abs=1e-6)


def rollout(env: LIVReward, steps: int = 3):
    obs, info = env.reset(seed=3)
    frames, rewards, infos = [obs["pixels"][None]], [], [info]
    for _ in range(steps):
        obs, r, _, _, info = env.step(np.ones(9, np.float32))
        frames.append(obs["pixels"][None])
        rewards.append(r)
        infos.append(info)
    return np.array([angle(f)[0] for f in frames]), rewards, infos


def test_wrapper_replaces_reward() -> None:
    enc = AngleEncoder()
    env = LIVReward(FakePixelEnv(), enc, gamma=0.98, scale=2.0)
    a, rewards, infos = rollout(env)
    expected = (np.sin(a[1:]) - np.sin(a[:-1])) / 0.02
    assert np.allclose(rewards, 2.0 * expected, rtol=1e-5)
    assert np.allclose([i["liv_reward"] for i in infos[1:]], expected, rtol=1e-5)
    # the env's own reward (= progress x) moved into info
    assert [i["env_reward"] for i in infos[1:]] == pytest.approx([env.unwrapped.x - 0.1 * k for k in (2, 1, 0)])
    assert infos[0]["liv_potential"] == pytest.approx(np.sin(a[0]) / 0.02, rel=1e-5)
    assert all(m is not None and m.shape == (1, 6, 6) for m in enc.masks)
    assert enc.text_calls == 1  # a frame-free instruction is encoded once


def test_wrapper_applies_head_and_can_drop_mask() -> None:
    enc = AngleEncoder()
    a, rewards, _ = rollout(LIVReward(FakePixelEnv(), enc, head=SwapHead(), gamma=0.5, use_mask=False))
    assert np.allclose(rewards, (np.cos(a[1:]) - np.cos(a[:-1])) / 0.5, rtol=1e-5)
    assert all(m is None for m in enc.masks)


def test_wrapper_frame_dependent_text_modes() -> None:
    a, cur, _ = rollout(LIVReward(FakePixelEnv(), AngleEncoder(frame_text=True), gamma=0.5, text_mode="current"))
    # text from (o_0, o_t+1) scores both frames: sin(a1 - a1) - sin(a0 - a1) = sin(a1 - a0)
    assert np.allclose(cur, 2 * np.sin(a[1:] - a[:-1]), atol=1e-5)
    a, rst, _ = rollout(LIVReward(FakePixelEnv(), AngleEncoder(frame_text=True), gamma=0.5, text_mode="reset"))
    # text fixed from (o_0, o_0): sin(a1 - a_first) - sin(a0 - a_first)
    assert np.allclose(rst, 2 * (np.sin(a[1:] - a[0]) - np.sin(a[:-1] - a[0])), atol=1e-5)
    assert not np.allclose(cur[1:], rst[1:])


def test_wrapper_guards() -> None:
    env = LIVReward(FakePixelEnv(), AngleEncoder())
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(9, np.float32))
    with pytest.raises(ValueError, match="text_mode"):
        LIVReward(FakePixelEnv(), AngleEncoder(), text_mode="goal")


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped version")  # wrapping is the point here
def test_wrapped_env_passes_check_env() -> None:
    check_env(LIVReward(FakePixelEnv(), AngleEncoder()), skip_render_check=True)


def _arc(sims: list[float]) -> np.ndarray:
    s = np.asarray(sims)
    return np.stack([np.sqrt(1 - s**2), s], axis=1)  # unit vectors whose cosine to (0, 1) is s


def test_similarity_curves_and_reward_quality() -> None:
    feats = [_arc([0.1, 0.2, 0.3, 0.4]), _arc([0.4, 0.3, 0.2, 0.1]), _arc([0.1, 0.3, 0.2]), _arc([0.5] * 3)]
    text = np.array([[0.0, 2.0]] * 4)  # not normalised on purpose
    curves = similarity_curves(feats, text)
    assert np.allclose(curves[2], [0.1, 0.3, 0.2])
    rho = reward_quality(feats, text)
    # third: ranks (1, 3, 2) vs (1, 2, 3): 1 - 6 * (0 + 1 + 1) / (3 * 8) = 0.5; constant curve -> NaN
    assert rho[:3] == pytest.approx([1.0, -1.0, 0.5])
    assert math.isnan(rho[3])


def test_reward_quality_per_step_text() -> None:
    img = [np.tile([[1.0, 0.0]], (3, 1))]
    text = [np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])]  # frame-dependent text drifting onto the image
    assert np.allclose(similarity_curves(img, text)[0], [0.0, 1 / math.sqrt(2), 1.0])
    assert reward_quality(img, text)[0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="episodes"):
        similarity_curves(img, text * 2)


def test_plot_similarity_curves(tmp_path) -> None:
    path = plot_similarity_curves([np.array([0.1, 0.2, 0.3]), np.array([0.3, 0.1])], tmp_path / "a" / "sim.png",
                                  labels=["ep0", "ep1"], title="open microwave")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 1000
