"""BC's Gaussian feature noise (``BCConfig.input_noise``, ``--bc-noise``): its scale per input dim, that it teaches
the policy to ignore a feature it cannot trust, and that the default keeps every run id."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rclip_policy.baselines.bc import BCConfig, BCDataset, _noise_scale, feature_noise, train_bc
from rclip_policy.pipeline import KitchenRunConfig, planned_runs
from rclip_policy.pipeline.grid import axes_from_text, expand_grid


def test_the_noise_scale_is_sigma_times_the_feature_std_and_zero_elsewhere() -> None:
    # columns: an image feature with std 1 (values 0, 2), a constant text feature, a proprio dim with std 3
    inputs = np.array([[0.0, 5.0, -3.0], [2.0, 5.0, 3.0]] * 2, np.float32)
    scale = _noise_scale(inputs, n_features=2, sigma=0.5, device=torch.device("cpu"))
    assert scale.tolist() == [0.5, 0.0, 0.0]


def test_feature_noise_draws_the_given_std_per_dim() -> None:
    batch = torch.zeros(40_000, 3)
    out = feature_noise(batch, torch.tensor([0.5, 2.0, 0.0]), torch.Generator().manual_seed(0))
    std = out.std(dim=0)
    assert torch.allclose(std[:2], torch.tensor([0.5, 2.0]), rtol=0.02) and std[2] == 0
    assert torch.allclose(out.mean(dim=0), torch.zeros(3), atol=0.03)


def _duplicate_feature_data(n: int = 2000) -> BCDataset:
    """The action is proprio dim 0; the 1-d image feature is an exact copy of it: BC may use either."""
    rng = np.random.default_rng(0)
    proprio = rng.normal(size=(n, 9)).astype(np.float32)
    actions = np.zeros((n, 9), np.float32)
    actions[:, 0] = 0.5 * proprio[:, 0]
    return BCDataset(proprio[:, :1].copy(), np.zeros((n, 0), np.float32), proprio, actions)


def _image_sensitivity(noise: float) -> float:
    data = _duplicate_feature_data()
    policy = train_bc(data, BCConfig(steps=1500, hidden=(32,), seed=0, input_noise=noise), "cpu").policy
    x = torch.as_tensor(data.inputs()[:500])
    moved = x.clone()
    moved[:, 0] += 1.0  # the image feature alone moves by its std; the proprio copy stays
    with torch.no_grad():
        return float((policy(moved)[:, 0] - policy(x)[:, 0]).abs().mean())


def test_noise_makes_the_policy_ignore_a_feature_that_the_noise_makes_unreliable() -> None:
    clean, noisy = _image_sensitivity(0.0), _image_sensitivity(1.0)
    assert clean > 0.1  # without noise BC leans on the image copy too (the action moves with it)
    assert noisy < 0.3 * clean  # with noise of the feature's own size it relies on the clean proprio copy


def test_noise_zero_is_todays_training_and_a_noisy_run_is_deterministic() -> None:
    data = _duplicate_feature_data(200)
    weights = lambda **kw: train_bc(data, BCConfig(steps=50, hidden=(8,), **kw), "cpu").policy.net[0].weight  # noqa: E731
    assert torch.equal(weights(), weights(input_noise=0.0))
    assert torch.equal(weights(input_noise=0.5), weights(input_noise=0.5))
    assert not torch.equal(weights(input_noise=0.5), weights())
    with pytest.raises(ValueError, match="input_noise must be >= 0"):
        weights(input_noise=-1.0)


def test_the_default_keeps_the_run_ids_and_the_floor_row_is_shared() -> None:
    ids = lambda enc, **kw: planned_runs(KitchenRunConfig(encoder=enc, **kw))[0].run_ids  # noqa: E731
    assert ids("random") == ids("random", bc_noise=0.0)
    assert ids("random", bc_noise=0.5) != ids("random") != ids("random", bc_noise=1.0)
    assert ids("proprio", bc_noise=0.5) == ids("proprio")  # no features to add noise to


def test_bc_noise_is_a_sweep_axis() -> None:
    points = expand_grid(axes_from_text({"encoder": "random", "task": "open_microwave", "bc_noise": "0,0.5"}))
    assert sorted({p.config.bc_noise for p in points}) == [0.0, 0.5]
