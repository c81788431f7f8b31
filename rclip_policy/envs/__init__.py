"""Environments: the task registry, the pixel+mask kitchen env, rendering, vectorisation, feature wrappers."""

from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization, make_kitchen_env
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
]
