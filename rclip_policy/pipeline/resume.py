"""Resuming an interrupted test phase: a BC unit's trained policy is kept BEFORE its test episodes, so a rerun after
Ctrl-C (or a crash) during testing tests the kept policy instead of training again (~8 min at the quick start's
budget).

:func:`keep_trained` writes, into each pending task's run folder, the policy files (``pipeline.saved``, as the
record would) and ``training.json``: what the record needs of the training (best step and success, the
validation and loss curves, the LIV-head history, the training timings). :func:`resume_trained` reads them back
into a ``TrainedPolicy`` when every pending task's folder has them and the encoder is the one the policy was
trained on (its contract fingerprint), else None (train as usual; a damaged file is no error, only a retrain).
The folder is the run id's, a hash of every setting, so a kept policy was trained with exactly these settings;
its record is the one an uninterrupted run writes, but for its test timings and ``details.resumed_training``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rclip_policy.baselines.bc import BCResult
from rclip_policy.common.io import atomic_write_json
from rclip_policy.eval.records import record_path
from rclip_policy.pipeline.saved import PolicyFileError, has_saved_policy, load_run_policy
from rclip_policy.pipeline.training import TrainedPolicy

__all__ = ["TRAINING_JSON", "keep_trained", "resume_trained"]

TRAINING_JSON = "training.json"


def _run_dirs(s: Any, unit: Any, tasks: Sequence[str]) -> list[Path]:
    return [record_path(s.records_dir, unit.run_ids[t]).parent for t in tasks]


def keep_trained(s: Any, unit: Any, tasks: Sequence[str], trained: TrainedPolicy) -> None:
    """Write ``trained`` (policy files + ``training.json``) into the run folders of ``tasks`` (a ``Session`` ``s``,
    a ``RunUnit`` ``unit``), before any test episode."""
    res = trained.result
    facts = {"best_step": res.best_step, "best_success": res.best_success, "final_success": res.final_success,
             "eval_curve": [list(p) for p in res.eval_curve], "loss_curve": [list(p) for p in res.loss_curve],
             "liv_history": trained.liv_history, "timings": trained.timings}
    for task, run_dir in zip(tasks, _run_dirs(s, unit, tasks)):
        s.save_policy(unit, task, trained)
        atomic_write_json(run_dir / TRAINING_JSON, facts | {"run_id": unit.run_ids[task]}, sort_keys=True)


def _fingerprint(encoder: Any) -> str | None:
    return str(encoder.fingerprint) if encoder is not None else None


def resume_trained(s: Any, unit: Any, tasks: Sequence[str]) -> TrainedPolicy | None:
    """The policy kept for ``tasks`` by an interrupted run of the same unit, or None when there is none (or it
    is incomplete, damaged, or from another encoder build)."""
    dirs = _run_dirs(s, unit, tasks)
    if not dirs or not all(has_saved_policy(d) and (d / TRAINING_JSON).is_file() for d in dirs):
        return None
    try:
        saved = load_run_policy(dirs[0])
        facts = json.loads((dirs[0] / TRAINING_JSON).read_text())
    except (PolicyFileError, OSError, ValueError):
        return None
    if facts.get("run_id") != unit.run_ids[tasks[0]] or saved.meta.get("encoder_fingerprint") != _fingerprint(s.encoder):
        return None
    device = s.device
    final, best = saved.policy("final", device), saved.policy("best", device)
    result = BCResult(policy=final, final_state=final.state_dict(), best_state=best.state_dict(),
                      best_step=int(facts["best_step"]), best_success=float(facts["best_success"]),
                      final_success=float(facts["final_success"]),
                      eval_curve=[(int(a), float(b)) for a, b in facts["eval_curve"]],
                      loss_curve=[(int(a), float(b)) for a, b in facts["loss_curve"]])
    return TrainedPolicy(result, saved.head(device), list(facts["liv_history"]), dict(facts["timings"]))
