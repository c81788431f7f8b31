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

__all__ = ["MOVED", "start_distance", "episode_progress", "progress_rows", "progress_markdown"]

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
            pooled[(r.encoder, r.task)].extend(float(d) for d in distances)
    rows = []
    for (enc, task), distances in pooled.items():
        start = start_distance(task)
        prog = episode_progress(distances, start)
        rows.append({"row": label(enc), "encoder": enc, "task": task, "episodes": len(distances),
                     "start_distance": round(start, 4), "mean_final_distance": round(float(np.mean(distances)), 4),
                     "mean_progress": round(float(prog.mean()), 4), "moved": int((prog >= MOVED).sum())})
    return rows


def progress_markdown(rows: Sequence[dict[str, object]], row_order: Sequence[str],
                      task_order: Sequence[str]) -> str:
    """Rows x tasks, each cell ``mean progress % (moved/episodes)``."""
    cells = {(r["encoder"], r["task"]): r for r in rows}
    tasks = [t for t in task_order if any(k[1] == t for k in cells)]
    labels = {r["encoder"]: r["row"] for r in rows}
    lines = ["| row | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 1) + "|"]
    for enc in (e for e in row_order if e in labels):
        out = []
        for t in tasks:
            c = cells.get((enc, t))
            pct = round(100 * float(c["mean_progress"]), 1) + 0.0 if c is not None else 0.0  # + 0.0: no "-0.0"
            out.append("–" if c is None else f"{pct:.1f}% ({c['moved']}/{c['episodes']})")
        lines.append(f"| {labels[enc]} | " + " | ".join(out) + " |")
    starts = ", ".join(f"{t} {next(r['start_distance'] for r in rows if r['task'] == t):g}" for t in tasks)
    return ("Progress toward the goal (%): the mean over episodes of 1 - final / start joint distance "
            f"(start: {starts}); (moved/episodes): episodes that covered >= {100 * MOVED:.0f}% of the way.\n\n"
            + "\n".join(lines) + "\n")
