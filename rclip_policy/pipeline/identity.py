"""A run resolved once (``resolve_run`` -> ``ResolvedRun``: label, tasks, device, settings, units) and its identity:
the settings a record's results depend on (``run_config``), hashed into its run id, and the training units with
the run id of every record they produce (``planned_runs``).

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
from rclip_policy.envs.tasks import DEFAULT_MOUNT_SHIFT
from rclip_policy.eval.records import run_id
from rclip_policy.pipeline.config import KitchenRunConfig, check_config, resolve_device
from rclip_policy.pipeline.encoder_source import ResolvedEncoder, encoder_identity, resolve_encoder_choice

__all__ = ["PROTOCOL_VERSION", "run_config", "RunUnit", "ResolvedRun", "resolve_run", "planned_runs"]

# Bump when a change of the pipeline changes results for an unchanged config (invalidates old records).
PROTOCOL_VERSION = 1


def run_config(cfg: KitchenRunConfig, encoder: str | ResolvedEncoder, tasks: Sequence[str]) -> dict[str, Any]:
    """The JSON-able settings a record's results depend on: hashed into its run id, stored in its config.

    ``encoder``: the run's encoder resolved (``resolve_run`` passes it; a label resolves ``cfg``'s choice again).
    Paths, ``video`` and unused settings are left out, so e.g. the proprio floor or the expert ceiling rows
    are shared by sweeps that differ only in encoder settings.
    """
    source = encoder if isinstance(encoder, ResolvedEncoder) else resolve_encoder_choice(cfg.encoder_choice())
    encoder = source.label
    d: dict[str, Any] = {"protocol": PROTOCOL_VERSION, "encoder": encoder, "episodes": cfg.episodes,
                         "horizon": cfg.horizon, "test_seed_offset": EVAL_SEED_OFFSET}
    if cfg.mount_shift != DEFAULT_MOUNT_SHIFT:  # the default keeps the run ids of earlier tables
        d["mount_shift"] = cfg.mount_shift
    if encoder == CEILING:
        return d | {"expert_noise": 0.0}
    from rclip_policy.baselines.bc import BCConfig  # noqa: PLC0415 - torch, after the cheap checks of the CLI

    bc = identity_fields(BCConfig(steps=cfg.steps, eval_every=cfg.eval_every, hidden=cfg.bc_hidden))
    d |= {"camera": cfg.camera, "image_size": cfg.image_size, "demos": cfg.demos, "noise": cfg.noise,
          "val_episodes": cfg.val_episodes, "val_seed_offset": VAL_SEED_OFFSET, "multitask": cfg.multitask,
          "train_tasks": list(tasks) if cfg.multitask else None, "device": cfg.device, "eval_envs": cfg.eval_envs,
          "bc": bc}
    if encoder != FLOOR:
        d |= _encoder_settings(cfg, source)
    return d


def _encoder_settings(cfg: KitchenRunConfig, source: ResolvedEncoder) -> dict[str, Any]:
    from rclip_policy.baselines.heads import LIVHeadConfig  # noqa: PLC0415 - torch

    liv = identity_fields(LIVHeadConfig(kind=cfg.head, steps=cfg.liv_steps if cfg.head != "identity" else 0))
    return encoder_identity(source) | {"head": cfg.head, "liv_steps": liv["steps"], "liv": liv}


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
        cfg: a copy of the config with the device resolved (``auto`` -> ``cuda`` / ``cpu``); never changed later.
        encoder: the encoder's label (records, tables, run ids): ``source.label``.
        tasks: the task slugs (``all`` expanded).
        settings: what the run ids hash (``run_config``).
        units: the training units with the run id of every record they produce, in run order.
        source: the encoder names resolved once (``encoder_source.ResolvedEncoder``, on the resolved device): the
            label, the run id's encoder part and the build all read it.
    """

    cfg: KitchenRunConfig
    encoder: str
    tasks: tuple[str, ...]
    settings: dict[str, Any] = field(hash=False)
    units: tuple[RunUnit, ...]
    source: ResolvedEncoder = field(hash=False)

    @property
    def records_dir(self) -> Path:
        return self.cfg.out / "records"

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
    source = replace(source, choice=cfg.encoder_choice())  # the same names, built on the device used
    encoder = source.label
    settings = run_config(cfg, source, tasks)
    chash = config_hash(settings)
    groups = [tuple(tasks)] if cfg.multitask and encoder != CEILING else [(t,) for t in tasks]
    # Seed-major order: an interrupted multi-seed sweep has complete seeds for every task it reached.
    units = tuple(RunUnit(g, seed, {t: run_id(encoder, t, seed, chash) for t in g}) for seed in cfg.seeds
                  for g in groups)
    return ResolvedRun(cfg, encoder, tuple(tasks), settings, units, source)


def planned_runs(cfg: KitchenRunConfig | ResolvedRun) -> list[RunUnit]:
    """The training units of ``cfg`` (validated), with the run id of every record they produce."""
    return list(resolve_run(cfg).units)
