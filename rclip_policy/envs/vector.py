"""Vectorised kitchen envs: several ``KitchenPixelEnv`` stepping in parallel worker processes.

Each worker builds its own env, and with it its own OpenGL context, inside the worker process: EGL contexts
cannot be pickled or shared across a fork. Workers start with the ``forkserver`` method for the same reason
(a plain fork would copy a parent's live GL state).
"""

from __future__ import annotations

import os
from functools import partial
from typing import Any

import gymnasium as gym

from rclip_policy.envs.kitchen import make_kitchen_env
from rclip_policy.envs.tasks import get_task

__all__ = ["make_vector_env"]


def _build(task: str, kwargs: dict[str, Any]) -> gym.Env:
    # One rasteriser thread per worker: llvmpipe otherwise spreads every worker's frames over all cores,
    # and the workers contend instead of running side by side.
    os.environ.setdefault("LP_NUM_THREADS", "1")
    from rclip_policy import gl  # noqa: F401, PLC0415 - GL backend chosen inside the worker, before mujoco

    return make_kitchen_env(task, **kwargs)


def make_vector_env(task: str, num_envs: int = 2, asynchronous: bool = True, **kwargs: Any) -> gym.vector.VectorEnv:
    """``num_envs`` copies of one task's env; ``asynchronous=False`` steps them in this process instead."""
    get_task(task)  # fail fast, in the parent, on an unknown task
    fns = [partial(_build, task, dict(kwargs)) for _ in range(num_envs)]
    if not asynchronous:
        return gym.vector.SyncVectorEnv(fns)
    return gym.vector.AsyncVectorEnv(fns, context="forkserver")
