"""``run_kitchen``: plan the units of a config, skip those whose records exist, run the rest in one session; then
the shifted test sets of ``--eval-shift`` (``pipeline.evaluate.evaluate_shifts``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
from tqdm.auto import tqdm

from rclip_policy.eval.records import RunRecord, is_done, read_record, record_path
from rclip_policy.common.rows import CEILING
from rclip_policy.pipeline.config import KitchenRunConfig, validate_config
from rclip_policy.pipeline.evaluate import evaluate_shifts
from rclip_policy.pipeline.identity import RunUnit, planned_runs
from rclip_policy.pipeline.session import Session
from rclip_policy.pipeline.units import run_bc_unit, run_expert_unit

__all__ = ["run_kitchen", "finished_runs"]


def _existing(records_dir: Path, units: Sequence[RunUnit]) -> dict[str, RunRecord]:
    """Finished records by run id (``is_done``: a corrupt record counts as not done and is redone)."""
    return {rid: read_record(record_path(records_dir, rid)) for u in units for rid in u.run_ids.values()
            if is_done(records_dir, rid)}


def finished_runs(cfg: KitchenRunConfig) -> dict[str, RunRecord]:
    """The records of ``cfg`` that exist already (``run_kitchen`` reuses them), by run id."""
    return _existing(cfg.out / "records", planned_runs(cfg))


def run_kitchen(cfg: KitchenRunConfig, progress: bool = True) -> list[RunRecord]:
    """Run (or resume) the benchmark of ``cfg``; returns its records (finished earlier or now), in plan order.

    Raises ``UnknownNameError`` for unknown task / encoder / head names and ``MissingWeightsError`` for an
    encoder whose weights are not there, both before any demo is collected (and before any progress bar). With
    ``cfg.eval_shift``, each run is then re-tested under those shifts from its saved policy (evaluation files
    beside its record; finished ones reused).
    """
    records = _train_and_test(cfg, progress)
    evaluate_shifts(cfg, records, progress)
    return records


def _train_and_test(cfg: KitchenRunConfig, progress: bool) -> list[RunRecord]:
    encoder, _ = validate_config(cfg)
    units = planned_runs(cfg)
    done = _existing(cfg.out / "records", units)
    pending = [u for u in units if any(rid not in done for rid in u.run_ids.values())]
    if not pending:
        return [done[rid] for u in units for rid in u.run_ids.values()]
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    session = Session(cfg, progress)
    try:
        session.build_encoder()  # before the bar: a missing checkpoint fails with a clean message
        bar = tqdm(pending, desc=f"runs {encoder}", unit="run", disable=not progress)
        with bar:
            for unit in bar:
                todo = [t for t in unit.tasks if unit.run_ids[t] not in done]
                new = (run_expert_unit(session, unit, todo) if encoder == CEILING
                       else run_bc_unit(session, unit, todo, bar.set_postfix_str))
                done |= {r.run_id: r for r in new}
    finally:  # Ctrl-C included: finished records are on disk already; only the envs need closing
        session.close()
        torch.set_num_threads(threads)
    return [done[rid] for u in units for rid in u.run_ids.values()]
