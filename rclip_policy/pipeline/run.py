"""``run_kitchen``: resolve the config once (``identity.resolve_run``), run its pending units through the one loop
(``pending.run_pending``: finished records skipped, threads, provenance, records written) in one session; then the
shifted test sets of ``--eval-shift`` (``pipeline.evaluate.evaluate_shifts``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from rclip_policy.common.rows import CEILING
from rclip_policy.eval.records import RunRecord, record_path
from rclip_policy.pipeline.config import KitchenRunConfig
from rclip_policy.pipeline.evaluate import evaluate_shifts
from rclip_policy.pipeline.identity import ResolvedRun, RunUnit, resolve_run
from rclip_policy.pipeline.pending import finished, run_pending
from rclip_policy.pipeline.session import Session
from rclip_policy.pipeline.units import run_bc_unit, run_expert_unit

__all__ = ["run_kitchen", "finished_runs"]


def finished_runs(cfg: KitchenRunConfig | ResolvedRun) -> dict[str, RunRecord]:
    """The records of ``cfg`` that exist already (``run_kitchen`` reuses them), by run id."""
    run = resolve_run(cfg)
    return {rid: r for rid in run.run_ids() if (r := finished(record_path(run.records_dir, rid))) is not None}


def run_kitchen(cfg: KitchenRunConfig | ResolvedRun, progress: bool = True) -> list[RunRecord]:
    """Run (or resume) the benchmark of ``cfg``; returns its records (finished earlier or now), in plan order.

    Raises ``UnknownNameError`` for unknown task / encoder / head names and ``MissingWeightsError`` for an
    encoder whose weights are not there, both before any demo is collected (and before any progress bar). With
    ``cfg.eval_shift``, each run is then re-tested under those shifts from its saved policy (evaluation files
    beside its record; finished ones reused). ``cfg`` may be resolved already (``resolve_run``); it is not changed.
    """
    run = resolve_run(cfg)
    records = _train_and_test(run, progress)
    evaluate_shifts(run, records, progress)
    return records


class _Units:
    """What the loop needs of a kitchen run: each unit's record files and the work that makes them."""

    def __init__(self, run: ResolvedRun, progress: bool) -> None:
        self.run, self.progress = run, progress
        self.session: Session | None = None

    def files(self, unit: RunUnit) -> list[Path]:
        return [record_path(self.run.records_dir, unit.run_ids[t]) for t in unit.tasks]

    def start(self) -> None:
        self.session = Session(self.run, self.progress)
        self.session.build_encoder()  # before the bar: a missing checkpoint fails with a clean message

    def close(self) -> None:
        if self.session is not None:
            self.session.close()

    def work(self, unit: RunUnit, todo: list[Path], status) -> Iterator[tuple[Path, RunRecord]]:
        tasks = [t for t, p in zip(unit.tasks, self.files(unit)) if p in todo]
        if self.run.encoder == CEILING:
            return run_expert_unit(self.session, unit, tasks)
        return run_bc_unit(self.session, unit, tasks, status)


def _train_and_test(run: ResolvedRun, progress: bool) -> list[RunRecord]:
    units = _Units(run, progress)
    done = run_pending(run.units, units.files, units.work, threads=run.specs.threads, start=units.start,
                       close=units.close, progress=progress, desc=f"runs {run.encoder}")
    return [done[record_path(run.records_dir, rid)] for rid in run.run_ids()]
