"""Success statistics: per-cell mean / std over seeds / bootstrap CI, and aggregates over tasks.

Pure functions on arrays of per-episode outcomes (bools or 0/1) and per-run success rates, built on scipy only
(rliable 1.2.0 pulls arch 7.x, which fails under pandas 3).

* A *cell* is one (encoder, task): several seeds, each with its evaluation episodes. Its mean is the mean of
  the per-seed success rates (the "mean +- std over seeds" the papers report); its CI resamples episodes
  within each seed (a stratified bootstrap, ``scipy.stats.bootstrap`` with one sample per seed).
* *Pairwise differences* (``pairwise_differences``): for every two rows, the difference of their aggregate means
  on their common tasks with a task-stratified bootstrap CI, per pair and Bonferroni-wide (all pairs at once).
* *Paired differences* (``paired_differences``): all rows are tested on the same reset seeds, so the unit of
  comparison is one test episode (task, test seed). Each row's outcomes are first averaged over its training
  seeds within each test episode; the per-episode differences are then bootstrapped, resampling test episodes
  within each task (stratified), the same episodes for both rows (paired). Averaging over seeds first, rather
  than pairing seed s of one row with seed s of the other: the training seeds of two encoders are linked by
  nothing physical (their labels are arbitrary, and the counts may differ), so any seed pairing would make the
  result depend on a labelling; the test resets are what both rows really share. The interval is therefore
  conditional on the trained policies (it sees test-episode variation, not training-seed variation); the
  unpaired one resamples runs within tasks and sees the seeds but not the episodes. ``eval.power`` models both.
* The *aggregate* over tasks follows rliable's recipe: per-run scores (a run = one seed on one task), mean and
  interquartile mean (``trim_mean(x, 0.25)``) over all runs, with a bootstrap that resamples runs within each
  task (stratified by task).

CIs use the percentile method by default: BCa is unstable (and warns) on the all-0 / all-1 outcomes common in
robot success rates. Strata with a single observation are held fixed (there is nothing to resample).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = ["CellStats", "AggregateStats", "PairDifference", "success_rate", "iqm", "stratified_bootstrap_ci",
           "cell_stats", "aggregate_over_tasks", "difference_of_means", "bonferroni", "pairwise_differences", "Cell",
           "PairedDifference", "episode_means", "paired_episode_values", "paired_episode_differences",
           "paired_difference", "paired_ratio", "paired_differences"]


@dataclass(frozen=True)
class CellStats:
    """Statistics of one (encoder, task) cell, as fractions in [0, 1].

    Attributes:
        mean: mean over seeds of the per-seed success rates.
        std: std over seeds of those rates (``ddof`` as requested; 0 with one seed).
        n_seeds: number of seeds.
        n_episodes: total evaluation episodes.
        ci_low, ci_high: bootstrap confidence interval of ``mean`` (episodes resampled within seeds).
    """

    mean: float
    std: float
    n_seeds: int
    n_episodes: int
    ci_low: float
    ci_high: float


@dataclass(frozen=True)
class AggregateStats:
    """Aggregate over tasks of per-run scores, as fractions in [0, 1].

    Attributes:
        mean, mean_ci: mean over all runs and its stratified-bootstrap CI (low, high).
        iqm, iqm_ci: interquartile mean (25% trimmed each side) and its CI.
        n_runs: number of runs (seed x task).
        n_tasks: number of tasks.
    """

    mean: float
    mean_ci: tuple[float, float]
    iqm: float
    iqm_ci: tuple[float, float]
    n_runs: int
    n_tasks: int


def success_rate(outcomes: Sequence[bool] | np.ndarray) -> float:
    """Fraction of successful episodes (NaN for none)."""
    x = np.asarray(outcomes, dtype=np.float64)
    return float(x.mean()) if x.size else float("nan")


def iqm(scores: Sequence[float] | np.ndarray, axis: int = -1) -> np.ndarray | float:
    """Interquartile mean: the mean of the middle 50% (``scipy.stats.trim_mean(x, 0.25)``)."""
    return stats.trim_mean(np.asarray(scores, dtype=np.float64), 0.25, axis=axis)


def stratified_bootstrap_ci(
    strata: Sequence[np.ndarray],
    statistic: Callable[[Sequence[np.ndarray], int], np.ndarray],
    confidence: float = 0.95,
    n_resamples: int = 9999,
    seed: int = 0,
    method: str = "percentile",
) -> tuple[float, float]:
    """Bootstrap CI of ``statistic(strata, axis)``, resampling each stratum independently.

    ``statistic`` receives the list of strata (resampled ones with a leading batch axis; singleton strata
    broadcast) and the sample axis (-1), and must be vectorised along the other axes.
    """
    strata = [np.asarray(s, dtype=np.float64).reshape(-1) for s in strata]
    point = float(statistic(strata, -1))
    free = [i for i, s in enumerate(strata) if s.size > 1]
    if not free or all(np.all(strata[i] == strata[i][0]) for i in free):
        return point, point  # nothing varies under resampling

    def resampled(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        full = list(strata)
        batch = samples[0].shape[:-1]
        for i, s in zip(free, samples):
            full[i] = s
        for i in set(range(len(strata))) - set(free):
            full[i] = np.broadcast_to(strata[i], (*batch, 1))
        return statistic(full, axis)

    res = stats.bootstrap([strata[i] for i in free], resampled, n_resamples=n_resamples, vectorized=True,
                          confidence_level=confidence, method=method, rng=np.random.default_rng(seed), axis=-1)
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _mean_of_means(strata: Sequence[np.ndarray], axis: int) -> np.ndarray:
    return np.mean(np.stack(np.broadcast_arrays(*[np.mean(s, axis=axis) for s in strata])), axis=0)


def cell_stats(per_seed_outcomes: Sequence[Sequence[bool]], confidence: float = 0.95, n_resamples: int = 9999,
               seed: int = 0, ddof: int = 0) -> CellStats:
    """Statistics of one cell from its per-seed lists of episode outcomes.

    Args:
        per_seed_outcomes: one sequence of episode outcomes (bool / 0-1) per seed; none may be empty.
        confidence: CI level.
        n_resamples: bootstrap resamples.
        seed: bootstrap RNG seed.
        ddof: delta degrees of freedom of the std over seeds (0: population std, numpy's default).
    """
    strata = [np.asarray(o, dtype=np.float64).reshape(-1) for o in per_seed_outcomes]
    if not strata or any(s.size == 0 for s in strata):
        raise ValueError("cell_stats needs at least one seed and no seed without episodes")
    rates = np.array([s.mean() for s in strata])
    std = float(rates.std(ddof=ddof)) if len(rates) > ddof else float("nan")
    lo, hi = stratified_bootstrap_ci(strata, _mean_of_means, confidence, n_resamples, seed)
    return CellStats(float(rates.mean()), std, len(strata), int(sum(s.size for s in strata)), lo, hi)


def _pooled(fn: Callable[[np.ndarray, int], np.ndarray]) -> Callable[[Sequence[np.ndarray], int], np.ndarray]:
    def statistic(strata: Sequence[np.ndarray], axis: int) -> np.ndarray:
        batch = np.broadcast_shapes(*[s.shape[:-1] for s in strata])
        return fn(np.concatenate([np.broadcast_to(s, (*batch, s.shape[-1])) for s in strata], axis=-1), axis)

    return statistic


def aggregate_over_tasks(per_task_scores: Mapping[str, Sequence[float]], confidence: float = 0.95,
                         n_resamples: int = 9999, seed: int = 0) -> AggregateStats:
    """Mean and IQM over all runs of all tasks, with CIs from a bootstrap stratified by task.

    Args:
        per_task_scores: task -> per-run scores (e.g. success rate of each seed).
        confidence: CI level.
        n_resamples: bootstrap resamples.
        seed: bootstrap RNG seed.
    """
    strata = [np.asarray(v, dtype=np.float64).reshape(-1) for v in per_task_scores.values()]
    if not strata or any(s.size == 0 for s in strata):
        raise ValueError("aggregate_over_tasks needs at least one task and one run per task")
    mean_fn = _pooled(lambda x, axis: np.mean(x, axis=axis))
    iqm_fn = _pooled(lambda x, axis: iqm(x, axis=axis))
    pooled = np.concatenate(strata)
    return AggregateStats(
        mean=float(pooled.mean()),
        mean_ci=stratified_bootstrap_ci(strata, mean_fn, confidence, n_resamples, seed),
        iqm=float(iqm(pooled)),
        iqm_ci=stratified_bootstrap_ci(strata, iqm_fn, confidence, n_resamples, seed),
        n_runs=int(pooled.size),
        n_tasks=len(strata),
    )


def difference_of_means(scores_a: Mapping[str, Sequence[float]], scores_b: Mapping[str, Sequence[float]],
                        confidence: float = 0.95, n_resamples: int = 9999, seed: int = 0) -> tuple[float, tuple[float, float]]:
    """Mean over all runs of ``a`` minus that of ``b`` on their common tasks, with a bootstrap CI.

    Each encoder's runs are resampled within each task, independently of the other encoder's (an unpaired,
    task-stratified bootstrap: the same scheme as ``aggregate_over_tasks``, applied to the difference). Two
    encoders are separated at this level when the interval excludes 0; overlapping marginal intervals do not
    imply that they are not.

    Args:
        scores_a, scores_b: task -> per-run scores; only tasks in both count.
    """
    common = [t for t in scores_a if t in scores_b]
    if not common:
        raise ValueError("difference_of_means needs at least one task that both score")
    strata = [np.asarray(m[t], dtype=np.float64).reshape(-1) for m in (scores_a, scores_b) for t in common]
    if any(x.size == 0 for x in strata):
        raise ValueError("difference_of_means needs one run per task and encoder at least")
    k = len(common)
    pooled_mean = _pooled(lambda x, axis: np.mean(x, axis=axis))

    def diff(parts: Sequence[np.ndarray], axis: int) -> np.ndarray:
        return pooled_mean(parts[:k], axis) - pooled_mean(parts[k:], axis)

    point = float(np.concatenate(strata[:k]).mean() - np.concatenate(strata[k:]).mean())
    return point, stratified_bootstrap_ci(strata, diff, confidence, n_resamples, seed)


def bonferroni(confidence: float, pairs: int) -> float:
    """The per-pair confidence that makes ``pairs`` intervals hold together at ``confidence``."""
    return 1 - (1 - confidence) / max(1, pairs)


@dataclass(frozen=True)
class PairDifference:
    """Aggregate mean of ``a`` minus that of ``b`` on their common tasks, as fractions.

    Attributes:
        a, b: the two rows (encoder names).
        common_tasks: number of tasks both have runs on.
        diff: the point difference.
        ci: its bootstrap CI at the requested confidence (per pair, uncorrected).
        family_ci: its CI at the Bonferroni confidence of all the pairs compared together.
        family_confidence: that confidence.
    """

    a: str
    b: str
    common_tasks: int
    diff: float
    ci: tuple[float, float]
    family_ci: tuple[float, float]
    family_confidence: float

    @property
    def separated(self) -> bool:
        """The per-pair CI excludes 0."""
        return self.ci[0] > 0 or self.ci[1] < 0

    @property
    def separated_family(self) -> bool:
        """The Bonferroni CI excludes 0."""
        return self.family_ci[0] > 0 or self.family_ci[1] < 0


def pairwise_differences(scores: Mapping[str, Mapping[str, Sequence[float]]], confidence: float = 0.95,
                         n_resamples: int = 9999, seed: int = 0) -> list[PairDifference]:
    """``difference_of_means`` for every pair of rows (in the order of ``scores``: a before b) with a common task.

    Each pair also gets a Bonferroni interval (confidence 1 - alpha / m for m pairs), so that a claim about
    several pairs at once can be read off at family-wise level alpha.

    Args:
        scores: row (encoder) -> task -> per-run scores.
    """
    rows = list(scores)
    common = {(a, b): len(scores[a].keys() & scores[b].keys()) for i, a in enumerate(rows) for b in rows[i + 1:]}
    pairs = [ab for ab, n in common.items() if n]
    family = bonferroni(confidence, len(pairs))
    out = []
    for a, b in pairs:
        diff, ci = difference_of_means(scores[a], scores[b], confidence, n_resamples, seed)
        _, family_ci = difference_of_means(scores[a], scores[b], family, n_resamples, seed)
        out.append(PairDifference(a, b, common[(a, b)], diff, ci, family_ci, family))
    return out


Cell = Mapping[int, Mapping[int, float]]
"""One (row, task) cell, for pairing: training seed -> test (reset) seed -> outcome (0/1)."""


def episode_means(cell: Cell) -> dict[int, float]:
    """Test seed -> mean outcome over the cell's training seeds that ran that test episode."""
    runs: dict[int, list[float]] = {}
    for by_test_seed in cell.values():
        for test_seed, outcome in by_test_seed.items():
            runs.setdefault(test_seed, []).append(float(outcome))
    return {t: float(np.mean(v)) for t, v in runs.items()}


def paired_episode_values(cells_a: Mapping[str, Cell],
                          cells_b: Mapping[str, Cell]) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], int]:
    """Per task, ``a``'s and ``b``'s seed-averaged outcomes on each test seed both ran (sorted by test seed).

    Args:
        cells_a, cells_b: task -> cell (``Cell``) of each row.

    Returns:
        task -> (a's, b's) per-episode values (tasks without a common test seed left out), and the number of
        (task, test seed) units of either row that have no partner in the other (reported, never used).
    """
    values, unmatched = {}, 0
    for task in cells_a.keys() | cells_b.keys():
        ma, mb = episode_means(cells_a.get(task, {})), episode_means(cells_b.get(task, {}))
        common = sorted(ma.keys() & mb.keys())
        unmatched += len(ma) + len(mb) - 2 * len(common)
        if common:
            values[task] = (np.array([ma[t] for t in common]), np.array([mb[t] for t in common]))
    return dict(sorted(values.items())), unmatched


def paired_episode_differences(cells_a: Mapping[str, Cell],
                               cells_b: Mapping[str, Cell]) -> tuple[dict[str, np.ndarray], int]:
    """Per task, ``a``'s minus ``b``'s seed-averaged outcome on each test seed both ran (``paired_episode_values``
    subtracted), and the unmatched units."""
    values, unmatched = paired_episode_values(cells_a, cells_b)
    return {task: va - vb for task, (va, vb) in values.items()}, unmatched


def paired_difference(cells_a: Mapping[str, Cell], cells_b: Mapping[str, Cell], confidence: float = 0.95,
                      n_resamples: int = 9999, seed: int = 0) -> tuple[float, tuple[float, float]]:
    """Mean over tasks of the per-task mean paired difference ``a - b``, with a paired, task-stratified
    bootstrap CI (test episodes resampled within each task, the same episodes for both rows).

    Raises ``ValueError`` when the rows share no (task, test seed) unit.
    """
    diffs, _ = paired_episode_differences(cells_a, cells_b)
    if not diffs:
        raise ValueError("paired_difference needs a (task, test seed) that both rows ran; records without "
                         "details.test_seeds cannot be paired")
    strata = list(diffs.values())
    return float(_mean_of_means(strata, -1)), stratified_bootstrap_ci(strata, _mean_of_means, confidence,
                                                                      n_resamples, seed)


def paired_ratio(cells_a: Mapping[str, Cell], cells_b: Mapping[str, Cell], confidence: float = 0.95,
                 n_resamples: int = 9999, seed: int = 0) -> tuple[float, tuple[float, float]]:
    """``a``'s over ``b``'s success on the (task, test seed) units both ran (each the mean over tasks of the
    per-task mean), with a paired, task-stratified percentile bootstrap CI: one resample of each task's episodes
    serves both rows, so what they share (the episode's difficulty) cancels as in ``paired_difference``.

    The robustness table's retained fraction (shifted over canonical). NaN, with a NaN interval, when ``b``
    never succeeds on those units (nothing to retain). A resample in which ``b`` never succeeds has no ratio: such
    resamples are left out (the interval is conditional on ``b`` > 0), and when they are more than 1% of all
    the interval is NaN (too few successes to bound a ratio). Raises ``ValueError`` when the rows share no
    (task, test seed) unit.
    """
    values, _ = paired_episode_values(cells_a, cells_b)
    if not values:
        raise ValueError("paired_ratio needs a (task, test seed) that both rows ran")
    num, den = [va.mean() for va, _ in values.values()], [vb.mean() for _, vb in values.values()]
    if np.mean(den) <= 0:
        return math.nan, (math.nan, math.nan)
    point = float(np.mean(num) / np.mean(den))
    # scipy.stats.bootstrap cannot leave undefined resamples out, so the (few) index draws are made here
    rng = np.random.default_rng(seed)
    sum_a, sum_b = np.zeros(n_resamples), np.zeros(n_resamples)
    for va, vb in values.values():
        idx = rng.integers(0, va.size, size=(n_resamples, va.size))
        sum_a += va[idx].mean(axis=1)
        sum_b += vb[idx].mean(axis=1)
    ok = sum_b > 0
    if ok.mean() < 0.99:
        return point, (math.nan, math.nan)
    ratios = sum_a[ok] / sum_b[ok]  # the mean over tasks' 1 / n_tasks cancels
    tail = 100 * (1 - confidence) / 2
    lo, hi = np.percentile(ratios, [tail, 100 - tail])
    return point, (float(lo), float(hi))


@dataclass(frozen=True)
class PairedDifference(PairDifference):
    """``PairDifference`` of the paired comparison (``common_tasks``: tasks with a common test seed).

    Attributes:
        units: paired (task, test seed) units used.
        unmatched: units of either row without a partner in the other (not used).

    A pair without a common unit has ``units`` 0 and NaN ``diff`` and intervals (never separated).
    """

    units: int = 0
    unmatched: int = 0


def paired_differences(cells: Mapping[str, Mapping[str, Cell]], confidence: float = 0.95,
                       n_resamples: int = 9999, seed: int = 0) -> list[PairedDifference]:
    """``paired_difference`` for every pair of rows (in the order of ``cells``: a before b).

    Pairs with a common (task, test seed) form the Bonferroni family (m of them: each pair's family interval
    is at confidence 1 - alpha / m); pairs without one are listed too, with NaN values and ``units`` 0.

    Args:
        cells: row (encoder) -> task -> ``Cell``.
    """
    rows = list(cells)
    pairs = [(a, b) for i, a in enumerate(rows) for b in rows[i + 1:]]
    units = {ab: paired_episode_differences(cells[ab[0]], cells[ab[1]]) for ab in pairs}
    family = bonferroni(confidence, sum(1 for d, _ in units.values() if d))
    out = []
    for (a, b), (diffs, unmatched) in units.items():
        n = sum(x.size for x in diffs.values())
        if not n:
            nan = float("nan")
            out.append(PairedDifference(a, b, 0, nan, (nan, nan), (nan, nan), family, 0, unmatched))
            continue
        diff, ci = paired_difference(cells[a], cells[b], confidence, n_resamples, seed)
        _, family_ci = paired_difference(cells[a], cells[b], family, n_resamples, seed)
        out.append(PairedDifference(a, b, len(diffs), diff, ci, family_ci, family, n, unmatched))
    return out
