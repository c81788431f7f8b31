"""How much does pairing on the shared test resets buy, and how many test episodes carry information?

For every task of a records bundle: each row's success on each test seed, averaged over its training seeds; per
pair of rows the correlation of those per-seed rates and the variance ratio var(a - b) / (var(a) + var(b)) (the
paired interval's variance relative to an unpaired one over the same episodes: 1 without shared difficulty, 0 when
the rows fail and succeed on the same resets); and the test seeds the expert fails, with what the other rows
score there. Prints Markdown. See README.md.

    python experiments/paired-design/paired_design.py results/kitchen-per-task-mount10-sweep/records.jsonl
"""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rclip_policy.common.rows import CEILING
from rclip_policy.eval.records import RunRecord, load_records
from rclip_policy.eval.stats import episode_means
from rclip_policy.eval.tables import episode_cells


def per_seed_rates(records: Sequence[RunRecord], task: str) -> tuple[list[int], dict[str, np.ndarray]]:
    """The test seeds every row of ``task`` shares, and per row its success on each, averaged over training seeds
    (``tables.episode_cells`` + ``stats.episode_means``, the paired statistic's own inputs)."""
    means = {row: episode_means(tasks[task]) for row, tasks in episode_cells(records).items() if task in tasks}
    shared = sorted(set.intersection(*(set(m) for m in means.values()))) if means else []
    return shared, {row: np.array([m[t] for t in shared]) for row, m in means.items()}


def pair_stats(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(Pearson r of the per-seed rates, var(a - b) / (var(a) + var(b))); NaN where a row does not vary."""
    denom = np.var(a, ddof=1) + np.var(b, ddof=1)
    ratio = float(np.var(a - b, ddof=1) / denom) if denom > 0 else float("nan")
    r = float(np.corrcoef(a, b)[0, 1]) if np.std(a) > 0 and np.std(b) > 0 else float("nan")
    return r, ratio


def report(records: Sequence[RunRecord]) -> str:
    """The Markdown report: per task, the pairs' correlation and variance ratio, then the expert's failures."""
    lines = []
    for task in sorted({r.task for r in records}):
        shared, rates = per_seed_rates(records, task)
        rows = [e for e in sorted(rates) if e != CEILING]
        lines += [f"## {task} ({len(shared)} shared test seeds)", "", "| A | B | r | var ratio |", "|---|---|---|---|"]
        for a, b in itertools.combinations(rows, 2):
            r, ratio = pair_stats(rates[a], rates[b])
            lines.append(f"| {a} | {b} | {r:.2f} | {ratio:.2f} |")
        if CEILING in rates:
            fails = [i for i, x in enumerate(rates[CEILING]) if x < 1]
            lines += ["", f"Expert fails {len(fails)} of {len(shared)} test seeds"
                          + (f" ({', '.join(str(shared[i]) for i in fails)}); the rows' mean success there: "
                             + ", ".join(f"{e} {100 * rates[e][fails].mean():.1f}%" for e in rows) if fails else "")
                          + "."]
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sources", nargs="+", type=Path, help="records.jsonl bundles or run folders")
    print(report(load_records(ap.parse_args().sources)))


if __name__ == "__main__":
    main()
