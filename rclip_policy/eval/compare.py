"""Compare two sets of run records made with the same protocol (say before and after an encoder rebuild).

For each encoder found in both sets, on the chosen seeds: success per task in each set and the difference of
the aggregate means (new - old) with a bootstrap CI over test episodes, stratified by task
(``stats.difference_of_means`` applied to per-episode outcomes pooled over seeds). The test episodes are the
same in both sets (same test seeds), but the bootstrap treats them as independent, so the interval is
conservative. With one seed it says nothing about seed-to-seed spread.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np

from rclip_policy.eval.records import RunRecord
from rclip_policy.eval.stats import difference_of_means

__all__ = ["BuildDifference", "compare_record_sets", "comparison_markdown", "common_seeds"]


@dataclass(frozen=True)
class BuildDifference:
    """One encoder in both record sets, as fractions.

    Attributes:
        encoder: the encoder.
        old, new: task -> success rate over the pooled test episodes of the chosen seeds.
        common: the tasks both sets have, in table order (the aggregate is over these).
        old_mean, new_mean: aggregate success over the common tasks' episodes.
        diff, ci: ``new_mean - old_mean`` and its bootstrap CI.
    """

    encoder: str
    old: dict[str, float]
    new: dict[str, float]
    common: list[str]
    old_mean: float
    new_mean: float
    diff: float
    ci: tuple[float, float]


def _outcomes(records: Sequence[RunRecord], seeds: Collection[int]) -> dict[str, dict[str, list[float]]]:
    """encoder -> task -> per-episode outcomes (0/1) of the records' checkpoint, pooled over ``seeds``."""
    out: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        if r.seed in seeds:
            out[r.row][r.task] += [float(o) for o in r.outcomes]
    return out


def common_seeds(old: Sequence[RunRecord], new: Sequence[RunRecord]) -> list[int]:
    """The seeds both sets have records of."""
    return sorted({r.seed for r in old} & {r.seed for r in new})


def compare_record_sets(old: Sequence[RunRecord], new: Sequence[RunRecord], seeds: Collection[int],
                        tasks: Sequence[str], confidence: float = 0.95, n_resamples: int = 9999,
                        seed: int = 0) -> list[BuildDifference]:
    """One ``BuildDifference`` per encoder (sorted) with a task in both sets; ``tasks`` orders the tasks."""
    a, b = _outcomes(old, seeds), _outcomes(new, seeds)
    rows = []
    for enc in sorted(set(a) & set(b)):
        common = [t for t in tasks if t in a[enc] and t in b[enc]]
        if not common:
            continue
        # strata in sorted task order, as benchmarks/compare_builds.py had them: the published intervals stay
        new_scores, old_scores = {t: b[enc][t] for t in sorted(common)}, {t: a[enc][t] for t in sorted(common)}
        diff, ci = difference_of_means(new_scores, old_scores, confidence, n_resamples, seed)
        rows.append(BuildDifference(
            enc, {t: float(np.mean(v)) for t, v in a[enc].items()}, {t: float(np.mean(v)) for t, v in b[enc].items()},
            common, float(np.mean([x for v in old_scores.values() for x in v])),
            float(np.mean([x for v in new_scores.values() for x in v])), diff, ci))
    return rows


def comparison_markdown(rows: Sequence[BuildDifference], tasks: Sequence[str], checkpoint: str,
                        seeds: Sequence[int], confidence: float = 0.95) -> str:
    """The comparison as a Markdown table (percent; ``-`` where a task is missing from either set)."""
    level = f"{100 * confidence:g}%"
    lines = [f"{checkpoint} checkpoint, seeds {list(seeds)}; success (%) old -> new per task; aggregate new - old "
             f"with a {level} CI (pp)\n",
             "| encoder | " + " | ".join(tasks) + f" | aggregate old -> new | new - old [{level} CI] |",
             "|---|" + "---|" * (len(tasks) + 2)]
    for r in rows:
        cells = [f"{100 * r.old[t]:.0f} -> {100 * r.new[t]:.0f}" if t in r.common else "-" for t in tasks]
        note = "" if len(r.common) == len(tasks) else f" ({len(r.common)}/{len(tasks)} tasks)"
        lines.append(f"| {r.encoder} | " + " | ".join(cells) + f" | {100 * r.old_mean:.1f} -> {100 * r.new_mean:.1f}"
                     f"{note} | {100 * r.diff:+.1f} [{100 * r.ci[0]:+.1f}, {100 * r.ci[1]:+.1f}] |")
    return "\n".join(lines) + "\n"
