"""The end-to-end kitchen benchmark: demos -> frozen features -> LIV head -> BC -> closed-loop evaluation -> records.

``run_kitchen(KitchenRunConfig(encoder="robotic", tasks=("open_microwave",)))`` runs, per seed:

1. collect (or reuse) ``demos`` scripted-expert demonstrations per task (``collect_demos``, resumable);
2. encode every demo frame once with the frozen encoder (``eval.feature_cache``, on-disk cache);
3. train a LIV head on those features (``baselines.heads``; ``head="identity"`` keeps the raw features);
4. train language-conditioned BC (``baselines.bc``; LIV Table 5 / R3M settings) and evaluate it every
   ``eval_every`` steps on ``val_episodes`` VALIDATION resets (seeds 2_000_000 + i) to pick the best checkpoint;
5. evaluate the best AND the final checkpoint on ``episodes`` TEST resets (seeds 1_000_000 + i) per task;
6. write one ``RunRecord`` per (encoder, task, seed) under ``out/records/`` (atomically).

Records hold the BEST checkpoint's test outcomes (``which_checkpoint="best"``, as LIV and R3M report the best
checkpoint; ours is selected on validation seeds, theirs on the evaluation episodes themselves). The final
checkpoint's test outcomes, the loss curve and other details are in ``record.config["details"]``
(``best_step``, ``final_step``, ``best_test_success``, ``final_test_success``, ``final_outcomes``,
``test_seeds``, ``episode_lengths``, ``final_episode_lengths``, ``loss_curve``, ``liv_final_loss``, ``video``,
``feature_cache_hit``); ``record.config`` minus ``details``, ``task`` and ``seed`` is what the run id hashes.
``best_success`` / ``final_success`` are validation success rates (``BCResult``'s); ``eval_curve`` is the
validation curve. ``timings`` (seconds): ``demos`` (collecting or loading the demos in this call),
``encoder_build``, ``encode`` (features, cached or not), ``liv``, ``bc`` (optimisation only), ``val_eval``,
``test_eval`` (best + final checkpoint), ``total``. In a multitask unit the shared phases are the unit's.

Special rows: ``encoder="proprio"`` is BC on proprioception alone (the floor; no encoder, no rendering) and
``encoder="expert"`` the scripted expert itself on the same test seeds (the ceiling; noise 0).

``multitask=True`` trains ONE policy over all ``tasks`` conditioned on the instruction (LIV's protocol, used for
``--task all``); its validation score is the mean over tasks, and it yields one record per task.

Resumable: a run whose record exists (same encoder, task, seed and config hash) is skipped, before any demo
is collected or encoder built; an interrupted sweep keeps every record it finished. Deterministic: the same
config, seed and CPU give the same records (outcomes, curves and losses; timings aside).
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from rclip_policy.baselines.bc import BCConfig, BCDataset, BCPolicy, BCResult, train_bc
from rclip_policy.baselines.heads import HEAD_KINDS, LIVHead, LIVHeadConfig, train_liv_head
from rclip_policy.data.demos import DemoConfig, collect_demos, load_demos
from rclip_policy.envs.kitchen import DEFAULT_MOUNT_SHIFT, ResetRandomization
from rclip_policy.envs.tasks import UnknownNameError, get_task, task_names
from rclip_policy.eval.feature_cache import EpisodeFeatures, cached_features, dataset_identity
from rclip_policy.eval.records import (
    RunRecord,
    collect_versions,
    config_hash,
    git_commit,
    is_done,
    read_record,
    record_path,
    run_id,
    write_record,
)
from rclip_policy.eval.rollout import ExpertAgent, FeatureAgent, KitchenEvaluator, eval_seeds, val_seeds
from rclip_policy.eval.tables import CEILING, FLOOR, format_cell, summarize

__all__ = ["KitchenRunConfig", "PROTOCOL_VERSION", "SPECIAL_ENCODERS", "validate_config", "resolve_tasks",
           "run_config", "planned_runs", "TrainedPolicy", "train_policy", "run_kitchen", "print_summary"]

# Bump when a change of this module changes results for an unchanged config (invalidates old records).
PROTOCOL_VERSION = 1
SPECIAL_ENCODERS = (CEILING, FLOOR)  # "expert" (ceiling row), "proprio" (floor row)
ALL_TASKS = "all"
_REPO_ROOT = Path(__file__).resolve().parents[1]


@dataclass
class KitchenRunConfig:
    """One benchmark invocation (one encoder; several tasks and seeds).

    Attributes:
        encoder: encoder registry name or alias (``clip``, ``alpha``, ``robotic``, ``random``, ...), or
            ``proprio`` (BC on proprioception only, the floor row) or ``expert`` (scripted expert, the ceiling).
        tasks: task slugs; ``("all",)`` means every task of the registry.
        multitask: train ONE instruction-conditioned policy over all ``tasks`` (LIV's protocol) instead of one
            policy per task.
        seeds: training seeds (BC and LIV-head initialisation and sampling); one record per task and seed.
        demos: successful expert demonstrations per task (R3M: 25 per view; LIV: 50).
        episodes: test episodes per task and checkpoint (seeds 1_000_000 + i).
        val_episodes: validation episodes per task at each periodic evaluation (seeds 2_000_000 + i); they
            select the best checkpoint. 0: no periodic evaluation, the final checkpoint is the best.
        steps: BC optimiser steps (R3M: 20k; ~30 s on one CPU core at batch 32).
        eval_every: validation every this many BC steps (and at the last step). R3M evaluates every 1000 steps;
            every 10000 (twice per run) keeps validation rollouts (~8 s per failed episode) affordable.
        liv_steps: LIV-head optimiser steps (ignored by the identity head).
        head: LIV head kind: ``mlp``, ``linear`` or ``identity`` (raw encoder features).
        camera: camera name (see ``rclip_policy.envs.render.CAMERAS``).
        image_size: rendered frame size in pixels (demos and evaluation; the encoder resizes to its input).
        noise: std of the expert's Gaussian action noise in the demonstrations.
        mount_shift: half-width (m) of the uniform x/y reset shift of the robot's mount, in demos, validation and
            test alike (0.04 by default). A blind policy replays the demonstrated motion well at 0.04 (58% with one
            policy per task); wider shifts make the policy look. Part of the run id when not the default.
        bc_hidden: hidden layer widths of the BC MLP (R3M / LIV: 256, 256), in the run id's ``bc`` settings.
            1024-1024 did not fit the five tasks better as one multi-task policy (``benchmarks/bc_fit.py``).
        out: output folder; records go to ``out/records/<run_id>/record.json``, videos to ``out/videos/``.
        data_dir: where demo datasets are collected / found.
        cache_dir: where encoded demo features are cached.
        weights: encoder weight spec overriding the registry default (see ``rclip_policy.encoders.weights``).
        device: torch device of the encoder, head and policy.
        video: save a video of the first test episode of the best checkpoint (mp4, GIF without ffmpeg).
        eval_envs: envs per task stepped in lock-step during evaluation (one batched encoder pass per step).
            Rendering dominates a step, so batching saves only ~5% with the Mini encoders, while each env holds
            ~0.6 GB (MuJoCo kitchen + GL buffers): 1 by default.
        horizon: evaluation episode length override (None: the task's horizon; a budget knob for smoke tests).
        threads: torch intra-op threads while the run lasts (restored afterwards). A run renders and encodes one
            env step at a time, where a second thread gains little; and two processes that each spin two
            OpenMP threads on 2 cores slowed robotic evaluation ~10x (88 s instead of ~8 s per episode). To use
            both cores, run two sweeps side by side with 1 thread each. Not part of the run id.
    """

    encoder: str = "robotic"
    tasks: tuple[str, ...] = ("open_microwave",)
    multitask: bool = False
    seeds: tuple[int, ...] = (0,)
    demos: int = 25
    episodes: int = 20
    val_episodes: int = 5
    steps: int = 20_000
    eval_every: int = 10_000
    liv_steps: int = 500
    head: str = "mlp"
    camera: str = "default"
    image_size: int = 128
    noise: float = 0.1
    mount_shift: float = DEFAULT_MOUNT_SHIFT
    bc_hidden: tuple[int, ...] = (256, 256)
    out: Path = Path("runs")
    data_dir: Path = Path("data/demos")
    cache_dir: Path = Path("cache")
    weights: str | None = None
    device: str = "cpu"
    video: bool = False
    eval_envs: int = 1
    horizon: int | None = None
    threads: int = 1

    def __post_init__(self) -> None:
        self.tasks = (self.tasks,) if isinstance(self.tasks, str) else tuple(self.tasks)
        self.seeds = tuple(int(s) for s in self.seeds)
        self.bc_hidden = tuple(int(w) for w in self.bc_hidden)
        self.out, self.data_dir, self.cache_dir = Path(self.out), Path(self.data_dir), Path(self.cache_dir)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able copy (paths as strings, tuples as lists)."""
        d = asdict(self)
        return {k: (str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


# ------------------------------------------------------------------------------------------------ validation
def resolve_tasks(tasks: Sequence[str]) -> list[str]:
    """Task slugs in order, ``all`` expanded; an unknown slug raises ``UnknownNameError`` listing the valid ones."""
    if list(tasks) == [ALL_TASKS]:
        return task_names()
    if not tasks:
        raise ValueError(f"no tasks given; valid tasks: {', '.join(task_names())} (or '{ALL_TASKS}')")
    return [get_task(t).slug for t in tasks]


def _resolve_encoder_name(name: str) -> str:
    key = name.strip().lower()
    if key in SPECIAL_ENCODERS:
        return key
    from rclip_policy.encoders import resolve_encoder  # noqa: PLC0415 - open_clip import, only when needed

    try:
        return resolve_encoder(key).name
    except UnknownNameError as err:
        raise UnknownNameError(f"{err}, or the baselines {', '.join(SPECIAL_ENCODERS)}") from None


def validate_config(cfg: KitchenRunConfig) -> tuple[str, list[str]]:
    """Check names and budgets before any work; returns (canonical encoder name, task slugs)."""
    tasks = resolve_tasks(cfg.tasks)
    encoder = _resolve_encoder_name(cfg.encoder)
    if cfg.head not in HEAD_KINDS:
        raise UnknownNameError(f"unknown head {cfg.head!r}; valid heads: {', '.join(HEAD_KINDS)}")
    if not cfg.seeds:
        raise ValueError("seeds must not be empty")
    for name in ("demos", "episodes", "steps", "eval_every", "image_size", "eval_envs", "threads"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"{name} must be >= 1, got {getattr(cfg, name)}")
    for name in ("val_episodes", "liv_steps"):
        if getattr(cfg, name) < 0:
            raise ValueError(f"{name} must be >= 0, got {getattr(cfg, name)}")
    if not cfg.mount_shift >= 0:
        raise ValueError(f"mount_shift must be >= 0 m, got {cfg.mount_shift}")
    if not cfg.bc_hidden or min(cfg.bc_hidden) < 1:
        raise ValueError(f"bc_hidden must be one or more layer widths >= 1, got {cfg.bc_hidden}")
    if len(set(tasks)) != len(tasks):
        raise ValueError(f"duplicate tasks in {tasks}")
    for name in ("out", "data_dir", "cache_dir"):
        path = getattr(cfg, name)
        if path.exists() and not path.is_dir():
            raise ValueError(f"{name} {path} is a file, not a folder; pass a folder (it is created if missing)")
    return encoder, tasks


# ----------------------------------------------------------------------------------------- identity of runs
def run_config(cfg: KitchenRunConfig, encoder: str, tasks: Sequence[str]) -> dict[str, Any]:
    """The JSON-able settings a record's results depend on: hashed into its run id, stored in its config.

    Paths, ``video`` and unused settings are left out, so e.g. the proprio floor or the expert ceiling rows
    are shared by sweeps that differ only in encoder settings.
    """
    d: dict[str, Any] = {"protocol": PROTOCOL_VERSION, "encoder": encoder, "episodes": cfg.episodes,
                         "horizon": cfg.horizon, "test_seed_offset": eval_seeds(1)[0]}
    if cfg.mount_shift != DEFAULT_MOUNT_SHIFT:  # the default keeps the run ids of earlier tables
        d["mount_shift"] = cfg.mount_shift
    if encoder == CEILING:
        return d | {"expert_noise": 0.0}
    bc = asdict(BCConfig(steps=cfg.steps, eval_every=cfg.eval_every, hidden=cfg.bc_hidden))
    d |= {"camera": cfg.camera, "image_size": cfg.image_size, "demos": cfg.demos, "noise": cfg.noise,
          "val_episodes": cfg.val_episodes, "val_seed_offset": val_seeds(1)[0], "multitask": cfg.multitask,
          "train_tasks": list(tasks) if cfg.multitask else None, "device": cfg.device, "eval_envs": cfg.eval_envs,
          "bc": {k: list(v) if isinstance(v, tuple) else v for k, v in bc.items() if k != "seed"}}
    if encoder != FLOOR:
        from rclip_policy.encoders import resolve_encoder  # noqa: PLC0415
        from rclip_policy.encoders.weights import weights_fingerprint  # noqa: PLC0415

        liv = asdict(LIVHeadConfig(kind=cfg.head, steps=cfg.liv_steps if cfg.head != "identity" else 0))
        spec = cfg.weights or resolve_encoder(encoder).weights
        # the shipped files' content, not just their name: a rebuilt encoder gets new run ids
        d |= {"weights": spec, "weights_fingerprint": weights_fingerprint(spec), "head": cfg.head,
              "liv_steps": liv["steps"], "liv": {k: v for k, v in liv.items() if k != "seed"}}
    return d


@dataclass(frozen=True)
class _Unit:
    """One training unit: a policy trained on ``tasks`` with ``seed``; ``run_ids[task]`` names its records."""

    tasks: tuple[str, ...]
    seed: int
    run_ids: dict[str, str] = field(hash=False)


def planned_runs(cfg: KitchenRunConfig) -> list[_Unit]:
    """The training units of ``cfg`` (validated), with the run id of every record they produce."""
    encoder, tasks = validate_config(cfg)
    chash = config_hash(run_config(cfg, encoder, tasks))
    groups = [tuple(tasks)] if cfg.multitask and encoder != CEILING else [(t,) for t in tasks]
    # Seed-major order: an interrupted multi-seed sweep has complete seeds for every task it reached.
    return [_Unit(g, seed, {t: run_id(encoder, t, seed, chash) for t in g}) for seed in cfg.seeds for g in groups]


# ------------------------------------------------------------------------------------------------- training
@dataclass
class TrainedPolicy:
    """A trained BC policy with its LIV head.

    Attributes:
        result: ``train_bc``'s result (best and final weights, curves).
        head: the LIV head (None for the proprio policy).
        liv_history: LIV-head loss history.
        timings: ``liv``, ``bc`` (optimisation only) and ``val_eval`` seconds.
    """

    result: BCResult
    head: LIVHead | None
    liv_history: list[dict[str, float]]
    timings: dict[str, float]


def _seed_everything(seed: int) -> None:
    # train_bc / train_liv_head seed themselves; this covers anything else that draws from the global RNGs.
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


@torch.no_grad()
def _bc_dataset(feats: Sequence[EpisodeFeatures], head: LIVHead | None, device: torch.device) -> BCDataset:
    """BC samples with the head applied exactly as at test time (``FeatureAgent``)."""
    rows = []
    for f in feats:
        if head is None:
            rows.append((None, None, f.proprio, f.actions))
            continue
        img = head.image(torch.as_tensor(f.image, device=device)).cpu().numpy()
        txt = head.text(torch.as_tensor(f.text, device=device)).cpu().numpy()
        rows.append((img, txt, f.proprio, f.actions))
    return BCDataset.from_episodes(rows)


def train_policy(feats: Sequence[EpisodeFeatures], cfg: KitchenRunConfig, seed: int, *, use_features: bool = True,
                 evaluate: Callable[[BCPolicy, LIVHead | None, int], float] | None = None) -> TrainedPolicy:
    """LIV head (when ``use_features``) + BC on cached features; ``evaluate(policy, head, step)`` -> success rate.

    Needs no simulator, so it is unit-testable on synthetic features.
    """
    _seed_everything(seed)
    device = torch.device(cfg.device)
    head, history, t0 = None, [], time.perf_counter()
    if use_features:
        head_cfg = LIVHeadConfig(kind=cfg.head, steps=cfg.liv_steps, seed=seed)
        head, history = train_liv_head([f.image for f in feats], [f.text for f in feats], head_cfg, device)
    t_liv = time.perf_counter() - t0
    dataset = _bc_dataset(feats, head, device)
    val_time = [0.0]

    def _evaluate(policy: BCPolicy, step: int) -> float:
        t = time.perf_counter()
        score = evaluate(policy, head, step)
        val_time[0] += time.perf_counter() - t
        return score

    t0 = time.perf_counter()
    bc_cfg = BCConfig(steps=cfg.steps, eval_every=cfg.eval_every, seed=seed, hidden=cfg.bc_hidden)
    result = train_bc(dataset, bc_cfg, device, _evaluate if evaluate is not None else None)
    t_bc = time.perf_counter() - t0 - val_time[0]
    return TrainedPolicy(result, head, history, {"liv": t_liv, "bc": t_bc, "val_eval": val_time[0]})


# -------------------------------------------------------------------------------------------------- session
class _Session:
    """State shared by the units of one ``run_kitchen`` call: envs, the encoder, demos and features."""

    def __init__(self, cfg: KitchenRunConfig, progress: bool) -> None:
        self.encoder_name, self.tasks = validate_config(cfg)
        self.cfg, self.progress = cfg, progress
        self.records_dir = cfg.out / "records"
        self.evaluator = KitchenEvaluator(cfg.image_size, cfg.camera, n_envs=cfg.eval_envs, horizon=cfg.horizon,
                                          randomization=ResetRandomization.with_mount_shift(cfg.mount_shift))
        self.commit, self.versions = git_commit(_REPO_ROOT), collect_versions()
        self.encoder: Any = None
        self.timings: dict[str, float] = {}
        self._feats: dict[str, list[EpisodeFeatures]] = {}
        self.task_timings: dict[str, dict[str, float]] = {}  # task -> demos / encode seconds
        self.cache_hits: dict[str, bool] = {}  # task -> were its features read from the cache
        self._expert: dict[str, list[bool]] = {}

    def close(self) -> None:
        self.evaluator.close()

    # -- inputs ----------------------------------------------------------------------------------------
    def build_encoder(self) -> None:
        """Build the frozen encoder (first, so missing weights fail before minutes of demo collection)."""
        if self.encoder_name in SPECIAL_ENCODERS or self.encoder is not None:
            return
        from rclip_policy.encoders import build_encoder  # noqa: PLC0415

        t0 = time.perf_counter()
        self.encoder = build_encoder(self.encoder_name, weights=self.cfg.weights, device=self.cfg.device, seed=0)
        self.timings["encoder_build"] = time.perf_counter() - t0

    def features(self, task: str) -> list[EpisodeFeatures]:
        """The task's demo features (demos collected if needed; raw proprio/actions for the proprio row)."""
        if task in self._feats:
            return self._feats[task]
        cfg = self.cfg
        t0 = time.perf_counter()
        demo_cfg = DemoConfig(task, episodes=cfg.demos, noise=cfg.noise, image_size=cfg.image_size, camera=cfg.camera,
                              mount_shift=cfg.mount_shift)
        ds_dir = collect_demos(demo_cfg, cfg.data_dir, progress=self.progress)
        t_demos, t0 = time.perf_counter() - t0, time.perf_counter()
        if self.encoder is None:  # proprio floor: no frames needed beyond proprio and actions
            feats = [EpisodeFeatures(e.task, e.instruction, e.seed, np.zeros((e.length + 1, 0), np.float32),
                                     np.zeros((1, 0), np.float32), e.proprio, e.actions) for e in load_demos(ds_dir)]
        else:
            res = cached_features(self.encoder, lambda: load_demos(ds_dir), cfg.cache_dir, dataset_identity(ds_dir),
                                  image_size=cfg.image_size, progress=self.progress, label=ds_dir.name)
            feats, self.cache_hits[task] = res.features, res.hit
        self.task_timings[task] = {"demos": t_demos, "encode": time.perf_counter() - t0}
        self._feats[task] = feats
        return feats

    # -- evaluation ------------------------------------------------------------------------------------
    def _agent(self, policy: BCPolicy, head: LIVHead | None) -> FeatureAgent:
        return FeatureAgent(policy, self.encoder, head, self.cfg.device)

    def validate(self, tasks: Sequence[str], policy: BCPolicy, head: LIVHead | None) -> float:
        """Mean validation success over ``tasks`` (checkpoint selection; never the test seeds)."""
        seeds = val_seeds(self.cfg.val_episodes)
        return float(np.mean([self.evaluator.evaluate(self._agent(policy, head), t, seeds).success_rate
                              for t in tasks]))

    def test(self, task: str, policy: BCPolicy, head: LIVHead | None, video: Path | None = None):
        seeds = eval_seeds(self.cfg.episodes)
        return self.evaluator.evaluate(self._agent(policy, head), task, seeds, video=video, progress=self.progress,
                                       desc=f"test {self.encoder_name} {task}")

    def expert_outcomes(self, task: str) -> tuple[list[bool], float]:
        """The expert's test outcomes on ``task`` (computed once: they do not depend on the seed)."""
        t0 = time.perf_counter()
        if task not in self._expert:
            res = self.evaluator.evaluate(ExpertAgent(noise=0.0), task, eval_seeds(self.cfg.episodes),
                                          progress=self.progress, desc=f"expert {task}")
            self._expert[task] = res.successes
        return self._expert[task], time.perf_counter() - t0

    # -- records ---------------------------------------------------------------------------------------
    def record(self, unit: _Unit, task: str, outcomes: list[bool], timings: dict[str, float],
               details: dict[str, Any], trained: TrainedPolicy | None) -> RunRecord:
        encoder = self.encoder_name
        config = run_config(self.cfg, encoder, self.tasks) | {"task": task, "seed": unit.seed, "details": details}
        res = trained.result if trained is not None else None
        rec = RunRecord(
            encoder=encoder, task=task, seed=unit.seed, config=config, commit=self.commit, versions=self.versions,
            outcomes=[bool(o) for o in outcomes], eval_curve=list(res.eval_curve) if res else [],
            timings={k: float(v) for k, v in timings.items()},
            best_success=res.best_success if res else float("nan"),
            final_success=res.final_success if res else float("nan"),
            which_checkpoint="best", run_id=unit.run_ids[task],
        )
        write_record(record_path(self.records_dir, rec.run_id), rec)
        return rec


# ------------------------------------------------------------------------------------------------ the units
def _run_expert_unit(s: _Session, unit: _Unit, todo: Sequence[str]) -> list[RunRecord]:
    out = []
    for task in todo:
        outcomes, secs = s.expert_outcomes(task)
        details = {"checkpoint": "scripted expert (noise 0)", "test_seeds": eval_seeds(s.cfg.episodes)}
        out.append(s.record(unit, task, outcomes, {"test_eval": secs, "total": secs}, details, None))
    return out


def _test_checkpoints(s: _Session, unit: _Unit, task: str, trained: TrainedPolicy) -> tuple[list[bool], dict]:
    """Test outcomes of the best checkpoint (returned) and the final one (in the details)."""
    res, cfg = trained.result, s.cfg
    video = cfg.out / "videos" / f"{unit.run_ids[task]}.mp4" if cfg.video else None
    best = s.test(task, res.load("best"), trained.head, video)
    # The best checkpoint IS the final one when the last evaluation won (or there was none): evaluate once.
    final = best if res.best_step == cfg.steps else s.test(task, res.load("final"), trained.head)
    details = {
        "checkpoint": "best", "best_step": res.best_step, "final_step": cfg.steps,
        "best_test_success": best.success_rate, "final_test_success": final.success_rate,
        "final_outcomes": [bool(o) for o in final.successes], "test_seeds": best.seeds,
        "episode_lengths": best.lengths, "final_episode_lengths": final.lengths,
        "loss_curve": [[int(a), float(b)] for a, b in res.loss_curve],
        "liv_final_loss": trained.liv_history[-1] if trained.liv_history else None,
        "video": str(best.video) if best.video else None,
    }
    return best.successes, details | {"test_seconds": best.seconds + (final.seconds if final is not best else 0.0)}


def _run_bc_unit(s: _Session, unit: _Unit, todo: Sequence[str], bar: tqdm | None) -> list[RunRecord]:
    """Train the unit's policy (on all its tasks) and test it on the ``todo`` tasks (those not recorded yet)."""
    t_start = time.perf_counter()
    feats = [f for t in unit.tasks for f in s.features(t)]
    evaluate = None
    if s.cfg.val_episodes > 0:
        def evaluate(policy: BCPolicy, head: LIVHead | None, step: int) -> float:
            score = s.validate(unit.tasks, policy, head)
            if bar is not None:
                bar.set_postfix_str(f"{'+'.join(unit.tasks)} s{unit.seed} step {step}: val {100 * score:.0f}%")
            return score
    trained = train_policy(feats, s.cfg, unit.seed, use_features=s.encoder is not None, evaluate=evaluate)
    shared = {k: sum(s.task_timings[t][k] for t in unit.tasks) for k in ("demos", "encode")}
    shared |= trained.timings | s.timings
    hits = {t: s.cache_hits.get(t) for t in unit.tasks}
    out = []
    for task in todo:
        outcomes, details = _test_checkpoints(s, unit, task, trained)
        timings = shared | {"test_eval": details.pop("test_seconds")}
        details |= {"feature_cache_hit": hits}
        out.append(s.record(unit, task, outcomes, timings | {"total": time.perf_counter() - t_start}, details, trained))
    return out


# ------------------------------------------------------------------------------------------------- entry point
def _existing(records_dir: Path, units: Sequence[_Unit]) -> dict[str, RunRecord]:
    """Finished records by run id (``is_done``: a corrupt record counts as not done and is redone)."""
    return {rid: read_record(record_path(records_dir, rid)) for u in units for rid in u.run_ids.values()
            if is_done(records_dir, rid)}


def run_kitchen(cfg: KitchenRunConfig, progress: bool = True) -> list[RunRecord]:
    """Run (or resume) the benchmark of ``cfg``; returns its records (finished earlier or now), in plan order.

    Raises ``UnknownNameError`` for unknown task / encoder / head names and ``MissingWeightsError`` for an
    encoder whose weights are not there, both before any demo is collected.
    """
    encoder, _ = validate_config(cfg)
    units = planned_runs(cfg)
    records_dir = cfg.out / "records"
    done = _existing(records_dir, units)
    pending = [u for u in units if any(rid not in done for rid in u.run_ids.values())]
    if pending:
        threads = torch.get_num_threads()
        torch.set_num_threads(cfg.threads)
        session = _Session(cfg, progress)
        bar = tqdm(pending, desc=f"runs {encoder}", unit="run", disable=not progress)
        try:
            session.build_encoder()
            for unit in bar:
                todo = [t for t in unit.tasks if unit.run_ids[t] not in done]
                new = (_run_expert_unit(session, unit, todo) if encoder == CEILING
                       else _run_bc_unit(session, unit, todo, bar))
                done |= {r.run_id: r for r in new}
        finally:  # Ctrl-C included: finished records are on disk already; only the envs need closing
            bar.close()
            session.close()
            torch.set_num_threads(threads)
    return [done[rid] for u in units for rid in u.run_ids.values()]


def print_summary(records: Sequence[RunRecord], *, echo: bool = True, n_resamples: int = 9999) -> str:
    """Markdown table (encoders x tasks) of ``mean ± std [95% CI] n=episodes`` in percent; printed when ``echo``.

    Mean and std are over seeds, the CI is a bootstrap over episodes within seeds (``eval.tables.summarize``).
    """
    if not records:
        return "no records\n"
    s = summarize(records, n_resamples=n_resamples)
    label = {CEILING: "expert (ceiling)", FLOOR: "proprio (floor)"}
    header = ["encoder", *s.tasks] + (["mean over tasks"] if len(s.tasks) > 1 else [])
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for e in s.encoders:
        cells = [format_cell(s.cells.get((e, t))) for t in s.tasks]
        if len(s.tasks) > 1:
            a = s.aggregates[e]
            cells.append(f"{100 * a.mean:.1f} [{100 * a.mean_ci[0]:.1f}, {100 * a.mean_ci[1]:.1f}]")
        lines.append("| " + " | ".join([label.get(e, e), *cells]) + " |")
    text = ("Success rate (%): mean ± std over seeds [95% bootstrap CI over episodes] n=episodes\n\n"
            + "\n".join(lines) + "\n")
    if echo:
        from rich.console import Console  # noqa: PLC0415
        from rich.markdown import Markdown  # noqa: PLC0415

        Console().print(Markdown(text))
    return text
