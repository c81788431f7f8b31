"""BC's input normalisation (``BCConfig.normalise``, ``--bc-norm``): the scales by hand, what block scaling changes
about a policy's sensitivity to a low-variance feature, and that the default keeps every run id."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rclip_policy.baselines.bc import NORMALISATIONS, BCConfig, BCDataset, BCPolicy, input_scales, train_bc
from rclip_policy.pipeline import KitchenRunConfig, planned_runs
from rclip_policy.pipeline.config import BC_NORM_CHOICES, check_settings
from rclip_policy.pipeline.grid import axes_from_text, expand_grid

# columns: image (stds 3 and 4), text (constant), proprio (std 2): values chosen so the stds are exact
INPUTS = np.array([[-3.0, -4.0, 7.0, -2.0], [3.0, 4.0, 7.0, 2.0]], np.float32)
BLOCKS = ((0, 2), (2, 3))


def test_dim_scales_are_each_columns_std_and_a_constant_column_is_only_centred() -> None:
    assert input_scales(INPUTS, BLOCKS, normalise="dim").tolist() == [3.0, 4.0, 1.0, 2.0]


def test_block_scales_are_the_rms_of_the_blocks_stds_and_proprio_keeps_its_own() -> None:
    rms = np.sqrt((3.0 ** 2 + 4.0 ** 2) / 2)  # 3.5355...: the image block's one scale
    assert input_scales(INPUTS, BLOCKS, normalise="block") == pytest.approx([rms, rms, 1.0, 2.0])


def test_an_unknown_normalisation_says_which_exist() -> None:
    with pytest.raises(ValueError, match="unknown BC input normalisation 'pca'; use one of dim, block"):
        input_scales(INPUTS, BLOCKS, normalise="pca")
    assert BC_NORM_CHOICES == NORMALISATIONS  # the torch-free copy the CLI checks against


def test_the_policy_stores_the_block_scales_for_its_own_blocks() -> None:
    policy = BCPolicy(image_dim=2, text_dim=1, proprio_dim=1, action_dim=1, hidden=(4,))
    policy.set_normalisation(INPUTS, normalise="block")
    assert policy.in_std.tolist() == pytest.approx([np.sqrt(12.5)] * 2 + [1.0, 2.0])
    assert policy.in_mean.tolist() == [0.0, 0.0, 7.0, 0.0]


def _quiet_feature_data(n: int = 2000) -> BCDataset:
    """Image features: a loud one (std 1) that carries the action and a quiet copy of it (std 0.01)."""
    rng = np.random.default_rng(0)
    signal = rng.normal(size=n).astype(np.float32)
    image = np.stack([signal, 0.01 * signal], 1)
    actions = np.zeros((n, 9), np.float32)
    actions[:, 0] = 0.5 * signal
    return BCDataset(image, np.zeros((n, 0), np.float32), np.zeros((n, 9), np.float32), actions)


def _quiet_sensitivity(normalise: str) -> float:
    """How far the action moves when the quiet feature alone moves by 0.05 (5 of its stds)."""
    data = _quiet_feature_data()
    policy = train_bc(data, BCConfig(steps=1500, hidden=(32,), seed=0, normalise=normalise), "cpu").policy
    x = torch.as_tensor(data.inputs()[:500])
    moved = x.clone()
    moved[:, 1] += 0.05
    with torch.no_grad():
        return float((policy(moved)[:, 0] - policy(x)[:, 0]).abs().mean())


def test_block_scaling_makes_a_quiet_dimension_count_for_its_size_not_its_std() -> None:
    per_dim, block = _quiet_sensitivity("dim"), _quiet_sensitivity("block")
    assert block < 0.2 * per_dim  # per dim, a move of 5 quiet stds looks like 5 loud ones; per block, 0.05
    assert block < 0.05


def test_the_default_keeps_the_run_ids_and_the_floor_row_is_shared() -> None:
    ids = lambda enc, **kw: planned_runs(KitchenRunConfig(encoder=enc, **kw))[0].run_ids  # noqa: E731
    assert ids("random") == ids("random", bc_norm="dim")
    assert ids("random", bc_norm="block") != ids("random")
    assert ids("proprio", bc_norm="block") == ids("proprio")  # no feature blocks to scale


def test_a_bad_value_is_refused_before_anything_runs_and_it_is_a_sweep_axis() -> None:
    with pytest.raises(ValueError, match="bc_norm must be one of dim, block, got 'whiten'"):
        check_settings(KitchenRunConfig(encoder="random", bc_norm="whiten"))
    points = expand_grid(axes_from_text({"encoder": "random", "task": "open_microwave", "bc_norm": "dim,block"}))
    assert sorted({p.config.bc_norm for p in points}) == ["block", "dim"]
