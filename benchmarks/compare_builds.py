"""Did an encoder rebuild change the policies? The same encoders, seeds and protocol, two sets of run records.

For each encoder found in both sets, on the given seeds: success (%) per task in each set and the difference of
the aggregate means (new - old) with a 95% bootstrap CI over test episodes, stratified by task
(``rclip_policy.eval.stats.difference_of_means`` applied to per-episode outcomes). The test episodes are the
same in both sets (same test seeds), but the bootstrap treats them as independent, so the interval is
conservative. With one seed the interval says nothing about seed-to-seed spread (the larger part of the
variance in ``results/kitchen-per-task-mount10/``).

    python benchmarks/compare_builds.py results/kitchen-per-task-mount10/records.jsonl \\
        results/kitchen-per-task-mount10-jitter0/records.jsonl --seeds 0
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from rclip_policy.eval.records import RunRecord, load_records
from rclip_policy.eval.stats import difference_of_means
from rclip_policy.eval.tables import final_checkpoint_records


def outcomes(records: list[RunRecord], seeds: set[int]) -> dict[str, dict[str, list[float]]]:
    """encoder -> task -> per-episode outcomes (0/1) of the records' checkpoint, pooled over ``seeds``."""
    out: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        if r.seed in seeds:
            out[r.encoder][r.task] += [float(o) for o in r.outcomes]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path, help="records of the old build (bundle, record or sweep folder)")
    ap.add_argument("new", type=Path, help="records of the new build")
    ap.add_argument("--seeds", default="0", help="comma-separated seeds to compare")
    ap.add_argument("--checkpoint", choices=("best", "final"), default="best",
                    help="best (selected on the validation episodes, the tables' main.md) or final")
    args = ap.parse_args()
    seeds = {int(s) for s in args.seeds.split(",")}
    load = (lambda p: load_records([p])) if args.checkpoint == "best" else (
        lambda p: final_checkpoint_records(load_records([p])))
    old, new = outcomes(load(args.old), seeds), outcomes(load(args.new), seeds)
    tasks = sorted({t for e in new.values() for t in e})
    print(f"{args.checkpoint} checkpoint, seeds {sorted(seeds)}; success (%) old -> new per task; aggregate new - old with a 95% CI (pp)\n")
    print("| encoder | " + " | ".join(tasks) + " | aggregate old -> new | new - old [95% CI] |")
    print("|---|" + "---|" * (len(tasks) + 2))
    for enc in sorted(set(old) & set(new)):
        common = [t for t in tasks if t in old[enc] and t in new[enc]]
        if not common:
            continue
        cells = [f"{100 * np.mean(old[enc][t]):.0f} -> {100 * np.mean(new[enc][t]):.0f}" if t in common else "-"
                 for t in tasks]
        a, b = {t: new[enc][t] for t in common}, {t: old[enc][t] for t in common}
        diff, (lo, hi) = difference_of_means(a, b)
        agg_old = 100 * np.mean([x for t in common for x in b[t]])
        agg_new = 100 * np.mean([x for t in common for x in a[t]])
        note = "" if len(common) == len(tasks) else f" ({len(common)}/{len(tasks)} tasks)"
        print(f"| {enc} | " + " | ".join(cells) + f" | {agg_old:.1f} -> {agg_new:.1f}{note} | "
              f"{100 * diff:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] |")


if __name__ == "__main__":
    main()
