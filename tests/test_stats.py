"""Success statistics on hand-checkable outcome arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rclip_policy.eval.stats import (
    aggregate_over_tasks,
    bonferroni,
    cell_stats,
    difference_of_means,
    pairwise_differences,
    iqm,
    stratified_bootstrap_ci,
    success_rate,
)


def test_success_rate_and_iqm() -> None:
    assert success_rate([True, False, True, True]) == 0.75
    assert math.isnan(success_rate([]))
    # 8 values, 25% cut each side -> drop 1, 2 and 7, 8 -> mean(3, 4, 5, 6) = 4.5
    assert iqm([8, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    # an outlier does not move the IQM: mean(0.2, 0.2) = 0.2
    assert iqm([0.2, 0.2, 0.2, 100.0]) == pytest.approx(0.2)


def test_cell_mean_std_counts() -> None:
    # seed rates 2/4 = 0.5 and 1/4 = 0.25: mean 0.375, population std 0.125, sample std sqrt(2 * 0.125^2)
    c = cell_stats([[True, True, False, False], [True, False, False, False]], n_resamples=999)
    assert (c.mean, c.std, c.n_seeds, c.n_episodes) == (0.375, 0.125, 2, 8)
    sample_std = cell_stats([[1, 1, 0, 0], [1, 0, 0, 0]], ddof=1, n_resamples=999).std
    assert sample_std == pytest.approx(0.125 * math.sqrt(2))
    assert c.ci_low <= c.mean <= c.ci_high and c.ci_low >= 0.0 and c.ci_high <= 1.0
    # the mean is the mean over seeds, not over pooled episodes: (1/1 + 0/3) / 2 = 0.5 (pooled would be 0.25)
    assert cell_stats([[1], [0, 0, 0]], n_resamples=999).mean == 0.5


def test_cell_ci_degenerate_and_stratified() -> None:
    all_ok = cell_stats([[True] * 5, [True] * 3])
    assert (all_ok.ci_low, all_ok.ci_high) == (1.0, 1.0)
    # each seed constant (all successes / all failures): resampling episodes WITHIN seeds cannot move the
    # mean of seed rates, so the CI collapses on 0.5; a pooled bootstrap would give a wide interval
    mixed = cell_stats([[1] * 10, [0] * 10])
    assert (mixed.mean, mixed.std, mixed.ci_low, mixed.ci_high) == (0.5, 0.5, 0.5, 0.5)


def test_cell_ci_matches_binomial_quantiles() -> None:
    # one seed, 100 episodes, 50 successes: the bootstrap distribution of the mean is Binomial(100, 0.5) / 100,
    # whose 2.5% / 97.5% quantiles are 0.40 / 0.60
    c = cell_stats([[1, 0] * 50], n_resamples=9999, seed=1)
    assert c.ci_low == pytest.approx(0.40, abs=0.011) and c.ci_high == pytest.approx(0.60, abs=0.011)
    again = cell_stats([[1, 0] * 50], n_resamples=9999, seed=1)
    assert (again.ci_low, again.ci_high) == (c.ci_low, c.ci_high)  # seeded: reproducible
    # 90% CI is narrower: quantiles 0.42 / 0.58
    c90 = cell_stats([[1, 0] * 50], confidence=0.9, seed=1)
    assert c90.ci_low == pytest.approx(0.42, abs=0.011) and c90.ci_high == pytest.approx(0.58, abs=0.011)


def test_aggregate_over_tasks_hand_values() -> None:
    scores = {"a": [0.1, 0.2, 0.3], "b": [0.5], "c": [0.9, 0.8]}
    agg = aggregate_over_tasks(scores, n_resamples=999)
    # mean of the 6 runs = 2.8 / 6; IQM of sorted (.1 .2 .3 .5 .8 .9): cut 1 each side -> mean(.2 .3 .5 .8) = .45
    assert agg.mean == pytest.approx(2.8 / 6) and agg.iqm == pytest.approx(0.45)
    assert (agg.n_runs, agg.n_tasks) == (6, 3)
    assert agg.mean_ci[0] < agg.mean < agg.mean_ci[1] and agg.iqm_ci[0] <= agg.iqm <= agg.iqm_ci[1]
    # stratified by task: resampling runs within a task whose runs agree moves nothing
    flat = aggregate_over_tasks({"a": [0.0, 0.0], "b": [1.0, 1.0]})
    assert flat.mean_ci == (0.5, 0.5) and flat.iqm_ci == (0.5, 0.5)


def test_aggregate_ci_bounds_for_one_free_task() -> None:
    # task b fixed (one run); task a resampled: mean = (a1 + a2 + 0.6) / 3 with (a1, a2) drawn from {0, 0.3}:
    # possible values 0.2, 0.3, 0.4 -> the 95% percentile CI spans exactly [0.2, 0.4]
    agg = aggregate_over_tasks({"a": [0.0, 0.3], "b": [0.6]}, seed=0)
    assert agg.mean == pytest.approx(0.3)
    assert agg.mean_ci == pytest.approx((0.2, 0.4))


def test_stratified_bootstrap_custom_statistic() -> None:
    lo, hi = stratified_bootstrap_ci([np.array([0.0, 1.0])], lambda s, axis: np.max(s[0], axis=axis),
                                     n_resamples=999)
    # max of a size-2 resample of {0, 1} is 0 with probability 1/4, 1 otherwise -> 95% CI [0, 1]
    assert (lo, hi) == (0.0, 1.0)


def test_errors() -> None:
    with pytest.raises(ValueError):
        cell_stats([])
    with pytest.raises(ValueError):
        cell_stats([[1, 0], []])
    with pytest.raises(ValueError):
        aggregate_over_tasks({"a": []})


def test_difference_of_means_by_hand() -> None:
    # common tasks a, b (c only in B): A pools [0.5, 0.7, 0.1], B [0.1, 0.3, 0.1] -> 13/30 - 5/30 = 0.2667.
    # Resampling task a of each encoder: A's sum 1.0 / 1.2 / 1.4, B's 0.2 / 0.4 / 0.6, each with p 1/4, 1/2, 1/4,
    # so the difference (SA - SB) / 3 ranges over [0.4/3, 1.2/3]; each extreme has p 1/16 > 2.5%.
    diff, (lo, hi) = difference_of_means({"a": [0.5, 0.7], "b": [0.1]}, {"a": [0.1, 0.3], "b": [0.1], "c": [1.0]},
                                         n_resamples=1999)
    assert diff == pytest.approx(0.8 / 3)
    assert (lo, hi) == (pytest.approx(0.4 / 3), pytest.approx(1.2 / 3))
    same = difference_of_means({"t": [0.2, 0.4, 0.6]}, {"t": [0.2, 0.4, 0.6]}, n_resamples=999)
    assert same[0] == 0.0 and same[1][0] < 0 < same[1][1]
    assert difference_of_means({"t": [1.0, 1.0]}, {"t": [0.0]}) == (1.0, (1.0, 1.0))  # nothing varies
    with pytest.raises(ValueError, match="at least one task"):
        difference_of_means({"t": [1.0]}, {"u": [1.0]})


def test_pairwise_differences_cover_every_pair_with_a_common_task() -> None:
    scores = {"a": {"t1": [1.0, 1.0, 0.9], "t2": [0.9, 1.0, 1.0]},
              "b": {"t1": [0.0, 0.1, 0.0], "t2": [0.1, 0.0, 0.0]},
              "c": {"t1": [0.1, 0.0, 0.1]},
              "d": {"t3": [0.5]}}  # no task in common with anyone: no pair
    pairs = pairwise_differences(scores, n_resamples=999)
    assert [(p.a, p.b, p.common_tasks) for p in pairs] == [("a", "b", 2), ("a", "c", 1), ("b", "c", 1)]
    ab = pairs[0]
    assert ab.diff == pytest.approx(np.mean([1, 1, .9, .9, 1, 1]) - np.mean([0, .1, 0, .1, 0, 0]))
    assert ab.separated and ab.separated_family
    assert ab.family_confidence == pytest.approx(bonferroni(0.95, 3)) == pytest.approx(1 - 0.05 / 3)
    for p in pairs:  # the family-wise interval is the wider one
        assert p.family_ci[0] <= p.ci[0] <= p.diff <= p.ci[1] <= p.family_ci[1]
    assert pairs[0].ci == difference_of_means(scores["a"], scores["b"], n_resamples=999)[1]
    assert bonferroni(0.95, 0) == 0.95
