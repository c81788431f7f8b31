"""``plan_kitchen``: planned test episodes of one row on some tasks and seeds, written as ``RunRecord``s.

Same record format, resume (a run id whose record exists is skipped) and atomic writes as ``run_kitchen``: the
same loop (``pipeline.pending.run_pending``), so ``rclip-bench table RUNS`` builds the planning table: one row per (encoder, head)
(``robotic (pre-trained)``, ``robotic (LIV fine-tuned)``), plus ``oracle`` (ceiling) and ``warm-start`` (floor).
Run ids: ``run_id(row, task, seed, config_hash(plan_settings(...)))``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from rclip_policy.common.hashing import config_hash, identity_fields
from rclip_policy.common.seeds import EVAL_SEED_OFFSET, eval_seeds
from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.eval.records import RunRecord, record_path, run_id
from rclip_policy.pipeline.encoder_source import ResolvedEncoder, encoder_identity, resolve_encoder_choice
from rclip_policy.pipeline.pending import run_pending
from rclip_policy.planning.config import PlanConfig, check_plan_config, row_label
from rclip_policy.planning.episode import EpisodeOutcome, Timer, plan_episode
from rclip_policy.planning.mppi import MPPIParams
from rclip_policy.planning.warmstart import CANONICAL_SEED, WARM_STARTS, prior_sequence

__all__ = ["PLAN_PROTOCOL", "plan_encoder", "plan_settings", "planned_ids", "plan_row", "plan_kitchen", "mppi_params"]

PLAN_PROTOCOL = 1  # bump when planning results change for an unchanged config


def plan_encoder(cfg: PlanConfig) -> ResolvedEncoder | None:
    """The row's encoder resolved once (validated: an unknown name lists the valid ones; the BC baselines are no
    encoders here); None for ``reward`` oracle / none, which use none."""
    if cfg.reward != "liv":
        return None
    return resolve_encoder_choice(cfg.encoder_choice(), baselines=False)


def mppi_params(cfg: PlanConfig) -> MPPIParams:
    return MPPIParams(cfg.samples, cfg.horizon, cfg.iterations, cfg.temperature, cfg.noise_std, cfg.smoothing)


def _warm_start_settings(cfg: PlanConfig) -> dict[str, Any]:
    d: dict[str, Any] = {"enabled": cfg.warm_start, "source": "scripted expert, first phase, then hold",
                         "canonical_seed": CANONICAL_SEED}
    if cfg.warm_start_kind != "approach":  # the default's settings (and run ids) predate the kinds
        d |= {"kind": cfg.warm_start_kind, "source": f"scripted expert, first {WARM_STARTS[cfg.warm_start_kind]} "
                                                     "phases, then hold"}
    return d


def plan_settings(cfg: PlanConfig, task: str, encoder: ResolvedEncoder | None = None) -> dict[str, Any]:
    """The JSON-able settings a planning record depends on (hashed into its run id, stored in its config);
    ``encoder``: the row's encoder resolved (``plan_encoder``; None: resolved here)."""
    d: dict[str, Any] = {"protocol": f"plan-{PLAN_PROTOCOL}", "reward": cfg.reward, "task": task,
                         "episodes": cfg.episodes, "episode_length": cfg.episode_length,
                         "test_seed_offset": EVAL_SEED_OFFSET, "mount_shift": cfg.mount_shift,
                         "warm_start": _warm_start_settings(cfg)}
    if cfg.reward == "none":
        return d
    d["mppi"] = identity_fields(mppi_params(cfg))
    d["gamma"] = cfg.gamma
    if cfg.reward == "oracle":
        return d
    source = encoder or plan_encoder(cfg)
    d |= {"encoder": source.label, "head": cfg.head, "camera": cfg.camera, "image_size": cfg.image_size,
          "device": cfg.device} | encoder_identity(source)
    if cfg.head == "liv":
        from rclip_policy.planning.heads import head_config  # noqa: PLC0415

        d |= {"demos": cfg.demos, "noise": cfg.noise, "liv": identity_fields(head_config(cfg.liv_steps, 0))}
        if cfg.expert != "v1":  # the committed planning records' demos are v1's
            d["expert"] = cfg.expert
    return d


def plan_row(cfg: PlanConfig, encoder: ResolvedEncoder | None = None) -> str:
    """The row ``cfg``'s records belong to (their ``encoder`` field), e.g. ``robotic (pre-trained)``;
    ``encoder`` as in ``plan_settings``."""
    if cfg.reward != "liv":
        return row_label(cfg, "")
    return row_label(cfg, (encoder or plan_encoder(cfg)).label)


def planned_ids(cfg: PlanConfig, encoder: ResolvedEncoder | None = None) -> dict[tuple[str, int], str]:
    """(task, seed) -> run id of every record ``cfg`` produces (validated first; ``encoder`` as in
    ``plan_settings``: resolved here when not given)."""
    tasks = check_plan_config(cfg)
    encoder = encoder or plan_encoder(cfg)
    label = plan_row(cfg, encoder)
    return {(t, s): run_id(label, t, s, config_hash(plan_settings(cfg, t, encoder))) for t in tasks
            for s in cfg.seeds}


def _build_encoder(source: ResolvedEncoder) -> Any:
    """The row's encoder, built from its resolved names and probed; refused unless its text lives in its image
    space."""
    from rclip_policy.pipeline.encoder_source import build_run_encoder, check_local_weights  # noqa: PLC0415
    from rclip_policy.planning.rewards import check_reward_encoder  # noqa: PLC0415

    check_local_weights(source)
    encoder = build_run_encoder(source)
    check_reward_encoder(encoder)
    return encoder


def _scorer(cfg: PlanConfig, encoder: Any, task: str, seed: int, progress: bool) -> Any:
    from rclip_policy.planning.rewards import LIVScorer, OracleScorer  # noqa: PLC0415

    if cfg.reward == "none":
        return None
    if cfg.reward == "oracle":
        return OracleScorer(cfg.gamma)
    head = None
    if cfg.head == "liv":
        from rclip_policy.planning.heads import train_task_head  # noqa: PLC0415

        head = train_task_head(encoder, task, seed, demos=cfg.demo_spec(), folders=cfg.folders(),
                               liv_steps=cfg.liv_steps, device=cfg.device, progress=progress)
    return LIVScorer(encoder, head, cfg.device, cfg.gamma)


def _env(cfg: PlanConfig, task: str, encoder: Any) -> KitchenPixelEnv:
    from rclip_policy.encoders.contract import declared  # noqa: PLC0415

    frames, env = cfg.reward == "liv", cfg.env_spec()
    return KitchenPixelEnv(task, image_size=env.image_size, camera=env.camera, horizon=cfg.episode_length,
                           randomization=env.randomization(), render_observations=frames,
                           render_mask=frames and declared(encoder).needs_mask)


def _record(cfg: PlanConfig, source: ResolvedEncoder | None, task: str, seed: int, rid: str,
            outcomes: list[EpisodeOutcome], timer: Timer, seeds: list[int]) -> RunRecord:
    total = sum(o.seconds for o in outcomes)
    details = {"test_seeds": seeds, "episode_lengths": [o.length for o in outcomes],
               "final_distances": [o.distance for o in outcomes], "episode_seconds": [o.seconds for o in outcomes],
               "part_seconds": dict(timer.seconds), "part_counts": dict(timer.counts)}
    config = plan_settings(cfg, task, source) | {"seed": seed, "details": details}
    # commit and versions: stamped by the loop (pipeline.pending.run_pending) when it writes the record
    return RunRecord(encoder=plan_row(cfg, source), task=task, seed=seed, config=config, commit="", versions={},
                     outcomes=[o.success for o in outcomes], timings={"plan_episodes": total, "total": total},
                     run_id=rid)


def _run_one(cfg: PlanConfig, env: KitchenPixelEnv, scorer: Any, task: str, seed: int, progress: bool
             ) -> tuple[list[EpisodeOutcome], Timer, list[int]]:
    prior = prior_sequence(task, cfg.episode_length, cfg.warm_start, cfg.image_size, cfg.camera,
                           cfg.warm_start_kind)
    seeds, timer, outcomes = eval_seeds(cfg.episodes), Timer(), []
    for s in tqdm(seeds, desc=f"plan {task} s{seed}", unit="episode", disable=not progress, leave=False):
        rng = np.random.default_rng([seed, s])  # one stream per (planner seed, test episode): resumable, parallel
        outcomes.append(plan_episode(env, s, cfg.episode_length, prior, scorer, mppi_params(cfg), rng, timer))
    return outcomes, timer, seeds


class _Rows:
    """What the loop needs of a planning row: each (task, seed)'s record file and the work that makes it; one env
    at a time (the units come task by task)."""

    def __init__(self, cfg: PlanConfig, source: ResolvedEncoder | None, ids: dict[tuple[str, int], str],
                 progress: bool) -> None:
        self.cfg, self.source, self.ids, self.progress = cfg, source, ids, progress
        self.encoder: Any = None
        self.env: tuple[str, KitchenPixelEnv] | None = None

    def files(self, key: tuple[str, int]) -> list[Path]:
        return [record_path(self.cfg.folders().records, self.ids[key])]

    def start(self) -> None:
        self.encoder = _build_encoder(self.source) if self.source is not None else None

    def close(self) -> None:
        if self.env is not None:
            self.env[1].close()
            self.env = None

    def work(self, key: tuple[str, int], todo: list[Path], status: Any) -> Iterator[tuple[Path, RunRecord]]:
        task, seed = key
        if self.env is None or self.env[0] != task:
            self.close()
            self.env = (task, _env(self.cfg, task, self.encoder))
        scorer = _scorer(self.cfg, self.encoder, task, seed, self.progress)
        outcomes, timer, seeds = _run_one(self.cfg, self.env[1], scorer, task, seed, self.progress)
        yield todo[0], _record(self.cfg, self.source, task, seed, self.ids[key], outcomes, timer, seeds)


def plan_kitchen(cfg: PlanConfig, progress: bool = True) -> list[RunRecord]:
    """Run (or resume) ``cfg``'s planned episodes; returns its records (finished earlier or now) in plan order.

    Raises ``UnknownNameError`` (task / encoder), ``ValueError`` (bad budget, an encoder without image-space text)
    and weight errors before any episode is planned. The rows go through the one loop
    (``pipeline.pending.run_pending``: finished records skipped, threads, provenance, records written)."""
    source = plan_encoder(cfg)  # once: the row's label, its run ids' encoder part and the build read it
    ids = planned_ids(cfg, source)
    rows = _Rows(cfg, source, ids, progress)
    done = run_pending(list(ids), rows.files, rows.work, threads=cfg.threads, start=rows.start, close=rows.close)
    return [done[rows.files(k)[0]] for k in ids]
