"""``Session``: what the units of one ``run_kitchen`` call (or of one ``evaluate_runs`` group) share: the resolved
run (``identity.ResolvedRun``, read only: its env, demos, evaluation and folders specs), the evaluation envs, the
frozen encoder, the demos and their features (collected / encoded once per task; with ``--augment`` also the
features of the frames' augmented views, ``data.views``, and with ``--demo-shift`` those of the demos' randomised
renders, ``data.demo_renders``), and the records' contents (a trained policy is saved
beside its record first; the loop, ``pending.run_pending``, writes the record)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rclip_policy.baselines.bc import BCPolicy
from rclip_policy.baselines.heads import LIVHead
from rclip_policy.common.seeds import eval_seeds, val_seeds
from rclip_policy.data.demo_renders import collect_renders
from rclip_policy.data.demos import collect_demos, load_demos
from rclip_policy.data.views import DemoViews
from rclip_policy.envs.shifts import ShiftSet
from rclip_policy.rollouts.feature_cache import EpisodeFeatures, cached_features, dataset_identity
from rclip_policy.eval.records import RunRecord, record_path
from rclip_policy.rollouts.parallel import make_evaluator, resolve_workers
from rclip_policy.rollouts.rollout import ExpertAgent, FeatureAgent, RolloutResult
from rclip_policy.common.rows import KITCHEN_BASELINES
from rclip_policy.pipeline.config import KitchenRunConfig
from rclip_policy.pipeline.encoder_source import build_run_encoder
from rclip_policy.pipeline.identity import ResolvedRun, RunUnit, resolve_run
from rclip_policy.pipeline.saved import save_run_policy
from rclip_policy.pipeline.training import TrainedPolicy

__all__ = ["Session"]


class Session:
    """State shared by the units of one ``run_kitchen`` call: envs, the encoder, demos and features.

    ``progress`` shows bars for demo collection, encoding, validation and test episodes. ``shift``: an
    evaluation-time shift of the test envs (``envs.shifts``; re-evaluation only, ``pipeline.evaluate``).
    """

    def __init__(self, run: KitchenRunConfig | ResolvedRun, progress: bool, shift: ShiftSet | None = None) -> None:
        self.run = run = resolve_run(run)  # a ResolvedRun is taken as it is
        self.encoder_name, self.tasks, self.progress = run.encoder, run.tasks, progress
        self.records_dir, env, ev = run.records_dir, run.specs.env, run.specs.evaluation
        self.device, self.training, self.evaluation, self.folders = (run.specs.device, run.specs.training, ev,
                                                                      run.specs.folders)
        self.workers = resolve_workers(ev.eval_workers)  # demo collection, validation and test episodes
        self.evaluator = make_evaluator(self.workers, run.specs.threads, image_size=env.image_size,
                                        camera=env.camera, n_envs=ev.eval_envs, horizon=ev.horizon, shift=shift,
                                        randomization=env.randomization(), scene=env.scene)
        self.encoder: Any = None
        self.timings: dict[str, float] = {}
        self._feats: dict[str, list[EpisodeFeatures]] = {}
        self._views: dict[str, list[EpisodeFeatures]] = {}
        self._datasets: dict[str, Path] = {}  # task -> its demo dataset folder
        self.task_timings: dict[str, dict[str, float]] = {}  # task -> demos / encode seconds
        self.cache_hits: dict[str, bool] = {}  # task -> were its features read from the cache
        self._expert: dict[str, list[bool]] = {}

    def close(self) -> None:
        self.evaluator.close()

    # -- inputs ----------------------------------------------------------------------------------------
    def build_encoder(self) -> None:
        """Build the frozen encoder with its text source and probe it (first, so missing weights or a broken
        plug-in fail before minutes of demo collection, and write no cache entry or record)."""
        if self.encoder_name in KITCHEN_BASELINES or self.encoder is not None:
            return
        t0 = time.perf_counter()
        self.encoder = build_run_encoder(self.run.source)  # the names resolved once, by resolve_run
        self.timings["encoder_build"] = time.perf_counter() - t0

    def features(self, task: str) -> list[EpisodeFeatures]:
        """The task's demo features (demos collected if needed; raw proprio/actions for the proprio row)."""
        if task in self._feats:
            return self._feats[task]
        demos, folders = self.run.specs.demos, self.folders
        t0 = time.perf_counter()
        ds_dir = self._demos(task)
        t_demos, t0 = time.perf_counter() - t0, time.perf_counter()
        if self.encoder is None:  # proprio floor: no frames needed beyond proprio and actions
            feats = [EpisodeFeatures(e.task, e.instruction, e.seed, np.zeros((e.length + 1, 0), np.float32),
                                     np.zeros((1, 0), np.float32), e.proprio, e.actions) for e in load_demos(ds_dir)]
        else:
            res = cached_features(self.encoder, lambda: load_demos(ds_dir), folders.cache_dir,
                                  dataset_identity(ds_dir), image_size=demos.env.image_size, progress=self.progress,
                                  label=ds_dir.name)
            feats, self.cache_hits[task] = res.features, res.hit
        self.task_timings[task] = {"demos": t_demos, "encode": time.perf_counter() - t0}
        self._feats[task] = feats
        return feats

    def views(self, task: str) -> list[EpisodeFeatures]:
        """The features of the task's extra training views, view-major: the frames' augmented views
        (``--augment``), then the demos' randomised renders (``--demo-shift``); [] without either or without an
        encoder. Each is cached beside the features (keyed on its spec); the renders' time is added to the task's
        ``demos`` timing, the encoding to its ``encode``, their cache hits to its ``cache_hits`` (a hit only when
        every file was read)."""
        if self.encoder_name in KITCHEN_BASELINES:
            return []
        if task not in self._views:
            self.features(task)  # the demos (and the unaugmented features) first
            self._views[task] = self._augmented(task) + self._renders(task)
        return self._views[task]

    def _augmented(self, task: str) -> list[EpisodeFeatures]:
        aug = self.training.augment
        if not aug.active:
            return []
        ds_dir = self._demos(task)
        return self._encoded(task, lambda: DemoViews(load_demos(ds_dir), aug), dataset_identity(ds_dir),
                             f"{ds_dir.name}-views", aug.feature_identity())

    def _renders(self, task: str) -> list[EpisodeFeatures]:
        spec = self.training.demo_shift
        if not spec.active:
            return []
        self._demos(task)
        t0 = time.perf_counter()
        path = collect_renders(self.run.specs.demos.config(task), spec, self.folders.data_dir,
                               progress=self.progress, workers=self.workers)
        self.task_timings[task]["demos"] += time.perf_counter() - t0
        return self._encoded(task, lambda: load_demos(path), dataset_identity(path), path.name, None)

    def _encoded(self, task: str, episodes: Callable[[], Sequence[Any]], identity: str, label: str,
                 views: dict[str, Any] | None) -> list[EpisodeFeatures]:
        """``cached_features`` of one set of views, its time and hit added to the task's."""
        t0 = time.perf_counter()
        res = cached_features(self.encoder, episodes, self.folders.cache_dir, identity,
                              image_size=self.run.specs.demos.env.image_size, progress=self.progress, label=label,
                              views=views)
        self.cache_hits[task] = self.cache_hits.get(task, True) and res.hit
        self.task_timings[task]["encode"] += time.perf_counter() - t0
        return res.features

    def _demos(self, task: str) -> Path:
        """The task's demo dataset folder (collected on first use)."""
        if task not in self._datasets:
            self._datasets[task] = collect_demos(self.run.specs.demos.config(task), self.folders.data_dir,
                                                 progress=self.progress, workers=self.workers)
        return self._datasets[task]

    # -- evaluation ------------------------------------------------------------------------------------
    def _agent(self, policy: BCPolicy, head: LIVHead | None) -> FeatureAgent:
        return FeatureAgent(policy, self.encoder, head, self.device)

    def validate(self, tasks: Sequence[str], policy: BCPolicy, head: LIVHead | None, step: int | None = None) -> float:
        """Mean validation success over ``tasks`` (checkpoint selection; never the test seeds)."""
        seeds = val_seeds(self.evaluation.val_episodes)
        at = f" step {step}" if step is not None else ""
        return float(np.mean([self.evaluator.evaluate(self._agent(policy, head), t, seeds, progress=self.progress,
                                                      desc=f"validation {t}{at}").success_rate for t in tasks]))

    def test(self, task: str, policy: BCPolicy, head: LIVHead | None, video: Path | None = None,
             which: str = "best", seeds: Sequence[int] | None = None) -> RolloutResult:
        """Test episodes of ``task`` (``seeds``, default the run's ``eval_seeds(episodes)``); ``which`` (best /
        final checkpoint) labels the progress bar."""
        seeds = eval_seeds(self.evaluation.episodes) if seeds is None else seeds
        return self.evaluator.evaluate(self._agent(policy, head), task, seeds, video=video, progress=self.progress,
                                       desc=f"test {which} checkpoint {self.encoder_name} {task}")

    def expert_outcomes(self, task: str) -> tuple[list[bool], float]:
        """The expert's test outcomes on ``task`` (computed once: they do not depend on the seed)."""
        t0 = time.perf_counter()
        if task not in self._expert:
            res = self.evaluator.evaluate(ExpertAgent(noise=0.0, version=self.run.specs.demos.expert), task,
                                          eval_seeds(self.evaluation.episodes),
                                          progress=self.progress, desc=f"expert {task}")
            self._expert[task] = res.successes
        return self._expert[task], time.perf_counter() - t0

    # -- records ---------------------------------------------------------------------------------------
    def save_policy(self, unit: RunUnit, task: str, trained: TrainedPolicy) -> Path:
        """Save ``trained`` into the run folder of (``unit``, ``task``) (``pipeline.saved``); returns the JSON's path."""
        return save_run_policy(record_path(self.records_dir, unit.run_ids[task]).parent, run_id=unit.run_ids[task],
                               encoder=self.encoder_name, task=task, seed=unit.seed, specs=self.run.specs,
                               train_tasks=unit.tasks, trained=trained, encoder_obj=self.encoder,
                               source=self.run.source)

    def record(self, unit: RunUnit, task: str, outcomes: list[bool], timings: dict[str, float],
               details: dict[str, Any], trained: TrainedPolicy | None) -> tuple[Path, RunRecord]:
        """The run's record and where it goes, after saving its policy (``pipeline.saved``) for a trained one;
        the loop (``pending.run_pending``) stamps its provenance and writes it."""
        encoder = self.encoder_name
        if trained is not None:  # first: a record implies its policy
            self.save_policy(unit, task, trained)
        config = self.run.settings[task] | {"task": task, "seed": unit.seed, "details": details}
        res = trained.result if trained is not None else None
        rec = RunRecord(
            encoder=encoder, task=task, seed=unit.seed, config=config, commit="", versions={},  # stamped by the loop
            outcomes=[bool(o) for o in outcomes], eval_curve=list(res.eval_curve) if res else [],
            timings={k: float(v) for k, v in timings.items()},
            best_success=res.best_success if res else float("nan"),
            final_success=res.final_success if res else float("nan"),
            which_checkpoint="best", run_id=unit.run_ids[task],
        )
        return record_path(self.records_dir, rec.run_id), rec
