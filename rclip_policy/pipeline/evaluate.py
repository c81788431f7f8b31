"""Re-testing finished runs on more (or other) test episodes without retraining: ``rclip-bench evaluate``.

``evaluate_runs(["runs/records/<run_id>"], episodes=20, first_episode=20)`` loads the run's saved policy
(``pipeline.saved``), rebuilds its encoder (``encoder_source.build_run_encoder``, from the saved settings) and
its test envs, refuses an encoder other than the one the policy was trained on, tests the checkpoint(s) on test
seeds ``1_000_000 + K ... 1_000_000 + K + N - 1`` and writes ``eval-<K>-<N>-<checkpoint>.json`` beside the
run's record (atomically). ``load_records`` merges those files into the run's record per test seed
(``eval.evaluations``), so ``rclip-bench table`` counts the new episodes with the old ones.

Growing a table in episodes: a run tested on its ``episodes`` (say 20) test seeds gains 20 more with
``rclip-bench evaluate RUNS/records/* --episodes 20 --first-episode 20`` (then ``--first-episode 40``, ...), and
``rclip-bench table RUNS`` rebuilds the tables over 40 episodes per run. ``--first-episode 0`` with the run's own
episode count re-runs its test episodes (a reproduction check: the command prints how many agree).

Shifted test sets (``envs.shifts``): ``evaluate_runs(..., shift="camera=0.05,light=0.5")`` (``rclip-bench evaluate
--shift``) tests the same policies on the same test seeds in shifted envs and writes
``eval-<K>-<N>-<checkpoint>-<shift slug>.json`` (``details.shift``: the label), which ``load_records`` never merges
into the canonical record; ``eval.shift_tables`` pairs them with the canonical episodes. ``rclip-bench kitchen
--eval-shift`` calls ``evaluate_shifts`` after training (the same path, the run's saved policy).

The expert ceiling has nothing saved: its rows are re-evaluated from the record's settings (noise 0). Interrupt-safe:
each finished evaluation file is written atomically and a rerun skips the files that exist.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclip_policy.common.errors import CheckpointError
from rclip_policy.common.seeds import EVAL_SEED_OFFSET, eval_seeds
from rclip_policy.envs.tasks import DEFAULT_MOUNT_SHIFT
from rclip_policy.experts.versions import ORIGINAL_EXPERT
from rclip_policy.envs.shifts import ShiftSet, as_shift_set
from rclip_policy.eval.evaluations import evaluation_files, evaluation_name, merge_evaluations
from rclip_policy.common.rows import CEILING
from rclip_policy.eval.records import RECORD_NAME, RunRecord, read_record, record_path
from rclip_policy.rollouts.rollout import ExpertAgent, RolloutResult
from rclip_policy.pipeline.config import CHECKPOINT_CHOICES, KitchenRunConfig, checkpoint_names
from rclip_policy.pipeline.encoder_source import encoder_dtype, encoder_identity
from rclip_policy.pipeline.identity import ResolvedRun
from rclip_policy.pipeline.saved import SavedPolicy, load_run_policy
from rclip_policy.pipeline.pending import finished, run_pending
from rclip_policy.pipeline.session import Session

__all__ = ["CHECKPOINT_CHOICES", "Evaluation", "EncoderMismatchError", "resolve_runs", "evaluate_runs",
           "evaluate_shifts"]



class EncoderMismatchError(CheckpointError):
    """The encoder rebuilt for a saved policy is not the one it was trained on (e.g. rebuilt shipped weights)."""


@dataclass
class Evaluation:
    """One evaluation record written (or found) by ``evaluate_runs``.

    Attributes:
        run_id: the run re-tested.
        checkpoint: ``best`` or ``final``.
        path: the evaluation file (``eval-<K>-<N>-<checkpoint>.json`` in the run folder).
        record: its contents.
        reused: True when the file existed already (nothing was run).
        overlap: test seeds of this evaluation the run already had outcomes for (record or earlier evaluations).
        agree: of those, how many gave the same outcome again.
    """

    run_id: str
    checkpoint: str
    path: Path
    record: RunRecord
    reused: bool
    overlap: int = 0
    agree: int = 0


def resolve_runs(sources: Sequence[str | Path], out: str | Path = "runs") -> list[Path]:
    """Run folders for ``sources``: run folders (holding ``record.json``) or run ids under ``OUT/records``;
    ``ValueError`` naming what was not found."""
    dirs = []
    for src in sources:
        for cand in (Path(src), Path(out) / "records" / str(src)):
            if (cand / RECORD_NAME).is_file():
                dirs.append(cand)
                break
        else:
            raise ValueError(f"no run record for {str(src)!r}: give a run folder (holding {RECORD_NAME}) or a run id "
                             f"under {Path(out) / 'records'} (--out RUNS for another runs folder)")
    return list(dict.fromkeys(dirs))


class _Runner:
    """The session (encoder + envs + evaluation workers) of the runs that rebuild the same encoder and envs.

    One session is open at a time: each holds its worker processes, every one with its envs and a copy of the
    encoder (~0.6-1.2 GB), until it is closed. Keeping every run's session open, as this did until 2026-12-21, kept
    every run's workers alive until the end, and a 25-run shifted re-test filled 24 GB. Runs that share a session
    are consecutive in practice (a run's checkpoints); a session asked for again is rebuilt (an encoder build and
    a worker start, seconds)."""

    def __init__(self, out: Path, device: str | None, eval_envs: int | None, encoder: Any, progress: bool,
                 shift: ShiftSet | None = None, eval_workers: int | None = None) -> None:
        self.out, self.device, self.eval_envs, self.encoder, self.progress = out, device, eval_envs, encoder, progress
        self.shift, self.eval_workers = shift, eval_workers
        self._open: tuple[str, Session] | None = None  # (its config key, the session)

    def close(self) -> None:
        if self._open is not None:
            self._open[1].close()
            self._open = None

    def session(self, cfg: KitchenRunConfig) -> Session:
        key = repr(sorted(cfg.to_dict().items()))
        if self._open is None or self._open[0] != key:
            self.close()  # the previous session's workers go before this one's start
            self._open = (key, Session(cfg, self.progress, self.shift))
        return self._open[1]

    def expert_config(self, rec: RunRecord) -> KitchenRunConfig:
        c = rec.config
        return KitchenRunConfig(encoder=CEILING, tasks=(rec.task,), horizon=c.get("horizon"), out=self.out,
                                mount_shift=c.get("mount_shift", DEFAULT_MOUNT_SHIFT),
                                expert=c.get("expert", ORIGINAL_EXPERT),  # a record without one: made with v1
                                eval_envs=self.eval_envs or c.get("eval_envs", 1),
                                **({} if self.eval_workers is None else {"eval_workers": self.eval_workers}))

    def policy_config(self, saved: SavedPolicy) -> KitchenRunConfig:
        cfg = saved.run_config(device=self.device, eval_envs=self.eval_envs, eval_workers=self.eval_workers,
                               out=self.out)
        if saved.meta["config"].get("encoder_object"):
            if self.encoder is None:
                raise ValueError(f"run {saved.meta['run_id']} was trained with a Python encoder object "
                                 f"({saved.meta['config']['encoder']!r}), which cannot be rebuilt from its name; "
                                 "pass it: evaluate_runs(..., encoder=the_object)")
            cfg.encoder = self.encoder
        return cfg


def _check_encoder(s: Session, saved: SavedPolicy) -> None:
    """Refuse an encoder other than the policy's: the run id's encoder part first (weights spec, shipped-weights
    fingerprint; no build needed), then the built encoder's contract fingerprint (when it runs in the same dtype)."""
    meta, rid = saved.meta, saved.meta["run_id"]
    if meta.get("encoder_identity") is None:  # the proprio floor: no encoder
        return
    now, then = encoder_identity(s.run.source), meta["encoder_identity"]
    changed = sorted(k for k in set(now) | set(then) if now.get(k) != then.get(k))
    if changed:
        what = ", ".join(f"{k}: {then.get(k)!r} -> {now.get(k)!r}" for k in changed)
        raise EncoderMismatchError(
            f"run {rid}: the encoder changed since the policy was trained ({what}); the policy only fits the encoder "
            "it was trained on: restore those weights, or retrain it (`rclip-bench kitchen`)")
    s.build_encoder()
    if meta.get("encoder_dtype") == encoder_dtype(s.device) and s.encoder.fingerprint != meta["encoder_fingerprint"]:
        raise EncoderMismatchError(
            f"run {rid}: the rebuilt encoder {s.encoder_name!r} has fingerprint {s.encoder.fingerprint}, the policy was "
            f"trained on {meta['encoder_fingerprint']} (other weights or preprocessing); restore the encoder it was "
            "trained with, or retrain (`rclip-bench kitchen`)")


def _evaluation_record(rec: RunRecord, which: str, res: RolloutResult, first: int, s: Session,
                       build_seconds: float) -> RunRecord:
    details = {"kind": "evaluation", "checkpoint": which, "first_episode": first, "episodes": len(res.seeds),
               "test_seeds": res.seeds, "episode_lengths": res.lengths, "test_success": res.success_rate,
               "device": s.device, "eval_envs": s.evaluation.eval_envs}
    if s.evaluator.shift is not None:
        details["shift"] = s.evaluator.shift.label
    config = {k: v for k, v in rec.config.items() if k != "details"} | {"details": details}
    timings = {"encoder_build": build_seconds, "test_eval": res.seconds}
    # commit and versions: stamped by the loop (pending.run_pending) when it writes the record
    return RunRecord(encoder=rec.encoder, task=rec.task, seed=rec.seed, config=config, commit="", versions={},
                     outcomes=[bool(o) for o in res.successes], eval_curve=rec.eval_curve,
                     timings=timings, best_success=rec.best_success, final_success=rec.final_success,
                     which_checkpoint=which, run_id=rec.run_id)


def _known(rec: RunRecord, which: str) -> dict[int, bool]:
    """Test seed -> outcome the run has for ``which`` (its record with earlier evaluations merged)."""
    d = rec.config.get("details") or {}
    if which == "best" or "final_outcomes" not in d:
        return dict(zip(d.get("test_seeds") or [], rec.outcomes))
    return dict(zip(d.get("final_test_seeds", d.get("test_seeds") or []), d["final_outcomes"]))


def _evaluate_run(runner: _Runner, run_dir: Path, rec: RunRecord, todo: Sequence[str], seeds: list[int],
                  first: int) -> dict[str, tuple[RunRecord, RolloutResult]]:
    """The evaluation records of ``todo`` checkpoints of one run (nothing written yet)."""
    if rec.encoder == CEILING:  # nothing saved: the scripted expert, from the record's settings
        s = runner.session(runner.expert_config(rec))
        res = s.evaluator.evaluate(ExpertAgent(noise=0.0, version=s.run.specs.demos.expert), rec.task, seeds, progress=s.progress,
                                   desc=f"expert {rec.task}")
        return {"best": (_evaluation_record(rec, "best", res, first, s, 0.0), res)}
    saved = load_run_policy(run_dir)
    s = runner.session(runner.policy_config(saved))
    if s.encoder_name != rec.encoder:
        raise CheckpointError(f"{run_dir}: the saved settings rebuild encoder {s.encoder_name!r}, the record says "
                              f"{rec.encoder!r} (was the encoder renamed?)")
    built_before = s.encoder is not None
    _check_encoder(s, saved)
    build = 0.0 if built_before else s.timings.get("encoder_build", 0.0)  # shared sessions build once
    out: dict[str, tuple[RunRecord, RolloutResult]] = {}
    head = saved.head(s.device)
    for which in todo:
        if which == "final" and "best" in out and saved.meta["best_step"] == saved.meta["final_step"]:
            res = out["best"][1]  # the best checkpoint IS the final one: evaluated once
        else:
            res = s.test(rec.task, saved.policy(which, s.device), head, which=which, seeds=seeds)
        out[which] = (_evaluation_record(rec, which, res, first, s, build), res)
    return out


def evaluate_runs(sources: Sequence[str | Path], *, episodes: int, first_episode: int = 0, checkpoint: str = "both",
                  out: str | Path = "runs", device: str | None = None, eval_envs: int | None = None,
                  threads: int = 1, progress: bool = True, encoder: Any = None,
                  shift: ShiftSet | str | None = None, eval_workers: int | None = None) -> list[Evaluation]:
    """Re-test the saved policies of ``sources`` (run folders or run ids under ``OUT/records``) on test episodes
    ``first_episode`` .. ``first_episode + episodes - 1``; one ``Evaluation`` per run and checkpoint, in order.

    ``checkpoint``: best, final or both. ``device`` / ``eval_envs`` default to the run's own (``auto``: cuda when
    present); ``eval_workers``: processes for the episodes (None: the default, one per core; not the run's own, since
    it plays no part in the outcomes). ``encoder``: the encoder object of runs made with one (Python API). ``shift``: test in shifted envs
    (``envs.shifts``; its own evaluation files, never merged into the record). Raises ``ValueError`` (bad
    arguments, unknown run), ``PolicyFileError`` (missing / damaged saved policy) and ``EncoderMismatchError``,
    each before anything of that run is evaluated; finished evaluation files are kept and reused on a rerun
    (the runs go through the one loop, ``pending.run_pending``)."""
    if episodes < 1 or first_episode < 0:
        raise ValueError(f"need episodes >= 1 and first_episode >= 0, got {episodes} and {first_episode}")
    checkpoint_names(checkpoint)  # an unknown choice fails before any run is read
    dirs = resolve_runs(sources, out)
    seeds = eval_seeds(episodes, EVAL_SEED_OFFSET + first_episode)
    shift = as_shift_set(shift)
    runner = _Runner(Path(out), device, eval_envs, encoder, progress, shift, eval_workers)
    slug = shift.slug if shift is not None else None
    plans = [_plan(d, checkpoint, first_episode, episodes, slug) for d in dirs]
    before = {p for plan in plans for p in plan.paths.values() if finished(p) is not None}

    def work(plan: _RunPlan, todo_paths: list[Path], status: Any) -> Iterator[tuple[Path, RunRecord]]:
        t0 = time.perf_counter()
        # what the run had before (its record and readable other evaluations), for the agreement on shared
        # seeds; a shifted evaluation is compared with nothing (its episodes are meant to differ)
        plan.known = None if slug else merge_evaluations(plan.rec, [
            (str(p), r) for p in evaluation_files(plan.run_dir)
            if p not in plan.paths.values() and (r := finished(p)) is not None])
        missing = [w for w, p in plan.paths.items() if p in todo_paths]
        new = _evaluate_run(runner, plan.run_dir, plan.rec, missing, seeds, first_episode)
        for which in missing:
            ev = new[which][0]
            ev.timings["total"] = time.perf_counter() - t0
            yield plan.paths[which], ev

    done = run_pending(plans, lambda plan: list(plan.paths.values()), work, threads=threads, close=runner.close)
    return [_evaluation(plan, which, path, done[path], path in before, seeds)
            for plan in plans for which, path in plan.paths.items()]


@dataclass
class _RunPlan:
    """One run to re-test: its folder, record, and the evaluation file of each checkpoint."""

    run_dir: Path
    rec: RunRecord
    paths: dict[str, Path]
    known: RunRecord | None = None


def _plan(run_dir: Path, checkpoint: str, first: int, episodes: int, slug: str | None) -> _RunPlan:
    rec = read_record(run_dir / RECORD_NAME)
    todo = checkpoint_names(checkpoint, rec.encoder)
    return _RunPlan(run_dir, rec, {w: run_dir / evaluation_name(first, episodes, w, slug) for w in todo})


def _evaluation(plan: _RunPlan, which: str, path: Path, ev: RunRecord, reused: bool, seeds: list[int]) -> Evaluation:
    if reused:
        return Evaluation(plan.rec.run_id, which, path, ev, reused=True)
    had = _known(plan.known, which) if plan.known is not None else {}
    same = [had[s] == o for s, o in zip(seeds, ev.outcomes) if s in had]
    return Evaluation(plan.rec.run_id, which, path, ev, reused=False, overlap=len(same), agree=sum(same))


def evaluate_shifts(run: ResolvedRun, records: Sequence[RunRecord], progress: bool = True) -> list[Evaluation]:
    """``rclip-bench kitchen --eval-shift``: re-test the finished runs of ``records`` (their saved policies) under
    each of the run's evaluation spec's ``shifts`` on its first ``shift_episodes`` (0: all) test seeds, the
    checkpoint(s) ``shift_checkpoint``; finished files are reused."""
    ev, folders, encoder = run.specs.evaluation, run.specs.folders, run.source.choice.encoder
    if not ev.shifts:
        return []
    dirs = [record_path(folders.records, r.run_id).parent for r in records]
    out = []
    for shift in ev.shifts:
        out += evaluate_runs(dirs, episodes=ev.shift_test_episodes, checkpoint=ev.shift_checkpoint,
                             out=folders.out, threads=run.specs.threads, progress=progress,
                             encoder=None if isinstance(encoder, str) else encoder, shift=shift)
    return out
