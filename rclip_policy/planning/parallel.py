"""``plan_units`` / ``run_plan_units``: ``rclip-bench plan --workers N`` (or ``--address``), one Ray task per
(row, task, planner seed), run by the sweep's engine (``pipeline.ray_units``).

A unit is a row resolved once in the driver (``planning.identity.ResolvedPlan``) narrowed to one task and one
planner seed, with absolute folders (``ResolvedPlan.unit``); its Ray task calls ``plan_kitchen`` on it, the
sequential code path, which takes it as it is (no second resolution in the worker), so its record, run id and
resume are exactly the sequential run's: neither the settings hash nor the random streams (per planner seed and
test episode; the LIV head seeded by the planner seed) depend on the row's other tasks or seeds. Finished units
are read back before Ray starts; a rerun runs only what is missing.

``--head liv`` units train their head on the task's demos and their features through the locked caches
(``data.demos.collect_demos``, ``rollouts.feature_cache.cached_dataset_features``, ``common.locks``): workers that
need the same demos or features wait for the one that makes them, then read them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from rclip_policy.eval.records import RunRecord
from rclip_policy.pipeline.encoder_source import check_local_weights
from rclip_policy.pipeline.ray_units import RayUnit, SweepOptions, SweepResult, run_units
from rclip_policy.planning.config import PlanConfig
from rclip_policy.planning.identity import ResolvedPlan, resolve_plans
from rclip_policy.planning.run import plan_kitchen

__all__ = ["PlanUnit", "plan_units", "run_plan_units", "unit_records"]


@dataclass(frozen=True)
class PlanUnit(RayUnit):
    """One Ray task: ``config`` (one row resolved, narrowed to one task and one planner seed, absolute folders) and
    the run id of its record."""

    config: ResolvedPlan
    run_ids: tuple[str, ...]

    def label(self) -> str:
        """e.g. ``robotic (LIV fine-tuned) open_microwave s1``."""
        return f"{self.config.row} {self.config.tasks[0]} s{self.config.seeds[0]}"


def plan_units(cfgs: Sequence[PlanConfig | ResolvedPlan]) -> list[PlanUnit]:
    """One unit per (row, task, planner seed) of ``cfgs``, in the sequential order (rows, then tasks, then seeds),
    each run id once. Validated before any work (rows given as configs are resolved here, once):
    ``UnknownNameError`` / ``ValueError`` (``resolve_plans``) and ``MissingWeightsError`` (a local checkpoint not on
    disk: refused here, not by every worker after retries)."""
    units: dict[str, PlanUnit] = {}
    for plan in resolve_plans(cfgs):
        if plan.source is not None:
            check_local_weights(plan.source)
        for (task, seed), rid in plan.ids.items():
            if rid not in units:
                units[rid] = PlanUnit(plan.unit(task, seed), (rid,))
    return list(units.values())


def _plan_unit(plan: ResolvedPlan) -> list[RunRecord]:
    """The body of a unit's Ray task (in the worker process): the row as the driver resolved it."""
    return plan_kitchen(plan, progress=False)


def run_plan_units(units: Sequence[PlanUnit], options: SweepOptions = SweepOptions(),
                   on_done: Callable[[PlanUnit, list[RunRecord] | None], None] | None = None) -> SweepResult:
    """Run the units that are not finished as Ray tasks; returns every unit's records and the failures (a failed
    unit is retried ``options.retries`` times, then reported while the others go on). KeyboardInterrupt cancels
    the outstanding units and propagates (finished records are on disk)."""
    return run_units(units, _plan_unit, options, on_done, desc="plan")


def unit_records(units: Sequence[PlanUnit], records: dict[str, RunRecord]) -> list[RunRecord]:
    """The units' records present in ``records``, in unit (= sequential) order."""
    return [records[rid] for u in units for rid in u.run_ids if rid in records]
