"""The entry point of every gymnasium id (``envs.registration``): the task's ``KitchenPixelEnv``, options checked.

Its own module, imported by ``gym.make`` only, so registering the ids (on ``import rclip_policy.envs``) needs no
MuJoCo.
"""

from __future__ import annotations

import inspect
from typing import Any

import gymnasium as gym

from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.envs.registration import env_id

__all__ = ["make_task_env"]


def _options() -> list[str]:
    """The keyword arguments an id takes: ``KitchenPixelEnv``'s, less the task the id fixes."""
    return [p for p in inspect.signature(KitchenPixelEnv.__init__).parameters if p not in ("self", "task")]


def make_task_env(task: str, **options: Any) -> gym.Env:
    """The entry point of every id: the task's ``KitchenPixelEnv`` with ``options``; unknown options fail."""
    unknown = sorted(set(options) - set(_options()))
    if unknown:
        raise TypeError(f"{env_id(task)} has no option {', '.join(map(repr, unknown))}; "
                        f"its options are {', '.join(_options())} (see rclip_policy.envs.kitchen.KitchenPixelEnv)")
    return KitchenPixelEnv(task, **options)


make_task_env.metadata = KitchenPixelEnv.metadata  # type: ignore[attr-defined] - gym.make checks render_mode
