"""Power planning for the pairwise comparisons: how many training seeds x test episodes per task each pair of rows
would need for its observed paired difference to be resolved family-wise.

Model (per task, row r in {A, B}, training seed s, test episode j; the test episodes are the same for both rows)::

    y_r(s, j) = mu_r + a_r(s) + b_r(j) + e_r(s, j)

``a_r`` the training-seed effect (variance ``seed_r``, independent between rows: seeds are not paired), ``b_r`` the
test-episode effect (shared difficulty: only ``episode = Var(b_A - b_B)`` matters) and ``e_r`` the seed x episode
interaction (variance ``residual_r``). With ``S`` seeds per row and ``N`` test episodes, the variance of a task's
paired difference of seed-averaged means is::

    V_t(S, N) = (seed_A + seed_B) / S + episode / N + (residual_A + residual_B) / (S N)

and that of the aggregate (mean over ``T`` tasks) ``V(S, N) = mean_t V_t(S, N) / T``. The components are method of
moments (two-way ANOVA without replication) estimates, truncated at 0: per row, ``residual = MS_res`` and
``seed = (MS_seed - MS_res) / N``; per pair, ``episode = var_j(d_j) - residual_A / S_A - residual_B / S_B`` with
``d_j`` the per-episode difference of the seed-averaged outcomes (``var`` with ddof 1).

Requirement (normal approximation; two-sided, Bonferroni over the ``m`` pairs at family level ``alpha``, power
``1 - beta``)::

    |delta| >= (z_{1 - alpha / (2 m)} + z_{1 - beta}) * sqrt(V(S, N))

so with ``k = (z_{1 - alpha / (2 m)} + z_{1 - beta})^2`` and ``B = T delta^2 / k``, ``S`` seeds per row need
``N >= (episode + residual_sum / S) / (B - seed_sum / S)`` test episodes per task (none suffices when
``seed_sum / S >= B``: then more seeds are needed). ``episodes_now`` is the same requirement under the paired
interval's own model (seeds fixed as they are, only test episodes random): ``N >= k mean_t var_j(d_j) / (T delta^2)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from scipy import stats

from rclip_policy.eval.records import RunRecord
from rclip_policy.eval.stats import Cell, paired_episode_differences

__all__ = ["VarianceComponents", "PowerRow", "row_components", "pair_components", "z_factor", "episodes_needed",
           "seeds_needed", "power_rows", "power_markdown", "power_from_records", "write_power_tables"]

SEED_COUNTS = (2, 5, 10, 20)  # the seed counts per row the plan is given for by default


@dataclass(frozen=True)
class VarianceComponents:
    """Variance components of one pair on one task (or their mean over tasks), as squared fractions.

    Attributes:
        seed_a, seed_b: between-training-seed variance of each row's success rate (per seed).
        episode: between-test-episode variance of the paired difference (per episode).
        residual_a, residual_b: seed x episode interaction variance of each row (per seed and episode).
    """

    seed_a: float
    seed_b: float
    episode: float
    residual_a: float
    residual_b: float

    def variance(self, seeds_a: float, seeds_b: float, episodes: float) -> float:
        """Variance of the task's paired difference with that many seeds per row and test episodes."""
        return (self.seed_a / seeds_a + self.seed_b / seeds_b + self.episode / episodes
                + (self.residual_a / seeds_a + self.residual_b / seeds_b) / episodes)


def row_components(y: np.ndarray) -> tuple[float, float]:
    """(seed, residual) variance components of one row's seeds x episodes outcome table (NaN below 2 x 2)."""
    y = np.asarray(y, dtype=np.float64)
    s, n = y.shape
    if s < 2 or n < 2:
        return float("nan"), float("nan")
    resid = y - y.mean(axis=1, keepdims=True) - y.mean(axis=0, keepdims=True) + y.mean()
    ms_res = float((resid ** 2).sum() / ((s - 1) * (n - 1)))
    ms_seed = float(n * y.mean(axis=1).var(ddof=1))
    return max(0.0, (ms_seed - ms_res) / n), ms_res


def _table(cell: Cell, test_seeds: Sequence[int]) -> np.ndarray:
    """Seeds x episodes outcomes of the training seeds that ran every one of ``test_seeds``."""
    return np.array([[float(runs[t]) for t in test_seeds] for _, runs in sorted(cell.items())
                     if all(t in runs for t in test_seeds)]).reshape(-1, len(test_seeds))


def pair_components(cell_a: Cell, cell_b: Cell) -> tuple[VarianceComponents, float, tuple[int, int, int]]:
    """Variance components of a pair on one task, the variance of its per-episode differences ``var_j(d_j)``,
    and the design they come from (seeds of A, seeds of B, common test episodes) - on the test seeds that every
    training seed of both rows ran."""
    common = sorted(set.intersection(*(set(r) for r in (*cell_a.values(), *cell_b.values()))))
    ya, yb = _table(cell_a, common), _table(cell_b, common)
    d = ya.mean(axis=0) - yb.mean(axis=0)
    var_d = float(d.var(ddof=1)) if d.size > 1 else float("nan")
    (seed_a, res_a), (seed_b, res_b) = row_components(ya), row_components(yb)
    episode = max(0.0, var_d - res_a / len(ya) - res_b / len(yb))
    return VarianceComponents(seed_a, seed_b, episode, res_a, res_b), var_d, (len(ya), len(yb), len(common))


def z_factor(alpha: float, power: float, pairs: int) -> float:
    """``k = (z_{1 - alpha / (2 m)} + z_{power})^2`` for ``m`` = ``pairs`` two-sided Bonferroni tests."""
    return float((stats.norm.ppf(1 - alpha / (2 * max(1, pairs))) + stats.norm.ppf(power)) ** 2)


_TOL = 1e-9  # relative: a requirement met exactly (up to rounding) needs no more episodes / seeds


def _ceil(x: float) -> int:
    return max(1, math.ceil(x - _TOL))


def episodes_needed(diff: float, comps: VarianceComponents, tasks: int, seeds: int, k: float) -> int | None:
    """Test episodes per task that ``seeds`` seeds per row need (None: no number suffices with these seeds)."""
    budget = tasks * diff ** 2 / k
    left = budget - (comps.seed_a + comps.seed_b) / seeds
    if not left > _TOL * budget:  # also NaN components and a zero difference
        return None
    return _ceil((comps.episode + (comps.residual_a + comps.residual_b) / seeds) / left)


def seeds_needed(diff: float, comps: VarianceComponents, tasks: int, k: float) -> int | None:
    """The fewest seeds per row with which some number of test episodes suffices (None: a zero difference)."""
    budget = tasks * diff ** 2 / k
    seed = comps.seed_a + comps.seed_b
    if not budget > 0 or math.isnan(seed):
        return None
    return math.floor(seed / budget + _TOL) + 1


@dataclass(frozen=True)
class PowerRow:
    """The plan for one pair (fractions; episodes are per task).

    Attributes:
        a, b: the rows.
        tasks: tasks with common test episodes.
        seeds: (seeds of A, seeds of B, test episodes) of the current design, the least over tasks.
        diff: the observed paired difference (mean over tasks).
        components: variance components, mean over tasks.
        se_now: standard error of ``diff`` under the model at the current design.
        episodes_now: test episodes per task needed at the current seeds under the paired interval's model.
        plan: (seeds per row, test episodes per task needed or None) for each planned seed count.
        min_seeds: the fewest seeds per row that can resolve it (None: never).
    """

    a: str
    b: str
    tasks: int
    seeds: tuple[int, int, int]
    diff: float
    components: VarianceComponents
    se_now: float
    episodes_now: int | None
    plan: tuple[tuple[int, int | None], ...]
    min_seeds: int | None


def _pair_row(a: str, b: str, cells_a: Mapping[str, Cell], cells_b: Mapping[str, Cell], k: float,
              seed_counts: Sequence[int]) -> PowerRow | None:
    diffs, _ = paired_episode_differences(cells_a, cells_b)
    if not diffs:
        return None
    per_task = [pair_components(cells_a[t], cells_b[t]) for t in diffs]
    comps = VarianceComponents(*(float(np.mean([getattr(c, f.name) for c, _, _ in per_task]))
                                 for f in fields(VarianceComponents)))
    tasks = len(per_task)
    diff = float(np.mean([x.mean() for x in diffs.values()]))
    se_now = math.sqrt(sum(c.variance(*design) for c, _, design in per_task)) / tasks
    var_d = float(np.mean([v for _, v, _ in per_task]))
    now = _ceil(k * var_d / (tasks * diff ** 2)) if diff and not math.isnan(var_d) else None
    design = tuple(int(min(d[i] for _, _, d in per_task)) for i in range(3))
    plan = tuple((s, episodes_needed(diff, comps, tasks, s, k)) for s in seed_counts)
    return PowerRow(a, b, tasks, design, diff, comps, se_now, now, plan, seeds_needed(diff, comps, tasks, k))


def power_rows(cells: Mapping[str, Mapping[str, Cell]], alpha: float = 0.05, power: float = 0.8,
               seed_counts: Sequence[int] = SEED_COUNTS) -> list[PowerRow]:
    """The plan for every pair of rows with a common (task, test seed), in the order of ``cells`` (a before b).

    The family is those pairs (``m`` of them) at level ``alpha``; each is planned for power ``power``.

    Args:
        cells: row (encoder) -> task -> ``stats.Cell``.
        alpha: family-wise two-sided level.
        power: the power wanted per pair.
        seed_counts: the seeds per row to plan the test episodes for.
    """
    if not (0 < alpha < 1 and 0 < power < 1):
        raise ValueError(f"alpha ({alpha}) and power ({power}) must lie strictly between 0 and 1")
    rows = list(cells)
    pairs = [(a, b) for i, a in enumerate(rows) for b in rows[i + 1:]
             if paired_episode_differences(cells[a], cells[b])[0]]
    k = z_factor(alpha, power, len(pairs))
    return [r for a, b in pairs if (r := _pair_row(a, b, cells[a], cells[b], k, seed_counts)) is not None]


def _n(x: int | None) -> str:
    return "never" if x is None else str(x)


def power_markdown(rows: Sequence[PowerRow], alpha: float = 0.05, power: float = 0.8) -> str:
    """Markdown table of ``power_rows``: one line per pair."""
    counts = [s for s, _ in rows[0].plan] if rows else []
    head = ["A", "B", "A - B (pp)", "seeds A/B, episodes now", "SD episode (pp)", "SD seed A/B (pp)",
            "SE now (pp)", "episodes needed, seeds as now", *(f"episodes at {s} seeds (S x N)" for s in counts),
            "min seeds"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        c = r.components
        plan = [f"{n} ({s * n})" if n is not None else "never" for s, n in r.plan]
        sd = {f.name: f"{100 * math.sqrt(getattr(c, f.name)):.1f}" for f in fields(c)}
        cells = [r.a, r.b, f"{100 * r.diff:+.1f}", f"{r.seeds[0]}/{r.seeds[1]}, {r.seeds[2]}", sd["episode"],
                 f"{sd['seed_a']}/{sd['seed_b']}", f"{100 * r.se_now:.1f}", _n(r.episodes_now), *plan, _n(r.min_seeds)]
        lines.append("| " + " | ".join(cells) + " |")
    m = len(rows)
    note = (f"Test episodes per task (and seeds x episodes) each pair needs for its observed paired difference to "
            f"be resolved at family-wise level {alpha:g} (two-sided, Bonferroni over {m} pairs) with power "
            f"{power:g}, by a normal approximation with variance components estimated from the records "
            "(``rclip_policy.eval.power``). 'episodes needed, seeds as now' is the paired interval's own model "
            "(trained policies fixed); the seed columns add the between-seed variance; 'never': no number of "
            "episodes suffices with that many seeds. SD: square roots of the mean variance components.\n\n")
    return note + "\n".join(lines) + "\n"


def power_from_records(records: Sequence[RunRecord], alpha: float = 0.05, power: float = 0.8,
                       seed_counts: Sequence[int] = SEED_COUNTS) -> list[PowerRow]:
    """``power_rows`` of the records' rows (ceiling excluded), in the order of ``pairwise.md``."""
    from rclip_policy.eval.tables import episode_cells, pair_order  # noqa: PLC0415 - tables imports the plots

    cells = episode_cells(records)
    return power_rows({e: cells[e] for e in pair_order(records)}, alpha, power, seed_counts)


def write_power_tables(records: Sequence[RunRecord], out_dir: str | Path, alpha: float = 0.05, power: float = 0.8,
                       seed_counts: Sequence[int] = SEED_COUNTS, rows: Sequence[PowerRow] | None = None
                       ) -> dict[str, Path]:
    """Write ``power.md`` under ``out_dir`` (the best checkpoint's outcomes); returns ``{"power_md": path}``.
    ``rows``: the plan of these records, already made (and filtered); default: ``power_from_records``."""
    rows = power_from_records(records, alpha, power, seed_counts) if rows is None else rows
    if not rows:
        raise ValueError("no two rows share a (task, test seed): nothing to plan (records need details.test_seeds)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "power.md"
    path.write_text("Checkpoint: best on the validation seeds.\n\n" + power_markdown(rows, alpha, power),
                    encoding="utf-8")
    return {"power_md": path}
