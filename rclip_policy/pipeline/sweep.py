"""``run_sweep``: the units of a grid (``pipeline.grid``) as Ray tasks, each one ``run_kitchen`` call.

A unit is one grid point resolved once in the driver (``identity.resolve_run`` -> ``ResolvedRun``: names, bounds,
heads, text sources, device, run ids) and narrowed to one training unit (one encoder, one task or multi-task group,
one seed; ``ResolvedRun.unit``); its Ray task calls ``run_kitchen`` on that resolved run, which takes it as it is
(the worker resolves nothing again), so its records, run ids and resume are exactly ``rclip-bench kitchen``'s: the
same files in its ``records_dir``. ``plan_sweep`` drops units whose run ids another unit already produces, and
finds the finished ones, before Ray starts. ``--device auto`` is resolved in the driver too: the run ids name the
device the units run on.

How the units run (local Ray or a cluster, resources, thread limits, retries, failures, Ctrl-C, the progress
bar) is ``pipeline.ray_units``, shared with ``rclip-bench plan --workers``; its options, result and failure
types are re-exported here. Demos and demo features are shared between workers through the locked caches
(``common.locks``): made once, by one worker.

Ray is imported only inside ``run_sweep`` (``ray_units.run_units``): ``kitchen`` and the rest of the package
never import it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rclip_policy.envs.shifts import as_shift_set
from rclip_policy.eval.evaluations import evaluation_name
from rclip_policy.eval.records import RunRecord, finished, record_path
from rclip_policy.pipeline.config import checkpoint_names
from rclip_policy.pipeline.encoder_source import check_local_weights
from rclip_policy.pipeline.grid import GridPoint
from rclip_policy.pipeline.identity import ResolvedRun, resolve_run
from rclip_policy.pipeline.ray_units import RayUnit, SweepOptions, SweepResult, UnitFailure, run_units, \
    thread_env, write_failures

__all__ = ["SweepUnit", "owed_shift_files", "SweepOptions", "UnitFailure", "SweepResult", "SweepEstimate", "plan_sweep", "run_sweep",
           "estimate_sweep", "thread_env", "point_records", "write_failures"]


@dataclass(frozen=True)
class SweepUnit(RayUnit):
    """One Ray task: ``config`` (a grid point resolved, narrowed to one encoder, one task group, one seed, absolute
    folders) and the run ids of the records it writes; ``points`` are the labels of the grid points it belongs to
    (several when units coincide, e.g. the proprio floor under an encoder-only setting)."""

    config: ResolvedRun
    run_ids: tuple[str, ...]
    points: tuple[str, ...] = ("",)

    def owes(self) -> bool:
        """Whether a shifted re-test it owes (``--eval-shift``) is missing: a finished sweep rerun with shifts added
        re-tests its saved policies instead of skipping every unit."""
        return any(finished(p) is None for p in owed_shift_files(self.config, self.run_ids))

    def label(self) -> str:
        """e.g. ``clip open_microwave s0 (mount_shift=0.1)``."""
        run = self.config
        tasks = "all tasks (multi-task)" if run.multitask else "+".join(run.tasks)
        point = f" ({self.points[0]})" if self.points[0] else ""
        return f"{run.specs.encoder.name()} {tasks} s{run.units[0].seed}{point}"


# --------------------------------------------------------------------------------------------------- plan
def owed_shift_files(run: ResolvedRun, run_ids: Sequence[str]) -> list[Path]:
    """The evaluation files ``evaluate.evaluate_shifts`` writes for ``run_ids`` (none without ``--eval-shift``):
    per shift set and checkpoint, on the first ``shift_episodes`` test seeds (the expert has one checkpoint)."""
    ev = run.specs.evaluation
    which = checkpoint_names(ev.shift_checkpoint, run.encoder)
    return [record_path(run.records_dir, rid).parent /
            evaluation_name(0, ev.shift_test_episodes, w, as_shift_set(shift).slug)
            for rid in run_ids for shift in ev.shifts for w in which]


def plan_sweep(points: Sequence[GridPoint]) -> list[SweepUnit]:
    """The units of a grid, each point resolved once (``identity.resolve_run``: ``UnknownNameError`` /
    ``ValueError`` before any work; the workers get it resolved), one unit per distinct set of run ids, in grid
    order."""
    units: dict[tuple[str, ...], SweepUnit] = {}
    for p in points:
        resolved = resolve_run(p.config)
        check_local_weights(resolved.source)  # a missing checkpoint fails here, not in every worker after retries
        for run in resolved.units:  # one seed, one task group: one training unit (the expert: one per task)
            rids = tuple(run.run_ids.values())
            if rids not in units:
                units[rids] = SweepUnit(resolved.unit(run), rids, (p.label(),))
            elif p.label() not in units[rids].points:
                units[rids] = replace(units[rids], points=(*units[rids].points, p.label()))
    return list(units.values())


def point_records(units: Sequence[SweepUnit], records: dict[str, RunRecord]) -> dict[str, list[RunRecord]]:
    """Grid-point label -> its records (those present in ``records``), points in grid order."""
    out: dict[str, list[RunRecord]] = {}
    for u in units:
        for label in u.points:
            out.setdefault(label, []).extend(records[rid] for rid in u.run_ids if rid in records)
    return {k: sorted(v, key=lambda r: (r.encoder, r.task, r.seed)) for k, v in out.items()}


@dataclass(frozen=True)
class SweepEstimate:
    """What the units to run will cost, from the wall times of finished units (their records' ``timings.total``).

    Attributes:
        seconds: the summed estimate of the units that have one.
        estimated: how many units have one (a finished unit of the same encoder and shape).
        unknown: how many units have none (no finished unit of their encoder and shape yet).
    """

    seconds: float
    estimated: int
    unknown: int


def _unit_seconds(records: Sequence[RunRecord]) -> float | None:
    """A finished unit's wall time: its records' longest ``timings.total`` (a multi-task unit's records share
    the training, so the total is the unit's, not a sum); None without one."""
    totals = [float(t) for r in records if isinstance(t := (r.timings or {}).get("total"), (int, float)) and t > 0]
    return max(totals) if totals else None


def estimate_sweep(todo: Sequence[SweepUnit], finished: Sequence[tuple[SweepUnit, Sequence[RunRecord]]]) -> SweepEstimate:
    """Each unit to run costs the median wall time of the finished units of its encoder on the same tasks, else of
    its encoder on any tasks of the same shape (as many tasks, multi-task or not). Times from one machine's load
    and speed: an estimate for the same machine."""
    exact: dict[tuple, list[float]] = {}
    shaped: dict[tuple, list[float]] = {}
    for unit, records in finished:
        secs = _unit_seconds(records)
        if secs is not None:
            run = unit.config
            exact.setdefault((run.specs.encoder.name(), run.tasks, run.multitask), []).append(secs)
            shaped.setdefault((run.specs.encoder.name(), len(run.tasks), run.multitask), []).append(secs)
    seconds, estimated, unknown = 0.0, 0, 0
    for u in todo:
        run = u.config
        name = run.specs.encoder.name()
        times = exact.get((name, run.tasks, run.multitask)) or shaped.get((name, len(run.tasks), run.multitask))
        if times:
            seconds, estimated = seconds + float(np.median(times)), estimated + 1
        else:
            unknown += 1
    return SweepEstimate(seconds, estimated, unknown)


# ----------------------------------------------------------------------------------------------------- run
def _run_unit(run: ResolvedRun) -> list[RunRecord]:
    """The body of a unit's Ray task (in the worker process): the unit as the driver resolved it (``run_kitchen``
    resolves nothing again)."""
    from rclip_policy.pipeline.run import run_kitchen  # noqa: PLC0415 - torch, in the worker

    return run_kitchen(run, progress=False)


def run_sweep(units: Sequence[SweepUnit], options: SweepOptions = SweepOptions(),
              on_done: Callable[[SweepUnit, list[RunRecord] | None], None] | None = None) -> SweepResult:
    """Run the units that are not finished as Ray tasks (``ray_units.run_units``); returns every unit's records
    and the failures.

    ``on_done(unit, records or None)`` is called as each unit finishes (None: it failed). KeyboardInterrupt
    cancels the outstanding units and propagates (finished records are on disk already). A unit's evaluation
    uses the CPUs it reserves (``eval_workers`` 0 becomes ``cpus_per_run``, in the driver: not in a run id)."""
    workers = max(1, int(options.cpus_per_run))
    sized = [replace(u, config=u.config.with_eval_workers(workers)) for u in units]
    return run_units(sized, _run_unit, options, on_done, desc="sweep")
