"""Environments: the task registry, the pixel+mask kitchen env, rendering, vectorisation, feature wrappers.

Importing this package registers the tasks' gymnasium ids (``rclip_bench/OpenMicrowave-v0``, ...; see
:mod:`rclip_policy.envs.registration`). The names below are imported on first use, so the task registry
(:mod:`rclip_policy.envs.tasks`) and the ids load without MuJoCo; the env does.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rclip_policy.common.lazy import lazy_exports
from rclip_policy.envs.registration import env_id, env_ids, register_envs, register_task, unregister_task
from rclip_policy.envs.tasks import TASKS, TaskSpec, UnknownNameError, get_task, task_names

_EXPORTS = {"KitchenPixelEnv": "kitchen", "ResetRandomization": "kitchen", "make_kitchen_env": "kitchen"}
__all__ = [*_EXPORTS, "TASKS", "TaskSpec", "UnknownNameError", "get_task", "task_names", "register_task", "unregister_task",
           "env_id", "env_ids", "register_envs"]

if TYPE_CHECKING:
    from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization, make_kitchen_env

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

register_envs()
