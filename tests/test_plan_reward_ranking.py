"""``experiments/plan-reward-ranking/ranking.py``: its weight shares and per-state rows on hand-made numbers, and
its refusals (no simulator, no encoder)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fakes import experiment_module
from rclip_policy.common.errors import UnknownNameError


@pytest.fixture(scope="module")
def ranking():
    with experiment_module("plan-reward-ranking/ranking.py", "ranking_experiment") as mod:
        yield mod


def test_top_share_sums_the_weight_on_the_oracles_best(ranking) -> None:
    w = np.array([0.1, 0.2, 0.3, 0.4])
    assert ranking.top_share(w, np.array([4.0, 3.0, 2.0, 1.0]), 2) == pytest.approx(0.3)  # samples 0 and 1
    assert ranking.top_share(w, np.array([1.0, 2.0, 3.0, 4.0]), 1) == pytest.approx(0.4)
    assert math.isnan(ranking.top_share(w, np.array([1.0, 0.0, 0.0, 0.0]), 2))  # 2nd and 3rd tie: undefined
    assert ranking.top_share(w, np.array([1.0, 1.0, 0.0, 0.0]), 2) == pytest.approx(0.3)  # a tie inside is fine


def test_mask_share_and_effective_samples(ranking) -> None:
    w = np.array([0.1, 0.2, 0.3, 0.4])
    assert ranking.mask_share(w, np.array([False, True, False, True])) == pytest.approx(0.6)
    assert math.isnan(ranking.mask_share(w, np.zeros(4, bool)))
    assert ranking.effective_samples(np.full(4, 0.25)) == pytest.approx(4.0)
    assert ranking.effective_samples(np.array([1.0, 0.0, 0.0])) == pytest.approx(1.0)
    assert ranking.effective_samples(np.array([0.5, 0.5, 0.0])) == pytest.approx(2.0)


def test_state_rows_on_hand_made_samples(ranking) -> None:
    k = np.arange(6, dtype=float)
    samples = {ranking.ORACLE: np.array([0.0, 0.0, 0.0, 1.0, 2.0, 3.0]), "good": k, "bad": -k,
               "moved": np.array([0.0, 0.0, 0.0, 0.1, 0.2, 0.3]), "ee_move": k, "ee_approach": -k}
    rows = {r["score"]: r for r in ranking.state_rows(7, samples, (ranking.ORACLE, "good", "bad"), 5.0, 2, 1e-3)}
    good, bad, oracle = rows["good"], rows["bad"], rows[ranking.ORACLE]
    assert good["step"] == 7 and good["n"] == 6 and good["frac_moved"] == pytest.approx(0.5)
    assert good["rho_oracle"] == pytest.approx(np.corrcoef([2, 2, 2, 4, 5, 6], k)[0, 1])  # average ranks for ties
    assert bad["rho_oracle"] == pytest.approx(-good["rho_oracle"])
    assert math.isnan(good["rho_moved"])  # 3 moved < MIN_MOVED
    w_good = np.exp(5.0 * (k - 5.0)) / np.exp(5.0 * (k - 5.0)).sum()
    assert good["share_top"] == pytest.approx(w_good[4:].sum())  # the oracle's top 2: samples 4 and 5
    assert good["share_top_oracle"] == oracle["share_top"] and oracle["rho_oracle"] == pytest.approx(1.0)
    assert bad["share_top"] == pytest.approx(w_good[:2].sum())  # its weights are the mirror image
    assert good["frac_gain"] == 0.5 and good["share_gain"] == pytest.approx(w_good[3:].sum())
    assert good["rho_ee_move"] == pytest.approx(1.0) and good["rho_ee_approach"] == pytest.approx(-1.0)
    assert good["oracle_w"] == pytest.approx(w_good @ samples[ranking.ORACLE]) and good["oracle_mean"] == 1.0
    assert bad["oracle_w"] == pytest.approx(w_good[::-1] @ samples[ranking.ORACLE])
    assert good["spread"] == 5.0 and good["ess"] == pytest.approx(1.0 / np.sum(w_good ** 2))


def test_rho_among_moved_samples_needs_enough_of_them(ranking) -> None:
    k = np.arange(8, dtype=float)
    samples = {ranking.ORACLE: k, "e": k[::-1].copy(), "moved": np.r_[0.0, 0.0, np.ones(6)], "ee_move": k,
               "ee_approach": k}
    (row,) = ranking.state_rows(0, samples, ("e",), 5.0, 2, 1e-3)
    assert row["rho_moved"] == pytest.approx(-1.0) and row["frac_moved"] == pytest.approx(0.75)


@pytest.mark.parametrize("kwargs, error, match", [
    ({"task": "nope"}, UnknownNameError, "valid tasks"),
    ({"encoders": ()}, ValueError, "no encoders"),
    ({"top": 64}, ValueError, "--top must be"),
    ({"steps": (50,)}, ValueError, "--steps must lie"),
])
def test_config_refuses_bad_input(ranking, kwargs, error, match) -> None:
    with pytest.raises(error, match=match):
        ranking.RankingConfig(**kwargs)


def test_encoder_rows_share_the_oracle_rows_budget(ranking) -> None:
    cfg = ranking.RankingConfig(task="turn_on_stove", steps=(20, 0, 20))
    assert cfg.steps == (0, 20) and cfg.plan.tasks == ("turn_on_stove",)
    ecfg = cfg.encoder_plan("alpha")
    assert (ecfg.reward, ecfg.encoder, ecfg.head, ecfg.tasks) == ("liv", "alpha", "identity", ("turn_on_stove",))
    assert (ecfg.noise_std, ecfg.warm_start_kind, ecfg.samples, ecfg.temperature) == (0.1, "reach", 16, 5.0)
