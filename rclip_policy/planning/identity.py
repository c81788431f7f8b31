"""A planning row resolved once (``resolve_plans`` / ``resolve_plan`` -> ``ResolvedPlan``: the nested specs, the
task slugs and planner seeds, the row's encoder resolved, its table row, and the settings and run id of every
record it produces), as ``pipeline.identity.resolve_run`` resolves a kitchen run; ``planning.run`` (the loop) and
``planning.parallel`` (Ray units) only read it.

Run ids: ``run_id(row, task, seed, config_hash(plan_settings(specs, task, encoder)))``; the settings are named
field by field (the MPPI and LIV-head configs' by their ``IDENTITY``), so a field added with a default keeps every
run id. ``tests/test_run_ids.py`` checks that the committed planning table's configs plan its run ids again.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from rclip_policy.common.hashing import config_hash, identity_fields
from rclip_policy.common.seeds import EVAL_SEED_OFFSET
from rclip_policy.eval.records import run_id
from rclip_policy.experts.versions import ORIGINAL_EXPERT
from rclip_policy.pipeline.encoder_source import ResolvedEncoder, encoder_identity, resolve_encoder_choice
from rclip_policy.planning.config import PlanConfig, check_plan_config, row_label
from rclip_policy.planning.specs import EpisodeSpec, PlanSpecs
from rclip_policy.planning.warmstart import CANONICAL_SEED, WARM_STARTS

__all__ = ["PLAN_PROTOCOL", "ResolvedPlan", "resolve_plans", "resolve_plan", "plan_encoder", "plan_settings",
           "planned_ids"]

PLAN_PROTOCOL = 1  # bump when planning results change for an unchanged config


def plan_encoder(specs: PlanSpecs) -> ResolvedEncoder | None:
    """The row's encoder names resolved (validated: an unknown name lists the valid ones; the BC baselines are no
    encoders here); None for ``reward`` oracle / none, which use none."""
    if specs.reward.reward != "liv":
        return None
    return resolve_encoder_choice(specs.encoder, baselines=False)


def _warm_start_settings(episodes: EpisodeSpec) -> dict[str, Any]:
    d: dict[str, Any] = {"enabled": episodes.warm_start, "source": "scripted expert, first phase, then hold",
                         "canonical_seed": CANONICAL_SEED}
    kind = episodes.warm_start_kind
    if kind != "approach":  # the default's settings (and run ids) predate the kinds
        d |= {"kind": kind, "source": f"scripted expert, first {WARM_STARTS[kind]} phases, then hold"}
    return d


def plan_settings(specs: PlanSpecs, task: str, encoder: ResolvedEncoder | None) -> dict[str, Any]:
    """The JSON-able settings a planning record depends on (hashed into its run id, stored in its config);
    ``encoder``: the row's encoder resolved (``plan_encoder``; None for oracle / none)."""
    reward, ep = specs.reward, specs.episodes
    d: dict[str, Any] = {"protocol": f"plan-{PLAN_PROTOCOL}", "reward": reward.reward, "task": task,
                         "episodes": ep.episodes, "episode_length": ep.length, "test_seed_offset": EVAL_SEED_OFFSET,
                         "mount_shift": specs.env.mount_shift, "warm_start": _warm_start_settings(ep)}
    if reward.reward == "none":
        return d
    d["mppi"] = identity_fields(specs.mppi)
    d["gamma"] = reward.gamma
    if reward.reward == "oracle":
        return d
    d |= {"encoder": encoder.label, "head": reward.head, "camera": specs.env.camera,
          "image_size": specs.env.image_size, "device": specs.device} | encoder_identity(encoder)
    if reward.head == "liv":
        from rclip_policy.planning.heads import head_config  # noqa: PLC0415 - torch

        d |= {"demos": specs.demos.demos, "noise": specs.demos.noise,
              "liv": identity_fields(head_config(reward.liv_steps, 0))}
        if specs.demos.expert != ORIGINAL_EXPERT:  # the committed planning records' demos are v1's
            d["expert"] = specs.demos.expert
    return d


@dataclass(frozen=True)
class ResolvedPlan:
    """A ``PlanConfig`` resolved and validated once, at the top of ``rclip-bench plan``; everything below reads it.

    Attributes:
        specs: the nested specs (``planning.specs``: encoder, env, demos, folders, episodes, reward, MPPI).
        tasks: the task slugs.
        seeds: the planner seeds.
        row: the table row of its records (their ``encoder`` field), e.g. ``robotic (pre-trained)``.
        source: the row's encoder names resolved once (None for oracle / none): the row, the run ids' encoder part
            and the build read it.
        settings: per task, what its run ids hash (``plan_settings``; the records store it).
        ids: (task, seed) -> run id of every record it produces, in plan order (tasks, then seeds).
    """

    specs: PlanSpecs
    tasks: tuple[str, ...]
    seeds: tuple[int, ...]
    row: str
    source: ResolvedEncoder | None = field(hash=False)
    settings: dict[str, dict[str, Any]] = field(hash=False)
    ids: dict[tuple[str, int], str] = field(hash=False)

    @property
    def records_dir(self) -> Path:
        return self.specs.folders.records

    def unit(self, task: str, seed: int) -> ResolvedPlan:
        """This row narrowed to one (task, planner seed) with absolute folders (a Ray unit, ``planning.parallel``):
        its settings and run id are the row's, which depend on neither the other tasks nor the other seeds."""
        return replace(self, specs=replace(self.specs, folders=self.specs.folders.absolute()), tasks=(task,),
                       seeds=(seed,), settings={task: self.settings[task]}, ids={(task, seed): self.ids[task, seed]})


def _resolved(specs: PlanSpecs, tasks: Sequence[str], seeds: Sequence[int], source: ResolvedEncoder | None
              ) -> ResolvedPlan:
    row = row_label(specs.reward, source.label if source is not None else "")
    settings = {t: plan_settings(specs, t, source) for t in tasks}
    ids = {(t, s): run_id(row, t, s, config_hash(settings[t])) for t in tasks for s in seeds}
    return ResolvedPlan(specs, tuple(tasks), tuple(seeds), row, source, settings, ids)


def resolve_plans(cfgs: Sequence[PlanConfig | ResolvedPlan]) -> list[ResolvedPlan]:
    """Check and resolve each row once (a ``ResolvedPlan`` is taken as it is): first every row's values and
    encoder names (``check_plan_config``, ``plan_encoder``: no torch, no open_clip, so a typo in the last row is
    refused in about a second), then each row's settings and run ids (the weight files' fingerprints).

    Raises ``UnknownNameError`` (task, encoder, head, reward, warm start) or ``ValueError`` (bad budget)."""
    checked: list[ResolvedPlan | tuple[PlanSpecs, list[str], tuple[int, ...], ResolvedEncoder | None]] = []
    for cfg in cfgs:
        if isinstance(cfg, ResolvedPlan):
            checked.append(cfg)
        else:
            tasks = check_plan_config(cfg)
            specs = cfg.specs()
            checked.append((specs, tasks, cfg.seeds, plan_encoder(specs)))
    return [c if isinstance(c, ResolvedPlan) else _resolved(*c) for c in checked]


def resolve_plan(cfg: PlanConfig | ResolvedPlan) -> ResolvedPlan:
    """One row checked and resolved (``resolve_plans``); a ``ResolvedPlan`` is returned as it is."""
    return resolve_plans([cfg])[0]


def planned_ids(cfg: PlanConfig | ResolvedPlan) -> dict[tuple[str, int], str]:
    """(task, seed) -> run id of every record ``cfg`` produces (resolved first)."""
    return resolve_plan(cfg).ids
