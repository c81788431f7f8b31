"""How far the planner moved each task's object: the planning table's continuous companion (``progress.md``).

Success is binary, and at the small planning budget most cells of the planning table are 0, which cannot tell
"the reward never moved the object" from "it moved it most of the way". Planning records (``rclip-bench plan``)
keep each episode's final distance of the task's scored joints to their goal (``details.final_distances``).
This module turns those into the fraction of the way to the goal the episode covered:

    progress = 1 - final_distance / start_distance,  start_distance = ||goal||,

because every kitchen reset starts the task's object joints at rest (0 to within 1e-3 rad or m; resets perturb
only the robot and its mount). Progress is 0 for an untouched object, 1 at the goal, and negative when the
object was pushed away from it. An episode counts as "moved" when its progress is at least ``MOVED`` (5% of the
way), which ignores the millimetre brushes a warm start alone can give (the stove knob: 0.920 -> 0.878 is 4.5%).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from rclip_policy.eval.records import RunRecord

__all__ = ["MOVED", "start_distance", "episode_progress", "progress_rows", "progress_cell", "progress_caption"]

MOVED = 0.05  # an episode "moved" the object when it covered at least this fraction of the way to the goal


def start_distance(task: str) -> float:
    """Distance of the task's scored joints to their goal with the object at rest (the reset's)."""
    from rclip_policy.envs.tasks import get_task  # lazy: the table builder must not need MuJoCo to import

    return float(np.linalg.norm(np.asarray(get_task(task).goal, dtype=float)))


def episode_progress(final_distances: Sequence[float], start: float) -> np.ndarray:
    """Per-episode fraction of the way to the goal: ``1 - final / start``."""
    if start <= 0:
        raise ValueError(f"start distance must be positive, got {start}")
    return 1.0 - np.asarray(final_distances, dtype=float) / start


def progress_rows(records: Sequence[RunRecord], label=str) -> list[dict[str, object]]:
    """One row per (row, task) of planning records that carry ``details.final_distances``: episodes, mean
    final distance, mean progress and the number of episodes that moved the object; seeds pooled."""
    pooled: dict[tuple[str, str], list[float]] = defaultdict(list)
    for r in records:
        distances = (r.config.get("details") or {}).get("final_distances")
        if distances:
            pooled[(r.row, r.task)].extend(float(d) for d in distances)
    rows = []
    for (enc, task), distances in pooled.items():
        start = start_distance(task)
        prog = episode_progress(distances, start)
        rows.append({"row": label(enc), "encoder": enc, "task": task, "episodes": len(distances),
                     "start_distance": round(start, 4), "mean_final_distance": round(float(np.mean(distances)), 4),
                     "mean_progress": round(float(prog.mean()), 4), "moved": int((prog >= MOVED).sum())})
    return rows


def progress_cell(row: dict[str, object] | None) -> str:
    """One table cell: ``mean progress % (moved/episodes)``, or a dash for no row."""
    if row is None:
        return "–"
    pct = round(100 * float(row["mean_progress"]), 1) + 0.0  # + 0.0 turns -0.0 into 0.0
    return f"{pct:.1f}% ({row['moved']}/{row['episodes']})"


def progress_caption(rows: Sequence[dict[str, object]], tasks: Sequence[str]) -> str:
    """The line above the progress table: what a cell means and each task's start distance."""
    starts = ", ".join(f"{t} {next(r['start_distance'] for r in rows if r['task'] == t):g}" for t in tasks)
    return ("Progress toward the goal (%): the mean over episodes of 1 - final / start joint distance "
            f"(start: {starts}); (moved/episodes): episodes that covered >= {100 * MOVED:.0f}% of the way.\n\n")
