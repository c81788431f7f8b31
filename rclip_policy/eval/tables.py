"""Rebuild the result tables from stored run records: Markdown, CSV, and the plots of ``eval.plots``.

* Main table: encoders x tasks. Cell ``mean ± std [CI low, CI high] n=<episodes>`` in percent: mean and std
  over seeds of the per-seed success rates, the 95% CI from a bootstrap over episodes (within seeds). The
  aggregate columns give the mean and the IQM over all (seed, task) runs with a task-stratified bootstrap CI.
  Records of encoder ``expert`` form the ceiling row and ``proprio`` (proprioception-only BC) the floor row.
* Triplet ablation: ``robotic-notriplet`` (without) vs ``robotic`` (with) per task, when both exist.
* Pairwise differences (``pairwise.md`` / ``.csv``): for every two rows but the ceiling, the difference of their
  aggregate means on their common tasks with a bootstrap CI (``stats.pairwise_differences``): the test of
  whether the benchmark separates two encoders (or an encoder from the floor); per pair, and Bonferroni-wide
  for claims about all pairs at once. Next to it, the paired comparison (``stats.paired_differences``): per
  (task, test seed) differences of the seed-averaged outcomes, bootstrapped over test episodes within tasks,
  from the records' ``details.test_seeds`` (``episode_cells``).
* Planning progress (``progress.md`` / ``.csv``, planning records only; ``eval.plan_progress``): how far each
  row's planner moved the task's object toward its goal, where success alone is 0.
* Checkpoints: the main table shows the BEST checkpoint (selected on validation seeds, tested on the test seeds);
  ``main_final.md`` / ``.csv`` the same table for the FINAL checkpoint (``details.final_outcomes``).
* Plots (``eval.plots``): ``success_bars.png`` (best checkpoint, error bars = the tables' CIs) and
  ``success_curve.png`` (mean validation success over BC training per encoder, from the records' ``eval_curve``).

Nothing is recomputed from checkpoints: the tables depend only on the records' per-episode outcomes.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rclip_policy.eval.plan_progress import progress_caption, progress_cell, progress_rows
from rclip_policy.eval.plots import plot_curves, plot_success_bars
from rclip_policy.common.rows import CEILING, SPECIAL_ROWS, row_label, row_role
from rclip_policy.eval.records import BUNDLE_NAME, RunRecord, write_bundle
from rclip_policy.eval.table_notes import balance_note, collision_message, provenance_line
from rclip_policy.eval.stats import (
    AggregateStats,
    Cell,
    CellStats,
    PairDifference,
    aggregate_over_tasks,
    bonferroni,
    cell_stats,
    paired_differences,
    pairwise_differences,
)

__all__ = ["ABLATION", "MIN_SEEDS_TO_JUDGE", "MIN_EPISODES_TO_JUDGE", "Summary", "summarize", "format_cell", "final_checkpoint_records",
           "order_tasks", "episode_cells", "pair_order", "pair_columns", "separation_statement", "write_csv",
           "build_tables"]

ABLATION = ("robotic-notriplet", "robotic")  # (without triplet loss, with triplet loss)


@dataclass
class Summary:
    """Statistics behind the tables.

    Attributes:
        encoders: table rows in order (regular encoders sorted, then ceiling, then floor when present).
        tasks: table columns in order (registry order, then unknown tasks sorted).
        cells: (encoder, task) -> cell statistics.
        aggregates: encoder -> aggregate over the tasks it has.
        runs: (encoder, task) -> per-run (seed) success rates, in seed order.
        confidence, n_resamples, seed: the bootstrap settings used.
    """

    encoders: list[str]
    tasks: list[str]
    cells: dict[tuple[str, str], CellStats]
    aggregates: dict[str, AggregateStats]
    runs: dict[tuple[str, str], list[float]]
    confidence: float = 0.95
    n_resamples: int = 9999
    seed: int = 0


def _group(records: Sequence[RunRecord]) -> dict[tuple[str, str], list[RunRecord]]:
    groups: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    seen: dict[tuple[str, str, int], RunRecord] = {}
    for r in records:
        key = (r.row, r.task, r.seed)
        if key in seen:  # mixing two configs in one cell would silently average them
            raise ValueError(collision_message(seen[key], r))
        seen[key] = r
        if not r.outcomes:
            raise ValueError(f"record {r.run_id or key} has no evaluation outcomes")
        groups[(r.row, r.task)].append(r)
    return {k: sorted(v, key=lambda r: r.seed) for k, v in groups.items()}


def _registry_order() -> list[str]:
    # imported lazily: ``rclip_policy.envs`` pulls in MuJoCo, which table rebuilding should not need
    try:
        from rclip_policy.envs.tasks import TASKS
    except ImportError:
        return []
    return list(TASKS)


def order_tasks(tasks: Iterable[str]) -> list[str]:
    """Tasks in the tables' column order: registry order, then unknown tasks sorted."""
    tasks = set(tasks)
    known = [t for t in _registry_order() if t in tasks]
    return known + sorted(tasks - set(known))


def _order(groups: dict[tuple[str, str], list[RunRecord]]) -> tuple[list[str], list[str]]:
    encs = {e for e, _ in groups}
    enc_order = sorted(encs - set(SPECIAL_ROWS)) + [e for e in SPECIAL_ROWS if e in encs]
    return enc_order, order_tasks(t for _, t in groups)


def summarize(records: Sequence[RunRecord], confidence: float = 0.95, n_resamples: int = 9999,
              seed: int = 0) -> Summary:
    """Per-cell and per-encoder statistics of ``records`` (raises on duplicate (encoder, task, seed))."""
    groups = _group(records)
    encoders, tasks = _order(groups)
    cells = {k: cell_stats([r.outcomes for r in v], confidence, n_resamples, seed) for k, v in groups.items()}
    runs = {k: [r.success for r in v] for k, v in groups.items()}
    aggregates = {}
    for enc in encoders:
        scores = {t: runs[(enc, t)] for t in tasks if (enc, t) in runs}
        aggregates[enc] = aggregate_over_tasks(scores, confidence, n_resamples, seed)
    return Summary(encoders, tasks, cells, aggregates, runs, confidence, n_resamples, seed)


def _pct(x: float) -> str:
    return f"{100.0 * x:.1f}"


def format_cell(c: CellStats | None, *, std: bool = True) -> str:
    """``mean ± std [lo, hi] n=N`` in percent (``mean [lo, hi] n=N`` without ``std``); ``–`` for a missing cell."""
    if c is None:
        return "–"
    spread = f" ± {_pct(c.std)}" if std else ""
    return f"{_pct(c.mean)}{spread} [{_pct(c.ci_low)}, {_pct(c.ci_high)}] n={c.n_episodes}"


def _format_agg(a: AggregateStats, n_tasks: int, which: str) -> str:
    value, (lo, hi) = (a.mean, a.mean_ci) if which == "mean" else (a.iqm, a.iqm_ci)
    partial = f" ({a.n_tasks}/{n_tasks} tasks)" if a.n_tasks < n_tasks else ""
    return f"{_pct(value)} [{_pct(lo)}, {_pct(hi)}]{partial}"


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows]) + "\n"


def _main_markdown(s: Summary) -> str:
    header = ["encoder", *s.tasks, "aggregate mean", "aggregate IQM"]
    rows = [[row_label(e), *(format_cell(s.cells.get((e, t))) for t in s.tasks),
             _format_agg(s.aggregates[e], len(s.tasks), "mean"), _format_agg(s.aggregates[e], len(s.tasks), "iqm")]
            for e in s.encoders]
    note = (f"Success rate (%): mean ± std over seeds, [{100 * s.confidence:g}% bootstrap CI over episodes], "
            "n = evaluation episodes. Aggregates: mean / IQM over (seed, task) runs, CI from a bootstrap over "
            "runs stratified by task (it collapses to the point with one run per task).\n\n")
    return note + balance_note(s.cells, s.encoders, row_label) + _md_table(header, rows)


_CSV_FIELDS = ["encoder", "role", "task", "n_seeds", "n_runs", "n_episodes", "mean_pct", "std_pct", "ci_low_pct",
               "ci_high_pct", "iqm_pct", "iqm_ci_low_pct", "iqm_ci_high_pct"]


def _main_csv_rows(s: Summary) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for e in s.encoders:
        for t in s.tasks:
            c = s.cells.get((e, t))
            if c is not None:
                rows.append({"encoder": e, "role": row_role(e), "task": t, "n_seeds": c.n_seeds,
                             "n_episodes": c.n_episodes, "mean_pct": _pct(c.mean), "std_pct": _pct(c.std),
                             "ci_low_pct": _pct(c.ci_low), "ci_high_pct": _pct(c.ci_high)})
        a = s.aggregates[e]
        rows.append({"encoder": e, "role": row_role(e), "task": "aggregate", "n_runs": a.n_runs,
                     "n_episodes": sum(s.cells[(e, t)].n_episodes for t in s.tasks if (e, t) in s.cells),
                     "mean_pct": _pct(a.mean), "ci_low_pct": _pct(a.mean_ci[0]), "ci_high_pct": _pct(a.mean_ci[1]),
                     "iqm_pct": _pct(a.iqm), "iqm_ci_low_pct": _pct(a.iqm_ci[0]),
                     "iqm_ci_high_pct": _pct(a.iqm_ci[1])})
    return rows


def write_csv(path: Path, fields: list[str], rows: list[dict[str, object]]) -> Path:
    """``rows`` under the header ``fields`` (missing keys blank) to ``path``; returns it."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields, restval="")
        writer.writeheader()
        writer.writerows(rows)
    return path


_ABLATION_FIELDS = ["task", "without_mean_pct", "without_std_pct", "without_ci_low_pct", "without_ci_high_pct",
                    "without_n_episodes", "with_mean_pct", "with_std_pct", "with_ci_low_pct", "with_ci_high_pct",
                    "with_n_episodes", "delta_pp"]


def _ablation_csv_row(task: str, a: CellStats | None, b: CellStats | None, delta: str) -> dict[str, object]:
    row: dict[str, object] = {"task": task, "delta_pp": delta}
    for prefix, c in (("without", a), ("with", b)):
        if c is not None:
            row |= {f"{prefix}_mean_pct": _pct(c.mean), f"{prefix}_std_pct": _pct(c.std),
                    f"{prefix}_ci_low_pct": _pct(c.ci_low), f"{prefix}_ci_high_pct": _pct(c.ci_high),
                    f"{prefix}_n_episodes": c.n_episodes}
    return row


def _ablation(s: Summary) -> tuple[list[list[str]], list[dict[str, object]]]:
    """Markdown rows and CSV rows of the triplet ablation; the aggregate uses the tasks both variants have."""
    without, with_ = ABLATION
    md, rows, common = [], [], []
    for t in s.tasks:
        a, b = s.cells.get((without, t)), s.cells.get((with_, t))
        if a is None and b is None:
            continue
        delta = f"{100.0 * (b.mean - a.mean):+.1f}" if a is not None and b is not None else ""
        common += [t] if delta else []
        md.append([t, format_cell(a), format_cell(b), delta or "–"])
        rows.append(_ablation_csv_row(t, a, b, delta))
    if common:
        ag = [aggregate_over_tasks({t: s.runs[(e, t)] for t in common}, s.confidence, s.n_resamples, s.seed)
              for e in ABLATION]
        delta = f"{100.0 * (ag[1].mean - ag[0].mean):+.1f}"
        label = f"aggregate mean ({len(common)} common tasks)"
        md.append([label, *(_format_agg(x, len(common), "mean") for x in ag), delta])
        rows.append({"task": "aggregate", "without_mean_pct": _pct(ag[0].mean), "with_mean_pct": _pct(ag[1].mean),
                     "without_ci_low_pct": _pct(ag[0].mean_ci[0]), "without_ci_high_pct": _pct(ag[0].mean_ci[1]),
                     "with_ci_low_pct": _pct(ag[1].mean_ci[0]), "with_ci_high_pct": _pct(ag[1].mean_ci[1]),
                     "delta_pp": delta})
    return md, rows


_PAIRWISE_FIELDS = ["a", "b", "common_tasks", "diff_pp", "ci_low_pp", "ci_high_pp", "separated",
                    "bonferroni_ci_low_pp", "bonferroni_ci_high_pp", "separated_bonferroni"]
_PAIRED_FIELDS = ["paired_tasks", "paired_units", "paired_unmatched"] + [f"paired_{f}" for f in _PAIRWISE_FIELDS[3:]]
# A bootstrap over fewer training seeds than this per (row, task) understates the seed spread (two seeds that score
# alike give a point interval), so the separation statement does not judge a pair by it below this count.
MIN_SEEDS_TO_JUDGE = 5
# The paired statement likewise needs enough test episodes per task: with 2 episodes a task, a bootstrap over them
# calls 3 successes against 0 "separated" although an exact sign-flip test gives p = 2**-3 = 0.125 for it.
MIN_EPISODES_TO_JUDGE = 10


def _signed_pp(x: float) -> str:
    return f"{round(100.0 * x, 1) + 0.0:+.1f}"  # + 0.0 turns -0.0 into 0.0


def episode_cells(records: Sequence[RunRecord]) -> dict[str, dict[str, Cell]]:
    """Row -> task -> training seed -> test seed -> outcome, from each record's ``details.test_seeds``.

    Records without test seeds (older records) give no unit (their pairs show as unpaired in the table);
    a record whose test seeds do not match its outcomes one to one raises ``ValueError``.
    """
    cells: dict[str, dict[str, Cell]] = defaultdict(dict)
    for (enc, task), runs in _group(records).items():
        cell = {}
        for r in runs:
            test_seeds = (r.config.get("details") or {}).get("test_seeds")
            if not test_seeds:
                continue
            if len(test_seeds) != len(r.outcomes) or len(set(test_seeds)) != len(test_seeds):
                raise ValueError(f"record {r.run_id or (enc, task, r.seed)}: details.test_seeds "
                                 f"({len(test_seeds)}) must name each of its {len(r.outcomes)} outcomes once")
            cell[r.seed] = {int(t): float(o) for t, o in zip(test_seeds, r.outcomes)}
        cells[enc][task] = cell
    return dict(cells)


def pair_order(records: Sequence[RunRecord]) -> list[str]:
    """The rows of ``pairwise.md`` in order: all but the ceiling, higher aggregate mean first (as ``_pairwise``)."""
    groups = _group(records)
    encoders, tasks = _order(groups)
    means = {e: float(np.concatenate([[r.success for r in groups[(e, t)]] for t in tasks if (e, t) in groups]).mean())
             for e in encoders}
    return sorted((e for e in encoders if e != CEILING), key=lambda e: -means[e])


def pair_columns(p: PairDifference, prefix: str = "") -> dict[str, object]:
    """The CSV columns of one pair (``diff_pp``, its CIs in signed pp, ``separated``...), names after ``prefix``."""
    yes_no = {True: "yes", False: "no"}
    return {f"{prefix}diff_pp": _signed_pp(p.diff), f"{prefix}ci_low_pp": _signed_pp(p.ci[0]),
            f"{prefix}ci_high_pp": _signed_pp(p.ci[1]), f"{prefix}separated": yes_no[p.separated],
            f"{prefix}bonferroni_ci_low_pp": _signed_pp(p.family_ci[0]),
            f"{prefix}bonferroni_ci_high_pp": _signed_pp(p.family_ci[1]),
            f"{prefix}separated_bonferroni": yes_no[p.separated_family]}


def _pairwise(s: Summary, records: Sequence[RunRecord] = ()) -> list[dict[str, object]]:
    """CSV rows of ``stats.pairwise_differences`` for every pair of non-ceiling rows, higher aggregate first,
    with the paired columns of ``stats.paired_differences`` (blank for a pair without a common test episode)."""
    encs = sorted((e for e in s.encoders if e != CEILING), key=lambda e: -s.aggregates[e].mean)
    scores = {e: {t: s.runs[(e, t)] for t in s.tasks if (e, t) in s.runs} for e in encs}
    cells = episode_cells(records)
    paired = {(p.a, p.b): p for p in paired_differences({e: cells.get(e, {}) for e in encs}, s.confidence,
                                                         s.n_resamples, s.seed)}
    rows = []
    for p in pairwise_differences(scores, s.confidence, s.n_resamples, s.seed):
        row = {"a": p.a, "b": p.b, "common_tasks": p.common_tasks} | pair_columns(p)
        row["min_seeds"] = min((len(s.runs[(e, t)]) for t in s.tasks for e in (p.a, p.b)
                                if (p.a, t) in s.runs and (p.b, t) in s.runs), default=0)
        row["min_paired_episodes"] = _min_common_episodes(cells.get(p.a, {}), cells.get(p.b, {}))
        q = paired[(p.a, p.b)]
        row |= {"paired_tasks": q.common_tasks, "paired_units": q.units, "paired_unmatched": q.unmatched}
        rows.append(row | (pair_columns(q, "paired_") if q.units else {}))
    return rows


def _min_common_episodes(a: dict[str, Cell], b: dict[str, Cell]) -> int:
    """The fewest test seeds two rows share on one of their common tasks (0 when they share none)."""
    def seeds(cell: Cell) -> set[int]:
        return set().union(*(set(run) for run in cell.values())) if cell else set()

    counts = [len(seeds(a[t]) & seeds(b[t])) for t in a.keys() & b.keys()]
    return min(counts, default=0)


def _interval(r: dict[str, object], key: str) -> str:
    low, high = r.get(f"{key}_low_pp"), r.get(f"{key}_high_pp")
    return f"[{low}, {high}]" if low is not None else "–"


def _pairwise_markdown(s: Summary, rows: list[dict[str, object]]) -> str:
    m = len(rows)
    m_paired = sum(1 for r in rows if r["paired_units"])
    head = ["A", "B", "tasks", "A - B (pp)", f"{100 * s.confidence:.0f}% CI (pp)", "CI excludes 0",
            f"Bonferroni CI, {m} pairs (pp)", "excludes 0 (Bonferroni)", "paired units", "paired A - B (pp)",
            f"paired {100 * s.confidence:.0f}% CI (pp)", "excludes 0 (paired)",
            f"paired Bonferroni CI, {m_paired} pairs (pp)", "excludes 0 (paired, Bonferroni)"]
    md = [[row_label(str(r["a"])), row_label(str(r["b"])),
           str(r["common_tasks"]), str(r["diff_pp"]), f"[{r['ci_low_pp']}, {r['ci_high_pp']}]", str(r["separated"]),
           f"[{r['bonferroni_ci_low_pp']}, {r['bonferroni_ci_high_pp']}]", str(r["separated_bonferroni"]),
           str(r["paired_units"]), str(r.get("paired_diff_pp", "–")), _interval(r, "paired_ci"),
           str(r.get("paired_separated", "–")), _interval(r, "paired_bonferroni_ci"),
           str(r.get("paired_separated_bonferroni", "–"))]
          for r in rows]
    unpaired = [f"{r['a']} - {r['b']}" for r in rows if not r["paired_units"]]
    paired_note = (
        "\nPaired columns: all rows are tested on the same reset seeds, so each (task, test seed) is a paired "
        "unit. Each row's outcomes are averaged over its training seeds within each test episode (the seeds of "
        "two rows are not paired by anything), and the per-episode differences are bootstrapped over test "
        "episodes within each task, the same episodes for both rows; A - B is the mean over tasks of the "
        "per-task mean difference. This interval is conditional on the trained policies (it sees test-episode "
        "variation, not training-seed variation); the Bonferroni one is at "
        f"{100 * bonferroni(s.confidence, m_paired):.2f}% over the {m_paired} pairs with paired units."
        + (f" No common (task, test seed), not paired: {', '.join(unpaired)}." if unpaired else "") + "\n")
    return ("Difference of aggregate mean success over the common tasks; CI from a bootstrap that resamples each "
            f"row's runs within each task. The plain CI is per pair (uncorrected); the Bonferroni CI is at "
            f"{100 * bonferroni(s.confidence, m):.2f}% so that all {m} pairs hold together at "
            f"{100 * s.confidence:.0f}%.\n\n" + _md_table(head, md) + paired_note + separation_statement(rows))


def separation_statement(rows: Sequence[dict[str, object]]) -> str:
    """One plain paragraph: which pairs of ``_pairwise`` rows are separated family-wise (Bonferroni CI excludes
    0), by the unpaired bootstrap over training seeds (only pairs with ``MIN_SEEDS_TO_JUDGE`` seeds per row and
    task) and by the paired one over test episodes (only pairs sharing ``MIN_EPISODES_TO_JUDGE`` test episodes on
    each common task)."""
    def label(r: dict[str, object]) -> str:
        a, b = (row_label(str(r[k])) for k in ("a", "b"))
        return f"{a} > {b}" if str(r["diff_pp"]).startswith("+") else f"{b} > {a}"

    def listed(key: str, judged: Sequence[dict[str, object]]) -> str:
        hits = [label(r) for r in judged if r.get(key) == "yes"]
        return ", ".join(hits) if hits else "none"

    judged = [r for r in rows if int(r.get("min_seeds", MIN_SEEDS_TO_JUDGE)) >= MIN_SEEDS_TO_JUDGE]
    few = (f"fewer than {MIN_SEEDS_TO_JUDGE} training seeds per row and task, too few for a bootstrap over seeds")
    unpaired = (f"not judged ({few})" if not judged else listed("separated_bonferroni", judged)
                + (f" ({len(rows) - len(judged)} pair(s) not judged: {few})" if len(judged) < len(rows) else ""))
    judged_p = [r for r in rows if int(r.get("min_paired_episodes", MIN_EPISODES_TO_JUDGE)) >= MIN_EPISODES_TO_JUDGE]
    few_p = f"fewer than {MIN_EPISODES_TO_JUDGE} paired test episodes on a task, too few for a bootstrap over them"
    paired = (f"not judged ({few_p})" if not judged_p else listed("paired_separated_bonferroni", judged_p)
              + (f" ({len(rows) - len(judged_p)} pair(s) not judged: {few_p})" if len(judged_p) < len(rows) else ""))
    return (f"\nSeparated family-wise ({len(rows)} pairs, Bonferroni): unpaired over training seeds: {unpaired}; "
            f"paired over test episodes: {paired}. Every other pair is not resolved by these runs.\n")


def _progress_markdown(rows: Sequence[dict[str, object]], s: Summary) -> str:
    """Rows x tasks of ``plan_progress.progress_rows``, in the success table's order."""
    cells = {(r["encoder"], r["task"]): r for r in rows}
    tasks = [t for t in s.tasks if any(k[1] == t for k in cells)]
    encs = [e for e in s.encoders if any(k[0] == e for k in cells)]
    body = [[row_label(e)] + [progress_cell(cells.get((e, t))) for t in tasks] for e in encs]
    return progress_caption(rows, tasks) + _md_table(["row", *tasks], body)


def final_checkpoint_records(records: Sequence[RunRecord]) -> list[RunRecord]:
    """The records with ``outcomes`` of their FINAL checkpoint (``details.final_outcomes``, on
    ``details.final_test_seeds`` when a merged evaluation gave it other seeds than the best's); records without
    one (the expert ceiling) are kept as they are."""
    out = []
    for r in records:
        details = r.config.get("details") or {}
        final = details.get("final_outcomes")
        if final is not None and "final_test_seeds" in details:
            r = replace(r, config=r.config | {"details": details | {"test_seeds": details["final_test_seeds"]}})
        out.append(r if final is None else replace(r, outcomes=[bool(o) for o in final], which_checkpoint="final"))
    return out


def _is_planning(records: Sequence[RunRecord]) -> bool:
    return all(str(r.config.get("protocol", "")).startswith("plan-") for r in records)


def _header(records: Sequence[RunRecord], which: str = "best") -> str:
    """The lines above a table: which checkpoint (for planning records, ``rclip-bench plan``: that there is none)
    and which code and machines made the records (:func:`provenance_line`)."""
    if _is_planning(records):
        kind = "Planned episodes (MPPI with the row's reward; no trained policy, no checkpoint).\n\n"
    else:
        kind = {"best": "Checkpoint: best on the validation seeds.\n\n",
                "final": "Checkpoint: final (last BC step).\n\n"}[which]
    return kind + provenance_line(records)


def build_tables(records: Sequence[RunRecord], out_dir: str | Path, confidence: float = 0.95,
                 n_resamples: int = 9999, seed: int = 0) -> dict[str, Path]:
    """Write the tables and the plot under ``out_dir``.

    Returns:
        ``main_md``, ``main_csv`` (best checkpoint), ``final_md``, ``final_csv`` (final checkpoint), ``plot``,
        ``curve`` (when records have validation curves), ``records`` (the bundle ``records.jsonl`` of every
        record tabulated, so the published tables can be rebuilt from the output folder alone) and, when both
        ablation encoders have records, ``ablation_md`` and ``ablation_csv``; with two or more non-ceiling rows,
        ``pairwise_md`` and ``pairwise_csv``; for planning records with final distances, ``progress_md`` and
        ``progress_csv`` (``eval.plan_progress``): name -> written path.
    """
    if not records:
        raise ValueError("no records to tabulate")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = summarize(records, confidence, n_resamples, seed)
    paths = {"main_md": out / "main.md", "main_csv": out / "main.csv"}
    paths["main_md"].write_text(_header(records) + _main_markdown(s), encoding="utf-8")
    write_csv(paths["main_csv"], _CSV_FIELDS, _main_csv_rows(s))
    final = summarize(final_checkpoint_records(records), confidence, n_resamples, seed)
    paths["final_md"], paths["final_csv"] = out / "main_final.md", out / "main_final.csv"
    paths["final_md"].write_text(_header(records, "final") + _main_markdown(final), encoding="utf-8")
    write_csv(paths["final_csv"], _CSV_FIELDS, _main_csv_rows(final))
    curve = plot_curves(records, out / "success_curve.png", row_label)
    if curve is not None:
        paths["curve"] = curve
    if all(e in s.aggregates for e in ABLATION):
        header = ["task", f"without triplet ({ABLATION[0]})", f"with triplet ({ABLATION[1]})", "Δ (pp)"]
        md_rows, csv_rows = _ablation(s)
        paths["ablation_md"] = out / "ablation_triplet.md"
        paths["ablation_md"].write_text(_md_table(header, md_rows), encoding="utf-8")
        paths["ablation_csv"] = out / "ablation_triplet.csv"
        write_csv(paths["ablation_csv"], _ABLATION_FIELDS, csv_rows)
    pairs = _pairwise(s, records)
    if pairs:
        paths["pairwise_md"], paths["pairwise_csv"] = out / "pairwise.md", out / "pairwise.csv"
        paths["pairwise_md"].write_text(_header(records) + _pairwise_markdown(s, pairs),
                                        encoding="utf-8")
        write_csv(paths["pairwise_csv"], _PAIRWISE_FIELDS + _PAIRED_FIELDS + ["min_seeds", "min_paired_episodes"],
                  pairs)
    progress = progress_rows(records, row_label) if _is_planning(records) else []
    if progress:
        paths["progress_md"], paths["progress_csv"] = out / "progress.md", out / "progress.csv"
        paths["progress_md"].write_text(_header(records) + _progress_markdown(progress, s), encoding="utf-8")
        write_csv(paths["progress_csv"], list(progress[0]), progress)
    paths["plot"] = plot_success_bars(s, out / "success_bars.png", "best checkpoint (selected on validation seeds)",
                                      row_label)
    paths["records"] = write_bundle(out / BUNDLE_NAME, records)
    return paths
