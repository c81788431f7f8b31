"""A run resolved once (``resolve_run`` -> ``ResolvedRun``: label, tasks, device, the encoder resolved, the nested
specs, settings, units) and its identity: the settings a record's results depend on (``run_config``, read from the
specs), hashed into its run id, and the training units with the run id of every record they produce
(``planned_runs``).

Run ids name stored records: a change here that alters ``run_config`` for an unchanged config orphans every
record (a sweep redoes them); ``tests/test_run_ids.py::test_run_id_of_a_fixed_config_is_pinned`` guards it.
Bump ``PROTOCOL_VERSION`` instead when results change on purpose. The settings are named field by field: the
run config's here, the BC and LIV-head configs' by their ``IDENTITY`` (``common.hashing.identity_fields``), so a
field added to any of them with a default keeps every run id (``tests/test_run_ids.py`` adds one and checks).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from rclip_policy.common.hashing import config_hash, identity_fields
from rclip_policy.common.rows import CEILING, FLOOR
from rclip_policy.common.seeds import EVAL_SEED_OFFSET, VAL_SEED_OFFSET
from rclip_policy.data.views import NO_AUGMENT
from rclip_policy.envs.scenes import DEFAULT_SCENE
from rclip_policy.envs.tasks import DEFAULT_MOUNT_SHIFT
from rclip_policy.eval.records import run_id
from rclip_policy.experts.versions import ORIGINAL_EXPERT, demo_expert
from rclip_policy.pipeline.config import KitchenRunConfig, check_config, resolve_device
from rclip_policy.pipeline.encoder_source import ResolvedEncoder, encoder_identity
from rclip_policy.pipeline.specs import RunSpecs, TrainingSpec

__all__ = ["PROTOCOL_VERSION", "run_config", "RunUnit", "ResolvedRun", "resolve_run", "planned_runs"]

# Bump when a change of the pipeline changes results for an unchanged config (invalidates old records).
PROTOCOL_VERSION = 1


def run_config(specs: RunSpecs, encoder: ResolvedEncoder, tasks: Sequence[str], multitask: bool) -> dict[str, Any]:
    """The JSON-able settings a record's results depend on: hashed into its run id, stored in its config.

    ``specs``: the run's nested specs (device resolved); ``encoder``: its encoder resolved (``resolve_run``
    passes both). Paths, ``video`` and unused settings are left out, so e.g. the proprio floor or the expert
    ceiling rows are shared by sweeps that differ only in encoder settings.
    """
    env, ev = specs.env, specs.evaluation
    d: dict[str, Any] = {"protocol": PROTOCOL_VERSION, "encoder": encoder.label, "episodes": ev.episodes,
                         "horizon": ev.horizon, "test_seed_offset": EVAL_SEED_OFFSET}
    if env.mount_shift != DEFAULT_MOUNT_SHIFT:  # the default keeps the run ids of earlier tables
        d["mount_shift"] = env.mount_shift
    if demo_expert(specs.demos.expert, tasks) != ORIGINAL_EXPERT:  # another expert's demos (or ceiling)
        d["expert"] = specs.demos.expert
    if encoder.label == CEILING:
        return d | {"expert_noise": 0.0}
    d |= {"camera": env.camera, "image_size": env.image_size, "demos": specs.demos.demos, "noise": specs.demos.noise,
          "val_episodes": ev.val_episodes, "val_seed_offset": VAL_SEED_OFFSET, "multitask": multitask,
          "train_tasks": list(tasks) if multitask else None, "device": specs.device, "eval_envs": ev.eval_envs,
          "bc": identity_fields(_bc_config(specs.training, encoder))}
    if encoder.label != FLOOR:
        d |= _encoder_settings(specs.training, encoder)
        if env.scene != DEFAULT_SCENE:  # other pixels (the same physics: the floor and ceiling rows keep theirs)
            d["scene"] = env.scene
    return d


def _bc_config(training: TrainingSpec, encoder: ResolvedEncoder) -> Any:
    """BC's config as hashed: the proprio floor has no features to add noise to or to scale as a block, so its
    row stays shared by sweeps that differ only in ``bc_noise`` or ``bc_norm``."""
    cfg = training.bc_config()
    return replace(cfg, input_noise=0.0, normalise="dim") if encoder.label == FLOOR else cfg


def _encoder_settings(training: TrainingSpec, source: ResolvedEncoder) -> dict[str, Any]:
    from rclip_policy.baselines.heads import LIVHeadConfig  # noqa: PLC0415 - torch

    head = training.head
    liv = identity_fields(LIVHeadConfig(kind=head, steps=training.liv_steps if head != "identity" else 0))
    out = encoder_identity(source) | {"head": head, "liv_steps": liv["steps"], "liv": liv}
    if training.augment.label != NO_AUGMENT:  # the default (none) keeps the run ids of earlier tables
        out["augment"] = training.augment.label
    if training.demo_shift.active:  # likewise
        out["demo_shift"] = training.demo_shift.label
    return out


@dataclass(frozen=True)
class RunUnit:
    """One training unit: a policy trained on ``tasks`` with ``seed``; ``run_ids[task]`` names its records."""

    tasks: tuple[str, ...]
    seed: int
    run_ids: dict[str, str] = field(hash=False)


@dataclass(frozen=True)
class ResolvedRun:
    """A ``KitchenRunConfig`` resolved and validated once, at the top of a command; everything below reads it.

    Attributes:
        encoder: the encoder's label (records, tables, run ids): ``source.label``.
        tasks: the task slugs (``all`` expanded).
        multitask: whether the tasks train one policy (``KitchenRunConfig.multitask``).
        settings: per task, what its run ids hash (``run_config`` of the unit that trains it).
        units: the training units with the run id of every record they produce, in run order.
        source: the encoder names resolved once (``encoder_source.ResolvedEncoder``, on the resolved device): the
            label, the run id's encoder part and the build all read it.
        specs: the nested specs (``pipeline.specs``: env, demos, training, evaluation, folders, device resolved
            (``auto`` -> ``cuda`` / ``cpu``), threads) the stages below read, each the part it needs; a saved
            policy's settings are written from them too (``saved.rebuild_settings``).
    """

    encoder: str
    tasks: tuple[str, ...]
    multitask: bool
    settings: dict[str, dict[str, Any]] = field(hash=False)
    units: tuple[RunUnit, ...]
    source: ResolvedEncoder = field(hash=False)
    specs: RunSpecs = field(hash=False)

    @property
    def records_dir(self) -> Path:
        return self.specs.folders.records

    def unit(self, unit: RunUnit) -> ResolvedRun:
        """This run narrowed to one of its training units, with absolute folders: a sweep's Ray task
        (``pipeline.sweep``), run by ``run_kitchen`` as it is. A unit's settings and run ids are the run's: they
        depend on its own tasks only (the expert ceiling's tasks are one unit each)."""
        specs = replace(self.specs, folders=self.specs.folders.absolute())
        multitask = self.multitask and len(self.units) == 1  # the expert's tasks of a multi-task point: one each
        settings = {t: self.settings[t] for t in unit.tasks}
        return replace(self, tasks=unit.tasks, multitask=multitask, settings=settings, units=(unit,), specs=specs)

    def with_eval_workers(self, workers: int) -> ResolvedRun:
        """This run with ``workers`` evaluation processes where it asked for one per core (``eval_workers`` 0);
        not part of a run id."""
        if self.specs.evaluation.eval_workers:
            return self
        return replace(self, specs=replace(self.specs, evaluation=replace(self.specs.evaluation,
                                                                          eval_workers=workers)))

    def run_ids(self) -> list[str]:
        """Every record's run id, in run order."""
        return [rid for u in self.units for rid in u.run_ids.values()]


def resolve_run(cfg: KitchenRunConfig | ResolvedRun) -> ResolvedRun:
    """Check ``cfg`` (``check_config``: bad names and budgets raise before any work; the encoder names are
    resolved here, once), resolve its device and plan its units; a ``ResolvedRun`` is returned as it is. ``cfg``
    itself is left unchanged."""
    if isinstance(cfg, ResolvedRun):
        return cfg
    source, tasks = check_config(cfg)
    cfg = replace(cfg, device=resolve_device(cfg.device))  # the run id holds the device used
    specs = cfg.specs()
    source = replace(source, choice=specs.encoder)  # the same names, built on the device used
    encoder = source.label
    groups = [tuple(tasks)] if cfg.multitask and encoder != CEILING else [(t,) for t in tasks]
    settings = {t: s for g in groups for s in [run_config(specs, source, g, cfg.multitask)] for t in g}
    # Seed-major order: an interrupted multi-seed sweep has complete seeds for every task it reached.
    units = tuple(RunUnit(g, seed, {t: run_id(encoder, t, seed, config_hash(settings[t])) for t in g})
                  for seed in cfg.seeds for g in groups)
    return ResolvedRun(encoder, tuple(tasks), cfg.multitask, settings, units, source, specs)


def planned_runs(cfg: KitchenRunConfig | ResolvedRun) -> list[RunUnit]:
    """The training units of ``cfg`` (validated), with the run id of every record they produce."""
    return list(resolve_run(cfg).units)
