"""The nested specs of a planning row: each part of ``PlanConfig`` that one layer of ``rclip-bench plan`` reads.

``PlanConfig`` is the flat view (one field per ``rclip-bench plan`` option); its ``specs()`` is the one place that
splits it into a ``PlanSpecs``. The parts planning shares with ``rclip-bench kitchen`` are kitchen's own specs
(``pipeline.specs``): ``encoder`` (``EncoderChoice``), ``env`` (``EnvSpec``), ``demos`` (``DemoSpec``: the "LIV
fine-tuned" head's demos, the same datasets as kitchen's) and ``folders`` (``Folders``); planning's own are
``episodes`` (``EpisodeSpec``), ``reward`` (``RewardSpec``) and ``mppi`` (``mppi.MPPIParams``).
``planning.identity.resolve_plan`` holds them (``ResolvedPlan.specs``), and everything below it reads them.
"""

from __future__ import annotations

from dataclasses import dataclass

from rclip_policy.pipeline.encoder_source import EncoderChoice
from rclip_policy.pipeline.specs import DemoSpec, EnvSpec, Folders
from rclip_policy.planning.mppi import MPPIParams

__all__ = ["EpisodeSpec", "RewardSpec", "PlanSpecs"]


@dataclass(frozen=True)
class EpisodeSpec:
    """The planned test episodes of each (task, planner seed).

    Attributes:
        episodes: planned test episodes (reset seeds ``common.seeds.eval_seeds``).
        length: executed env steps per episode.
        warm_start: start from the open-loop warm start (False: zero actions).
        warm_start_kind: which warm start (``planning.warmstart.WARM_STARTS``).
    """

    episodes: int = 3
    length: int = 50
    warm_start: bool = True
    warm_start_kind: str = "approach"


@dataclass(frozen=True)
class RewardSpec:
    """What scores the sampled action sequences: the row's reward, and for ``liv`` its head.

    Attributes:
        reward: ``liv``, ``oracle`` or ``none`` (``planning.config.REWARDS``).
        head: ``identity`` or ``liv`` (``planning.config.HEADS``; read for ``reward='liv'`` only).
        gamma: LIV discount (the potential is ``cos / (1 - gamma)``).
        liv_steps: optimiser steps of the ``liv`` head.
    """

    reward: str = "liv"
    head: str = "identity"
    gamma: float = 0.98
    liv_steps: int = 500


@dataclass(frozen=True)
class PlanSpecs:
    """A planning row's settings as nested specs (``PlanConfig.specs()``); ``device`` and ``threads`` are shared by
    every layer."""

    encoder: EncoderChoice
    env: EnvSpec
    demos: DemoSpec
    folders: Folders
    episodes: EpisodeSpec
    reward: RewardSpec
    mppi: MPPIParams
    device: str = "cpu"
    threads: int = 1
