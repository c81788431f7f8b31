"""``experiments/shift-feature-drift/drift.py``: its statistics on hand-derived values, its refusals, and its
premise (a shifted view is the same simulator state, re-rendered) on one short expert episode."""

from __future__ import annotations

import numpy as np
import pytest

from fakes import experiment_module
from rclip_policy.common.errors import UnknownNameError


@pytest.fixture(scope="module")
def drift():
    with experiment_module("shift-feature-drift/drift.py", "drift_experiment") as mod:
        yield mod


def test_kept_steps_are_evenly_spaced_with_both_ends(drift) -> None:
    assert drift.kept_steps(10, 3).tolist() == [0, 5, 10]
    assert drift.kept_steps(53, 10)[[0, -1]].tolist() == [0, 53] and len(drift.kept_steps(53, 10)) == 10
    assert drift.kept_steps(3, 10).tolist() == [0, 1, 2, 3]  # a short episode keeps what it has


def test_statistics_on_hand_derived_values(drift) -> None:
    e1, e2 = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]])
    assert drift.cosine_distance(e1, e2)[0] == pytest.approx(1.0)
    assert drift.cosine_distance(e1, -e1)[0] == pytest.approx(2.0)
    assert drift.cosine_distance(e1, 3 * e1)[0] == pytest.approx(0.0)
    path = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])  # first to last: 2
    assert drift.ratio(path, path + [0.0, 1.0]) == pytest.approx(0.5)  # displaced by 1 everywhere
    assert drift.rms_spread(np.array([[0.0, 0.0], [2.0, 0.0]])) == pytest.approx(1.0)
    line = np.arange(4.0)[:, None]
    assert drift.nn_hits(line, line) == 1.0
    assert drift.nn_hits(line, line[::-1]) == 0.5  # nearest 3, 2, 1, 0 for 0, 1, 2, 3: off by 3, 1, 1, 3
    assert drift.nn_chance(3) == pytest.approx(7 / 9)  # (3k - 2) / k^2


def test_bc_normalisation_is_the_policys(drift) -> None:
    mean, std = drift.bc_normalisation(np.array([[0.0, 5.0], [2.0, 5.0]], np.float32))
    assert mean.tolist() == [1.0, 5.0] and std.tolist() == [1.0, 1.0]  # a constant dim: centred, std 1
    mean, std = drift.bc_normalisation(np.array([[0.0], [4.0]], np.float32))
    assert std.tolist() == [2.0]


def test_rows_over_episodes_and_the_other_seed_reference(drift) -> None:
    canon = np.array([[1.0, 0.0], [0.8, 0.6], [0.0, 1.0]])
    turned = canon @ np.array([[0.0, 1.0], [-1.0, 0.0]])  # every row turned by 90 degrees: cosine distance 1
    feats = []
    for seed in (1, 2):
        views = drift.Views("open_microwave", seed, 2, True, np.array([0, 1, 2]))
        feats.append((views, {drift.CANON: (canon, canon), "camera=0.01": (turned, turned)}))
    rows = {(r["shift"], r["task"]): r for r in drift.drift_rows("clip", feats, ("camera=0.01",))}
    assert set(rows) == {("camera=0.01", "open_microwave"), ("camera=0.01", "all"),
                         (drift.OTHER, "open_microwave"), (drift.OTHER, "all")}
    shifted = rows[("camera=0.01", "all")]
    assert shifted["n"] == 2 and shifted["cos"] == pytest.approx(1.0)
    assert shifted["ratio_img"] == pytest.approx(1.0)  # |a unit row turned 90 degrees| / |first - last|: both sqrt 2
    other = rows[(drift.OTHER, "all")]
    assert other["n"] == 2 and other["cos"] == pytest.approx(0.0) and other["ratio_img"] == 0.0  # identical episodes
    assert other["nn_img"] == 1.0


def test_aggregate_takes_the_median_of_ratios(drift) -> None:
    out = drift.aggregate([{"ratio_img": 1.0, "cos": 1.0}, {"ratio_img": 2.0, "cos": 2.0},
                           {"ratio_img": 30.0, "cos": 30.0}])
    assert out == {"ratio_img": 2.0, "cos": 11.0}


@pytest.mark.parametrize("kwargs, error, match", [
    ({"shifts": ("kettle=0.1",)}, ValueError, "changes the simulator state"),
    ({"shifts": ("light=0.3,kettle",)}, ValueError, "changes the simulator state"),
    ({"frames": 2}, ValueError, "frames must be >= 3"),
    ({"tasks": ("nope",)}, UnknownNameError, "valid tasks"),
    ({"shifts": ("glare=1",)}, UnknownNameError, "valid shifts"),
    ({"encoders": ("proprio",)}, ValueError, "no image features"),
    ({"encoders": ("nope",)}, UnknownNameError, "valid encoders"),
    ({"shifts": (), "seeds": (1,), "roll": 0}, ValueError, "nothing to compare"),
    ({"roll": -1}, ValueError, "roll must be"),
])
def test_config_refuses_bad_input(drift, kwargs, error, match) -> None:
    with pytest.raises(error, match=match):
        drift.DriftConfig(**kwargs)


@pytest.mark.render
def test_shifted_views_are_the_same_state_re_rendered(drift) -> None:
    cfg = drift.DriftConfig(tasks=("switch_on_light",), seeds=(1_000_000,), frames=3, shifts=("light=0.5",),
                            encoders=("clip",))
    env = drift.KitchenPixelEnv("switch_on_light", image_size=32, render_observations=False,
                                randomization=drift.ResetRandomization.with_mount_shift(cfg.mount_shift))
    try:
        views = drift.episode_views(env, 1_000_000, cfg)  # raises when a shift changed the state
        env.render_observations = True
        env.shift = None
        obs, _ = env.reset(seed=1_000_000)
    finally:
        env.close()
    assert views.steps.tolist() == drift.kept_steps(views.length, 3).tolist() and views.steps[-1] == views.length
    assert np.array_equal(views.rgb[drift.CANON][0], obs["pixels"])  # what the env itself shows at reset
    assert np.array_equal(views.mask[drift.CANON][0], obs["mask"])
    assert not np.array_equal(views.rgb["light=0.5"], views.rgb[drift.CANON])
    assert np.array_equal(views.mask["light=0.5"], views.mask[drift.CANON])  # light: same segmentation
    assert views.mask[drift.CANON].any()
    assert cfg.views == ("light=0.5", "roll 2px")
    assert np.array_equal(views.rgb["roll 2px"][:, :, 2:], views.rgb[drift.CANON][:, :, :-2])  # 2 px to the right
