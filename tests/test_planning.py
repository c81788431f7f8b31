"""The planner: MPPI on a toy problem with a known optimum, its receding horizon and seeding, the config checks,
the LIV-fine-tuned head."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from fakes import FakeEncoder, episode
from rclip_policy.common.errors import UnknownNameError
from rclip_policy.data import demos as demos_mod
from rclip_policy.planning import heads
from rclip_policy.planning.config import PlanConfig, check_plan_config, row_label
from rclip_policy.planning.mppi import MPPI, MPPIParams, mppi_weights, perturb
from rclip_policy.planning.identity import planned_ids, resolve_plan

TARGET = np.array([0.5, -0.3])


def _quadratic(seqs: np.ndarray) -> np.ndarray:
    """Returns of (K, H, 2) sequences: minus the squared distance of every action to TARGET (optimum: TARGET)."""
    return -((seqs - TARGET) ** 2).sum(axis=(1, 2))


def _planner(seed: int, samples: int = 256, iterations: int = 30, horizon: int = 4) -> MPPI:
    params = MPPIParams(samples=samples, horizon=horizon, iterations=iterations, temperature=5.0, noise_std=0.3,
                        smoothing=(1.0, 0.0, 0.0))
    return MPPI(params, np.zeros((20, 2)), np.random.default_rng(seed))


def test_mppi_finds_the_optimum_of_a_quadratic():
    mean = _planner(0).optimise(_quadratic)
    assert np.abs(mean - TARGET).max() < 0.1  # the stationary noise of a fixed sigma 0.3 is ~0.05
    assert np.abs(_planner(0, iterations=1).optimise(_quadratic) - TARGET).max() > 0.3  # it took the iterations


def test_mppi_is_deterministic_per_seed():
    a, b, c = (_planner(s, iterations=2).optimise(_quadratic) for s in (3, 3, 4))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_weights_prefer_higher_returns_and_sharpen_with_temperature():
    r = np.array([0.0, 1.0, 2.0])
    w1, w5 = mppi_weights(r, 1.0), mppi_weights(r, 5.0)
    assert np.isclose(w1.sum(), 1) and np.all(np.diff(w1) > 0) and w5[-1] > w1[-1]
    assert np.allclose(mppi_weights(np.array([1.0, np.nan]), 5.0), [1.0, 0.0])


def test_perturbations_are_smoothed_in_time():
    rng = np.random.default_rng(0)
    rough = perturb(np.zeros((30, 1)), 500, rng, 1.0, (1.0, 0.0, 0.0))
    smooth = perturb(np.zeros((30, 1)), 500, rng, 1.0, (0.25, 0.8, 0.0))
    step = lambda e: np.abs(np.diff(e[:, 2:], axis=1)).mean()  # noqa: E731
    assert step(smooth) < 0.6 * step(rough)


def test_receding_horizon_shifts_the_mean_and_refills_it_from_the_prior():
    prior = 0.1 * np.arange(10, dtype=float)[:, None] * np.ones((1, 2))  # inside the action box
    params = MPPIParams(samples=2, horizon=3, iterations=1, temperature=5.0, noise_std=0.0, smoothing=(0.25, 0.8, 0.0))
    planner = MPPI(params, prior, np.random.default_rng(0))
    assert np.allclose(planner.mean[:, 0], [0, 0.1, 0.2])
    first = planner.act(lambda s: np.zeros(len(s)))  # no noise: the mean stays the prior
    assert np.array_equal(first, [0, 0]) and np.allclose(planner.mean[:, 0], [0.1, 0.2, 0.3])
    for _ in range(8):
        planner.advance()
    assert np.allclose(planner.mean[:, 0], [0.9, 0, 0])  # past the prior's end: zeros


def test_score_of_the_wrong_shape_is_refused():
    with pytest.raises(ValueError, match="expected \\(256,\\)"):
        _planner(0).optimise(lambda s: np.zeros(3))


@pytest.mark.parametrize(("change", "message"), [
    ({"samples": 0}, "samples must be >= 1"),
    ({"horizon": 60}, "horizon 60 is longer than the episode \\(50 steps\\)"),
    ({"tasks": ("open_fridge",)}, "unknown task 'open_fridge'.*switch_on_light"),
    ({"head": "mlp"}, "unknown head 'mlp'; valid heads: identity, liv"),
    ({"reward": "dense"}, "unknown reward 'dense'"),
    ({"warm_start_kind": "grasp"}, "unknown warm start 'grasp'; valid warm starts: approach, reach"),
])
def test_bad_settings_are_refused_with_what_to_change(change, message):
    with pytest.raises((ValueError, UnknownNameError), match=message):
        check_plan_config(PlanConfig(**change))


def test_reach_warm_start_has_its_own_run_ids_and_leaves_the_default_s_unchanged():
    default, reach = PlanConfig(reward="oracle"), PlanConfig(reward="oracle", warm_start_kind="reach")
    # the settings the default's records were written with, before warm-start kinds existed
    assert resolve_plan(default).settings["open_microwave"]["warm_start"] == {
        "enabled": True, "source": "scripted expert, first phase, then hold", "canonical_seed": 0}
    assert resolve_plan(reach).settings["open_microwave"]["warm_start"]["kind"] == "reach"
    assert set(planned_ids(default).values()).isdisjoint(planned_ids(reach).values())


def test_row_labels():
    assert row_label(PlanConfig().specs().reward, "robotic") == "robotic (pre-trained)"
    assert row_label(PlanConfig(head="liv").specs().reward, "clip") == "clip (LIV fine-tuned)"
    assert row_label(PlanConfig(reward="oracle").specs().reward, "clip") == "oracle"
    assert row_label(PlanConfig(reward="none").specs().reward, "clip") == "warm-start"


def test_liv_fine_tuned_head_is_trained_on_the_task_demos_like_the_pipeline(tmp_path, monkeypatch):
    seen = []

    def collect(cfg, out, progress=False):
        seen.append(cfg)
        target = tmp_path / "demos" / cfg.name
        target.mkdir(parents=True, exist_ok=True)
        (target / "rclip.json").write_text(json.dumps({"task": cfg.task, "config": {"image_size": 16}}))
        return target

    monkeypatch.setattr(heads, "collect_demos", collect)
    monkeypatch.setattr(demos_mod, "load_demos", lambda path: [episode(s, t=6, size=16) for s in range(3)])
    cfg = PlanConfig(head="liv", demos=3, liv_steps=20, cache_dir=tmp_path / "cache", data_dir=tmp_path / "demos")
    specs = cfg.specs()
    head = heads.train_task_head(FakeEncoder(frame_text=True), "switch_on_light", 0, demos=specs.demos,
                                 folders=specs.folders, liv_steps=cfg.liv_steps, device=cfg.device)
    assert seen[0].task == "switch_on_light" and seen[0].episodes == 3 and seen[0].noise == cfg.noise
    assert head.kind == "mlp" and list((tmp_path / "cache").glob("*.npz"))  # the kitchen's feature cache
    x = torch.randn(2, 8)
    assert not torch.allclose(head.image(x), torch.nn.functional.normalize(x, dim=-1))  # trained, not identity
