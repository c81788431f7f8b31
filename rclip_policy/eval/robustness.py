"""Is any encoder's policy measurably more robust to a visual shift? The difference of two encoders' drops, per
shift (``robustness.md`` / ``robustness.csv`` beside ``shifts.md``; ``eval.shift_tables`` feeds it the records).

For one shift and two encoders A, B (neither the floor nor the ceiling)::

    dA - dB = (shift_A - canon_A) - (shift_B - canon_B)

on the (task, test seed) episodes all four were run on, each run's outcomes averaged over training seeds first
(as the drop of ``shifts.md``), then the mean over tasks of the per-task mean. Positive: A loses less than B. The
interval is a paired bootstrap over test seeds within tasks: one resample of the test seeds serves all four
quantities, so what they share (the same resets: an episode hard for every policy) cancels. Done by reuse: each
encoder's per-episode drop becomes one pseudo-run ``Cell`` (``drop_cells``), and ``stats.paired_differences`` of
those cells is exactly that contrast with that bootstrap, per pair and Bonferroni-wide over the shift's pairs.

A drop is bounded by the canonical success (a policy at 0% cannot drop): a smaller drop that comes from a lower
start and does not end higher is not robustness, and the statement says so where that is the case.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

from rclip_policy.common.rows import CEILING, FLOOR
from rclip_policy.eval.stats import Cell, PairedDifference, episode_means, paired_differences
from rclip_policy.eval.tables import pair_columns

if TYPE_CHECKING:
    from rclip_policy.eval.shift_tables import ShiftCell

__all__ = ["compared_encoders", "drop_cells", "drop_differences", "robustness_statement", "robustness_rows",
           "robustness_markdown", "ROBUSTNESS_FIELDS"]

_PSEUDO_SEED = 0  # the one "training seed" of a drop cell: its values are already averaged over the real ones


def compared_encoders(encoders: Sequence[str]) -> list[str]:
    """The encoders whose drops are compared: all but the floor (blind: nothing visual to lose) and the ceiling."""
    return [e for e in encoders if e not in (FLOOR, CEILING)]


def drop_cells(shifted: Mapping[str, Cell], canonical: Mapping[str, Cell]) -> dict[str, Cell]:
    """Task -> one pseudo-run cell whose outcome per test seed is the drop there: the seed-averaged shifted minus
    the seed-averaged canonical outcome, on the test seeds both ran (tasks without one left out)."""
    out: dict[str, Cell] = {}
    for task, cell in shifted.items():
        s, c = episode_means(cell), episode_means(canonical.get(task, {}))
        if common := sorted(s.keys() & c.keys()):
            out[task] = {_PSEUDO_SEED: {t: s[t] - c[t] for t in common}}
    return out


def drop_differences(shifted: Mapping[str, Mapping[str, Cell]], canonical: Mapping[str, Mapping[str, Cell]],
                     confidence: float = 0.95, n_resamples: int = 9999, seed: int = 0) -> list[PairedDifference]:
    """``dA - dB`` for every pair of encoders of ``shifted`` (one shift; order kept: a before b) with its paired
    interval and its Bonferroni interval over the pairs that share an episode (the others: NaN, ``units`` 0).

    Args:
        shifted, canonical: encoder -> task -> ``Cell`` of the shifted and of the canonical outcomes of the same
            runs.
    """
    drops = {enc: drop_cells(cells, canonical.get(enc, {})) for enc, cells in shifted.items()}
    return paired_differences(drops, confidence, n_resamples, seed)


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def _hit(p: PairedDifference, cells: Mapping[str, ShiftCell]) -> tuple[str, str, bool]:
    """A separated pair in plain words (who loses less than whom), its numbers, and whether the smaller drop is
    only the canonical bound at work (the winner started lower and ends no higher)."""
    win, lose = (p.a, p.b) if p.diff > 0 else (p.b, p.a)
    numbers = f"{abs(100 * p.diff):.1f} pp less"
    w, l_ = cells.get(win), cells.get(lose)
    bound = (w is not None and l_ is not None and w.canonical_paired < l_.canonical_paired
             and w.canonical_paired + w.drop <= l_.canonical_paired + l_.drop)
    if bound:
        numbers += (f", but {win} started lower ({_pct(w.canonical_paired)} vs {_pct(l_.canonical_paired)} "
                    f"canonical) and ends no higher ({_pct(w.canonical_paired + w.drop)} vs "
                    f"{_pct(l_.canonical_paired + l_.drop)}): it had less to lose")
    return f"{win}'s drop is smaller than {lose}'s", numbers, bound


def robustness_statement(shift: str, pairs: Sequence[PairedDifference], cells: Mapping[str, ShiftCell]) -> str:
    """One plain line for one shift: the pairs whose difference of drops is separated family-wise (Bonferroni over
    the shift's pairs), or that none is, or that there is nothing to compare. ``cells``: encoder -> its shift cell
    (for the canonical-bound caveat)."""
    compared = [p for p in pairs if p.units]
    if not compared:
        return (f"{shift}: nothing to compare (no two encoders share a (task, test seed) episode tested both "
                "canonically and under this shift).")
    m = len(compared)
    head = f"{shift} ({m} pair{'s' * (m > 1)}, Bonferroni {100 * compared[0].family_confidence:.2f}%)"

    def listed(hits: list[PairedDifference]) -> str:
        return "; ".join(f"{words} ({numbers})" for words, numbers, _ in (_hit(p, cells) for p in hits))

    if family := [p for p in compared if p.separated_family]:
        return f"{head}: {listed(family)} (family-wise)."
    plain = [p for p in compared if p.separated]
    return f"{head}: no pair separated family-wise" + (f"; per pair only: {listed(plain)}" if plain else "") + "."


def _answer(by_shift: Mapping[str, Sequence[PairedDifference]], cells: Mapping[tuple[str, str], ShiftCell]) -> str:
    """The closing sentence: the issue's question answered from the family-wise separations of every shift."""
    real, bound, compared = [], [], False
    for shift, pairs in by_shift.items():
        mine = {enc: c for (enc, sh), c in cells.items() if sh == shift}
        compared |= any(p.units for p in pairs)
        for p in (p for p in pairs if p.units and p.separated_family):
            words, _, is_bound = _hit(p, mine)
            (bound if is_bound else real).append(f"{words} under {shift}")
    q = "Is any encoder's policy measurably more robust? "
    if not compared:
        return q + "Nothing to compare: no two encoders were tested under the same shift on common episodes.\n"
    answer = (f"Yes, family-wise within its shift: {'; '.join(real)}." if real else
              "No: no difference of drops is separated family-wise under any shift"
              + (" beyond the canonical bound" if bound else "") + ".")
    if bound:
        answer += f" Separated, but only by the canonical bound: {'; '.join(bound)}."
    return q + answer + (" Every other pair is not resolved by these runs." if real or bound else "") + "\n"


ROBUSTNESS_FIELDS = ["shift", "a", "b", "a_canonical", "a_drop_pp", "b_canonical", "b_drop_pp", "tasks", "units",
                     "unmatched", "bonferroni_pairs", "bonferroni_confidence", "diff_pp", "ci_low_pp", "ci_high_pp",
                     "separated", "bonferroni_ci_low_pp", "bonferroni_ci_high_pp", "separated_bonferroni"]


def _pp(x: float) -> str:
    return "" if math.isnan(x) else f"{round(100 * x, 1) + 0.0:+.1f}"


def robustness_rows(by_shift: Mapping[str, Sequence[PairedDifference]],
                    cells: Mapping[tuple[str, str], ShiftCell]) -> list[dict[str, object]]:
    """CSV rows (``ROBUSTNESS_FIELDS``): one per (shift, pair); the interval columns blank for an unpaired pair.
    ``a_canonical`` / ``a_drop_pp``: A's cell of ``shifts.csv`` (its canonical success and drop on its own common
    episodes, which may be more than the pair's)."""
    rows = []
    for shift, pairs in by_shift.items():
        m = sum(1 for p in pairs if p.units)
        for p in pairs:
            row: dict[str, object] = {"shift": shift, "a": p.a, "b": p.b, "tasks": p.common_tasks, "units": p.units,
                                      "unmatched": p.unmatched, "bonferroni_pairs": m,
                                      "bonferroni_confidence": f"{p.family_confidence:.4f}"}
            for side in ("a", "b"):
                c = cells.get((getattr(p, side), shift))
                if c is not None:
                    row |= {f"{side}_canonical": f"{c.canonical_paired:.4f}", f"{side}_drop_pp": _pp(c.drop)}
            rows.append(row | (pair_columns(p) if p.units else {}))
    return rows


def robustness_markdown(by_shift: Mapping[str, Sequence[PairedDifference]],
                        cells: Mapping[tuple[str, str], ShiftCell], confidence: float, checkpoint: str) -> str:
    """``robustness.md``: one table row per (shift, pair), then one statement per shift and the plain answer."""
    rows = robustness_rows(by_shift, cells)
    head = ["shift", "A", "B", "A canonical", "A drop (pp)", "B canonical", "B drop (pp)", "units",
            "dA - dB (pp)", f"{100 * confidence:g}% CI (pp)", "excludes 0", "Bonferroni CI (pp)",
            "excludes 0 (Bonferroni)"]

    def pct(x: object) -> str:
        return "–" if x in (None, "") else _pct(float(str(x)))

    def ci(r: dict[str, object], key: str) -> str:
        return f"[{r[f'{key}_low_pp']}, {r[f'{key}_high_pp']}]" if f"{key}_low_pp" in r else "–"

    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join([
            str(r["shift"]), str(r["a"]), str(r["b"]), pct(r.get("a_canonical")), str(r.get("a_drop_pp") or "–"),
            pct(r.get("b_canonical")), str(r.get("b_drop_pp") or "–"), str(r["units"]), str(r.get("diff_pp", "–")),
            ci(r, "ci"), str(r.get("separated", "–")), ci(r, "bonferroni_ci"),
            str(r.get("separated_bonferroni", "–"))]) + " |")
    note = (f"\ndA - dB: encoder A's drop from canonical minus B's, in percentage points, on the (task, test seed) "
            "episodes both were tested on canonically and under the shift (each run's outcomes averaged over "
            "training seeds first, canonical outcomes of the same runs); positive: A loses less. Intervals: paired "
            f"{100 * confidence:g}% bootstrap over test seeds within tasks, the same seeds for all four quantities, "
            "conditional on the trained policies; the Bonferroni one covers the pairs of that shift together. "
            "A / B canonical and drop: their cells of shifts.md. Units: the pair's common episodes. A drop is "
            "bounded by the canonical success (a policy at 0% cannot drop): a smaller drop from a lower start that "
            "ends no higher is the bound, not robustness; shifts.md gives each cell's retained fraction.\n")
    statements = [robustness_statement(sh, pairs, {e: c for (e, s), c in cells.items() if s == sh})
                  for sh, pairs in by_shift.items()]
    return (f"# Difference of drops between encoders under visual shifts ({checkpoint} checkpoint)\n\n"
            + "\n".join(lines) + "\n" + note + "\nSeparated family-wise, per shift:\n\n"
            + "".join(f"- {s}\n" for s in statements) + "\n" + _answer(by_shift, cells))
