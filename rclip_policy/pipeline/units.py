"""The two kinds of training unit ``run_kitchen`` runs: the scripted expert (the ceiling; nothing to train)
and BC (LIV head + BC on the unit's tasks, best checkpoint on validation seeds, best AND final tested)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from rclip_policy.baselines.bc import BCPolicy
from rclip_policy.baselines.heads import LIVHead
from rclip_policy.common.seeds import eval_seeds
from rclip_policy.eval.records import RunRecord
from rclip_policy.pipeline.encoder_source import text_terms_note
from rclip_policy.pipeline.identity import RunUnit
from rclip_policy.pipeline.resume import keep_trained, resume_trained
from rclip_policy.pipeline.session import Session
from rclip_policy.pipeline.training import TrainedPolicy, train_policy

__all__ = ["run_expert_unit", "run_bc_unit", "evaluate_checkpoints"]


def run_expert_unit(s: Session, unit: RunUnit, todo: Sequence[str]) -> Iterator[tuple[Path, RunRecord]]:
    """The noiseless scripted expert on the test seeds of every ``todo`` task: (record file, record) each."""
    for task in todo:
        outcomes, secs = s.expert_outcomes(task)
        details = {"checkpoint": "scripted expert (noise 0)", "test_seeds": eval_seeds(s.evaluation.episodes)}
        yield s.record(unit, task, outcomes, {"test_eval": secs, "total": secs}, details, None)


def evaluate_checkpoints(s: Session, unit: RunUnit, task: str, trained: TrainedPolicy) -> tuple[list[bool], dict]:
    """Test outcomes of the best checkpoint (returned) and the final one (in the details)."""
    res, steps = trained.result, s.training.steps
    video = s.folders.out / "videos" / f"{unit.run_ids[task]}.mp4" if s.evaluation.video else None
    best = s.test(task, res.load("best"), trained.head, video, which="best")
    # The best checkpoint IS the final one when the last evaluation won, there was none, or the weights are
    # equal: test once, record it for both.
    same = res.best_step == steps or res.same_checkpoints()
    final = best if same else s.test(task, res.load("final"), trained.head, which="final")
    details = {
        "checkpoint": "best", "best_step": res.best_step, "final_step": steps,
        "best_test_success": best.success_rate, "final_test_success": final.success_rate,
        "final_outcomes": [bool(o) for o in final.successes], "test_seeds": best.seeds,
        "episode_lengths": best.lengths, "final_episode_lengths": final.lengths,
        "loss_curve": [[int(a), float(b)] for a, b in res.loss_curve],
        "liv_final_loss": trained.liv_history[-1] if trained.liv_history else None,
        "video": str(best.video) if best.video else None,
    }
    return best.successes, details | {"test_seconds": best.seconds + (final.seconds if final is not best else 0.0)}


def _validation(s: Session, unit: RunUnit,
                on_score: Callable[[str], None] | None) -> Callable[[BCPolicy, LIVHead | None, int], float] | None:
    """The BC validation hook of ``unit`` (None without validation episodes); ``on_score`` gets a status line."""
    if s.evaluation.val_episodes <= 0:
        return None

    def evaluate(policy: BCPolicy, head: LIVHead | None, step: int) -> float:
        score = s.validate(unit.tasks, policy, head, step)
        if on_score is not None:
            on_score(f"{'+'.join(unit.tasks)} s{unit.seed} step {step}: val {100 * score:.0f}%")
        return score

    return evaluate


def run_bc_unit(s: Session, unit: RunUnit, todo: Sequence[str],
                on_score: Callable[[str], None] | None = None) -> Iterator[tuple[Path, RunRecord]]:
    """Train the unit's policy (on all its tasks) and test it on the ``todo`` tasks (those not recorded yet);
    yields (record file, record) per task, as each is tested."""
    t_start = time.perf_counter()
    resumed = resume_trained(s, unit, todo)  # a policy kept by a run interrupted while testing: no retraining
    trained = resumed if resumed is not None else _train(s, unit, todo, on_score)
    shared: dict[str, Any] = trained.timings | s.timings
    hits = {t: s.cache_hits.get(t) for t in unit.tasks}
    for task in todo:
        outcomes, details = evaluate_checkpoints(s, unit, task, trained)
        timings = shared | {"test_eval": details.pop("test_seconds")}
        details |= {"feature_cache_hit": hits} | ({"resumed_training": True} if resumed is not None else {})
        if s.encoder is not None:
            details["liv_text_terms"] = text_terms_note(s.encoder)
        yield s.record(unit, task, outcomes, timings | {"total": time.perf_counter() - t_start}, details, trained)


def _train(s: Session, unit: RunUnit, todo: Sequence[str], on_score: Callable[[str], None] | None) -> TrainedPolicy:
    """Train the unit's policy on its tasks' features and keep it in the ``todo`` run folders before any test
    episode (``pipeline.resume``); its timings include the demos' and the encoding's."""
    feats = [f for t in unit.tasks for f in s.features(t)]
    views = [f for t in unit.tasks for f in s.views(t)]  # --augment's views ([] without)
    trained = train_policy(feats, s.training, unit.seed, s.device, use_features=s.encoder is not None,
                           evaluate=_validation(s, unit, on_score), progress=s.progress,
                           text_terms=s.encoder is not None and text_terms_note(s.encoder) == "on", views=views)
    trained.timings = {k: sum(s.task_timings[t][k] for t in unit.tasks) for k in ("demos", "encode")} | trained.timings
    keep_trained(s, unit, todo, trained)
    return trained
