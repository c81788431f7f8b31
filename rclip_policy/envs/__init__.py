"""Environments: the task registry, the pixel+mask kitchen env, rendering, vectorisation, feature wrappers.

Importing this package registers the tasks' gymnasium ids (``rclip_bench/OpenMicrowave-v0``, ...; see
:mod:`rclip_policy.envs.registration`).
"""

from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization, make_kitchen_env
from rclip_policy.envs.registration import env_id, env_ids, register_envs
from rclip_policy.envs.tasks import TASKS, TaskSpec, UnknownNameError, get_task, task_names

__all__ = [
    "KitchenPixelEnv",
    "ResetRandomization",
    "make_kitchen_env",
    "TASKS",
    "TaskSpec",
    "UnknownNameError",
    "get_task",
    "task_names",
    "env_id",
    "env_ids",
    "register_envs",
]

register_envs()
