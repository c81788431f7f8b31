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

import gymnasium as gym

from rclip_policy.envs.tasks import TASKS, TaskSpec, add_task, get_task, remove_task

__all__ = ["NAMESPACE", "VERSION", "env_id", "env_ids", "register_envs", "register_task", "unregister_task"]

NAMESPACE = "rclip_bench"
VERSION = 0  # bump when a task's dynamics, success rule or observations change


def env_id(slug: str) -> str:
    """The gymnasium id of a task slug: ``open_microwave`` -> ``rclip_bench/OpenMicrowave-v0``."""
    get_task(slug)  # unknown slugs fail with the list of valid ones
    return f"{NAMESPACE}/{''.join(part.capitalize() for part in slug.split('_'))}-v{VERSION}"


def env_ids() -> dict[str, str]:
    """Task slug -> gymnasium id, for every task of the registry."""
    return {slug: env_id(slug) for slug in TASKS}


def register_envs() -> list[str]:
    """Register every task's id with gymnasium (idempotent); returns the ids."""
    for slug, spec_id in env_ids().items():
        if spec_id not in gym.registry:
            # the entry point is imported by gym.make only: registering needs no MuJoCo
            gym.register(id=spec_id, entry_point="rclip_policy.envs.entry:make_task_env", kwargs={"task": slug},
                         max_episode_steps=TASKS[slug].horizon)
    return list(env_ids().values())


def register_task(task: TaskSpec, *, overwrite: bool = False) -> TaskSpec:
    """Add a task in one place: the registry (``--task``, the demos, the tables) and its gymnasium id.

    Re-registering a slug needs ``overwrite=True``; see ``envs.tasks.add_task``."""
    add_task(task, overwrite=overwrite)
    register_envs()
    return task


def unregister_task(slug: str) -> None:
    """Remove a task added by ``register_task``, with its gymnasium id."""
    if slug in TASKS:
        gym.registry.pop(env_id(slug), None)
    remove_task(slug)
