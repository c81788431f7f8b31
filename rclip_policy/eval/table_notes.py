"""What a table says about its records, beside the numbers: which code and machines made them
(:func:`provenance_line`), whether a row's seeds are spread unevenly over the tasks (:func:`balance_note`), and
the error for two records in one cell (:func:`collision_message`, with the ``--where`` that separates them)."""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rclip_policy.eval.records import RunRecord
from rclip_policy.eval.select import distinguishing_settings, where_flags

__all__ = ["provenance_line", "balance_note", "collision_message"]


def _counted(values: Sequence[str]) -> str:
    """``a (3), b (1)``: each distinct value with its count, the most frequent first."""
    counts = Counter(values)
    return ", ".join(f"{v} ({n})" for v, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def provenance_line(records: Sequence[RunRecord]) -> str:
    """Which code and machines made the records: their commits (short; ``-dirty`` kept: uncommitted changes) and
    CPU models, with counts, and a warning when the records pool several code versions."""
    commits = [r.commit[:7] + ("-dirty" if r.commit.endswith("-dirty") else "") if r.commit != "unknown"
               else "unknown" for r in records]
    cpus = [r.versions.get("cpu", "not recorded") for r in records]
    line = f"Made from {len(records)} run records; code: {_counted(commits)}; CPU: {_counted(cpus)}."
    if len(set(commits)) > 1:
        line += " The records pool several code versions."
    return line + "\n\n"


def balance_note(cells: Mapping[tuple[str, str], Any], rows: Sequence[str], label: Callable[[str], str]) -> str:
    """A warning when a row has different seed counts on different tasks (a table still growing): its aggregate
    pools runs, so it weighs the tasks with more seeds more and is not the mean of its task means. Empty when
    every row is balanced (rows may differ from each other: each aggregate is then its task means' mean).

    ``cells``: (row, task) -> a cell with ``n_seeds``; ``rows`` in table order; ``label``: a row's display name."""
    by_row: dict[str, set[int]] = defaultdict(set)
    for (row, _task), cell in cells.items():
        by_row[row].add(cell.n_seeds)
    uneven = [r for r in rows if len(by_row.get(r, ())) > 1]
    if not uneven:
        return ""
    names = ", ".join(f"{label(r)} ({min(by_row[r])}-{max(by_row[r])} seeds)" for r in uneven)
    return (f"**Unbalanced:** {names} per task, so those aggregates weigh the tasks with more seeds more; "
            "compare rows task by task (and in `pairwise.md`, over their common tasks).\n\n")


def collision_message(a: RunRecord, b: RunRecord) -> str:
    """The error for two records in one (encoder, task, seed) cell: the settings that differ, as ``--where``."""
    differ = distinguishing_settings({"a": [a], "b": [b]})
    text = f"two records for row={a.row} task={a.task} seed={a.seed}: {a.run_id or '?'} and {b.run_id or '?'}"
    if not differ["a"]:
        return text + "; they have the same settings (the same run stored twice?): keep one"
    return (f"{text}, with different settings; one table per setting: add {where_flags(differ['a'])} or "
            f"{where_flags(differ['b'])} (rclip-bench table / power)")
