"""``plan_kitchen``: planned test episodes of one row on some tasks and seeds, written as ``RunRecord``s.

The row is resolved once (``planning.identity.resolve_plan`` -> ``ResolvedPlan``: specs, encoder, row, settings,
run ids); the functions below only read it. Same record format, resume (a run id whose record exists is skipped)
and atomic writes as ``run_kitchen``: the same loop (``pipeline.pending.run_pending``), so ``rclip-bench table
RUNS`` builds the planning table: one row per (encoder, head) (``robotic (pre-trained)``, ``robotic (LIV
fine-tuned)``), plus ``oracle`` (ceiling) and ``warm-start`` (floor).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from rclip_policy.common.seeds import eval_seeds
from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.eval.records import RunRecord, record_path
from rclip_policy.pipeline.encoder_source import ResolvedEncoder
from rclip_policy.pipeline.pending import run_pending
from rclip_policy.planning.config import PlanConfig
from rclip_policy.planning.episode import EpisodeOutcome, Timer, plan_episode
from rclip_policy.planning.identity import ResolvedPlan, resolve_plan
from rclip_policy.planning.warmstart import prior_sequence

__all__ = ["plan_kitchen"]


def _build_encoder(source: ResolvedEncoder) -> Any:
    """The row's encoder, built from its resolved names and probed; refused unless its text lives in its image
    space."""
    from rclip_policy.pipeline.encoder_source import build_run_encoder, check_local_weights  # noqa: PLC0415
    from rclip_policy.planning.rewards import check_reward_encoder  # noqa: PLC0415

    check_local_weights(source)
    encoder = build_run_encoder(source)
    check_reward_encoder(encoder)
    return encoder


def _scorer(plan: ResolvedPlan, encoder: Any, task: str, seed: int, progress: bool) -> Any:
    from rclip_policy.planning.rewards import LIVScorer, OracleScorer  # noqa: PLC0415

    specs, reward = plan.specs, plan.specs.reward
    if reward.reward == "none":
        return None
    if reward.reward == "oracle":
        return OracleScorer(reward.gamma)
    head = None
    if reward.head == "liv":
        from rclip_policy.planning.heads import train_task_head  # noqa: PLC0415

        head = train_task_head(encoder, task, seed, demos=specs.demos, folders=specs.folders,
                               liv_steps=reward.liv_steps, device=specs.device, progress=progress)
    return LIVScorer(encoder, head, specs.device, reward.gamma)


def _env(plan: ResolvedPlan, task: str, encoder: Any) -> KitchenPixelEnv:
    from rclip_policy.encoders.contract import declared  # noqa: PLC0415

    frames, env = plan.specs.reward.reward == "liv", plan.specs.env
    return KitchenPixelEnv(task, image_size=env.image_size, camera=env.camera, horizon=plan.specs.episodes.length,
                           randomization=env.randomization(), render_observations=frames,
                           render_mask=frames and declared(encoder).needs_mask)


def _record(plan: ResolvedPlan, task: str, seed: int, outcomes: list[EpisodeOutcome], timer: Timer,
            seeds: list[int]) -> RunRecord:
    total = sum(o.seconds for o in outcomes)
    details = {"test_seeds": seeds, "episode_lengths": [o.length for o in outcomes],
               "final_distances": [o.distance for o in outcomes], "episode_seconds": [o.seconds for o in outcomes],
               "part_seconds": dict(timer.seconds), "part_counts": dict(timer.counts)}
    config = plan.settings[task] | {"seed": seed, "details": details}
    # commit and versions: stamped by the loop (pipeline.pending.run_pending) when it writes the record
    return RunRecord(encoder=plan.row, task=task, seed=seed, config=config, commit="", versions={},
                     outcomes=[o.success for o in outcomes], timings={"plan_episodes": total, "total": total},
                     run_id=plan.ids[task, seed])


def _run_one(plan: ResolvedPlan, env: KitchenPixelEnv, scorer: Any, task: str, seed: int, progress: bool
             ) -> tuple[list[EpisodeOutcome], Timer, list[int]]:
    ep, view = plan.specs.episodes, plan.specs.env
    prior = prior_sequence(task, ep.length, ep.warm_start, view.image_size, view.camera, ep.warm_start_kind)
    seeds, timer, outcomes = eval_seeds(ep.episodes), Timer(), []
    for s in tqdm(seeds, desc=f"plan {task} s{seed}", unit="episode", disable=not progress, leave=False):
        rng = np.random.default_rng([seed, s])  # one stream per (planner seed, test episode): resumable, parallel
        outcomes.append(plan_episode(env, s, ep.length, prior, scorer, plan.specs.mppi, rng, timer))
    return outcomes, timer, seeds


class _Rows:
    """What the loop needs of a planning row: each (task, seed)'s record file and the work that makes it; one env
    at a time (the units come task by task)."""

    def __init__(self, plan: ResolvedPlan, progress: bool) -> None:
        self.plan, self.progress = plan, progress
        self.encoder: Any = None
        self.env: tuple[str, KitchenPixelEnv] | None = None

    def files(self, key: tuple[str, int]) -> list[Path]:
        return [record_path(self.plan.records_dir, self.plan.ids[key])]

    def start(self) -> None:
        source = self.plan.source
        self.encoder = _build_encoder(source) if source is not None else None

    def close(self) -> None:
        if self.env is not None:
            self.env[1].close()
            self.env = None

    def work(self, key: tuple[str, int], todo: list[Path], status: Any) -> Iterator[tuple[Path, RunRecord]]:
        task, seed = key
        if self.env is None or self.env[0] != task:
            self.close()
            self.env = (task, _env(self.plan, task, self.encoder))
        scorer = _scorer(self.plan, self.encoder, task, seed, self.progress)
        outcomes, timer, seeds = _run_one(self.plan, self.env[1], scorer, task, seed, self.progress)
        yield todo[0], _record(self.plan, task, seed, outcomes, timer, seeds)


def plan_kitchen(cfg: PlanConfig | ResolvedPlan, progress: bool = True) -> list[RunRecord]:
    """Run (or resume) the planned episodes of ``cfg`` (resolved here unless it is a ``ResolvedPlan`` already);
    returns its records (finished earlier or now) in plan order.

    Raises ``UnknownNameError`` (task / encoder), ``ValueError`` (bad budget, an encoder without image-space text)
    and weight errors before any episode is planned. The rows go through the one loop
    (``pipeline.pending.run_pending``: finished records skipped, threads, provenance, records written)."""
    plan = resolve_plan(cfg)  # once: the row, its run ids' encoder part and the build read it
    rows = _Rows(plan, progress)
    done = run_pending(list(plan.ids), rows.files, rows.work, threads=plan.specs.threads, start=rows.start,
                       close=rows.close)
    return [done[rows.files(k)[0]] for k in plan.ids]
