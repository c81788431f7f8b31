"""Gymnasium ids for the benchmark tasks: ``gym.make("rclip_bench/OpenMicrowave-v0", image_size=128)``.

One id per entry of the task registry (:data:`rclip_policy.envs.tasks.TASKS`), registered when
``rclip_policy.envs`` is imported; the id's name is the task slug in CamelCase (``open_microwave`` ->
``rclip_bench/OpenMicrowave-v0``). Keyword arguments of ``gym.make`` are the options of
:class:`~rclip_policy.envs.kitchen.KitchenPixelEnv` (``image_size``, ``camera``, ``randomization``, ...), and
``max_episode_steps`` is the task's horizon.

Gymnasium >= 1.0 no longer loads plugins from the ``gymnasium.envs`` entry point, so a gymnasium user imports
the package first (``import rclip_policy.envs``, or ``gym.register_envs(rclip_policy.envs)``) or names it in
the id: ``gym.make("rclip_policy.envs:rclip_bench/OpenMicrowave-v0")``.
"""

from __future__ import annotations

import inspect
from typing import Any

import gymnasium as gym

from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.envs.tasks import TASKS, get_task

__all__ = ["NAMESPACE", "VERSION", "env_id", "env_ids", "make_task_env", "register_envs"]

NAMESPACE = "rclip_bench"
VERSION = 0  # bump when a task's dynamics, success rule or observations change


def env_id(slug: str) -> str:
    """The gymnasium id of a task slug: ``open_microwave`` -> ``rclip_bench/OpenMicrowave-v0``."""
    get_task(slug)  # unknown slugs fail with the list of valid ones
    return f"{NAMESPACE}/{''.join(part.capitalize() for part in slug.split('_'))}-v{VERSION}"


def env_ids() -> dict[str, str]:
    """Task slug -> gymnasium id, for every task of the registry."""
    return {slug: env_id(slug) for slug in TASKS}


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


make_task_env.metadata = KitchenPixelEnv.metadata  # gym.make checks a requested render_mode against it


def register_envs() -> list[str]:
    """Register every task's id with gymnasium (idempotent); returns the ids."""
    for slug, spec_id in env_ids().items():
        if spec_id not in gym.registry:
            gym.register(id=spec_id, entry_point=f"{__name__}:make_task_env", kwargs={"task": slug},
                         max_episode_steps=TASKS[slug].horizon)
    return list(env_ids().values())
