"""The task registry: one table from a task slug to everything the code needs about it.

A task is one ``TaskSpec`` entry: the env task (object bodies, scored joints and goal, horizon, mount offset), its
instruction and object, the scripted expert that demonstrates it (``expert``: a script of
``rclip_policy.experts.scripted.SCRIPTS``, with ``expert_options``) and its pretraining captions (the instruction
and ``reverse_instruction``: the Robotic-CLIP build renders the expert's clip both ways). Benchmark tasks are
``TASKS`` (what ``--task`` takes); ``envs.registration.register_task`` adds one at run time (a plug-in, a
test). This module
imports numpy only (no MuJoCo), so the CLI's checks and the tables read it anywhere.

Success follows gymnasium-robotics' FrankaKitchen definition (``BONUS_THRESH``): the L2 distance between the
task's object joints and their goal is below ``threshold`` (0.3). R3M's definition differs (target joint within
15% of its range of the goal on >= 6 steps); the README compares the two.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rclip_policy.common.errors import UnknownNameError

__all__ = ["TaskSpec", "TASKS", "get_task", "task_names", "pretraining_tasks", "add_task", "remove_task",
           "UnknownNameError", "OBJECT_BODIES", "DEFAULT_MOUNT_SHIFT"]

# m; the reset shift of the robot's mount (ResetRandomization's default in envs.kitchen), left out of dataset names
# and run ids. Here, beside the tasks, so that run settings and the CLI read it without MuJoCo.
DEFAULT_MOUNT_SHIFT = 0.04


@dataclass(frozen=True)
class TaskSpec:
    """One benchmark task.

    Attributes:
        slug: the name users type (``--task open_microwave``).
        instruction: the language instruction, as in the paper.
        env_key: the gymnasium-robotics FrankaKitchen task this maps to, or None when the env has none.
        object_name: the noun phrase of the task's object (used in captions and queries).
        object_bodies: root bodies of the task's object in the MuJoCo model; the mask covers their subtrees.
        site: the MuJoCo site the scripted expert grasps or pushes.
        qpos_indices: indices into ``data.qpos`` of the object joints scored for success.
        goal: goal values of those joints.
        threshold: success when ``||qpos[qpos_indices] - goal||_2 < threshold``.
        horizon: episode length in env steps (0.08 s each).
        robot_offset: nominal x/y shift (m) of the robot's mount for this task, before reset randomisation.
        expert: the scripted expert's script (``rclip_policy.experts.scripted.SCRIPTS``: door, slide, light, knob).
        expert_options: keyword arguments of that script (a door's hinge joint, its opening direction).
        reverse_instruction: the caption of the expert's clip played backwards ("close microwave"); with it the
            task's clips join the Robotic-CLIP pretraining (both directions); None: no pretraining clips.
        benchmark: False for a task that only the pretraining uses (not a ``--task``; the right door).
    """

    slug: str
    instruction: str
    env_key: str | None
    object_name: str
    object_bodies: tuple[str, ...]
    site: str
    qpos_indices: tuple[int, ...]
    goal: tuple[float, ...]
    threshold: float = 0.3
    horizon: int = 150
    robot_offset: tuple[float, float] = (0.0, 0.0)
    notes: str = field(default="", compare=False)
    expert: str = field(default="", kw_only=True)
    expert_options: tuple[tuple[str, Any], ...] = field(default=(), kw_only=True)
    reverse_instruction: str | None = field(default=None, kw_only=True)
    benchmark: bool = field(default=True, kw_only=True)

    def __post_init__(self) -> None:
        if not self.expert:
            raise ValueError(f"task {self.slug!r} names no expert script (TaskSpec(expert=...)); every task needs "
                             "one to make its demonstrations")

    def distance(self, qpos: np.ndarray) -> float:
        """L2 distance of the scored joints to the goal."""
        return float(np.linalg.norm(np.asarray(qpos)[list(self.qpos_indices)] - np.asarray(self.goal)))

    def is_success(self, qpos: np.ndarray) -> bool:
        """The success criterion on a full ``data.qpos`` vector."""
        return self.distance(qpos) < self.threshold

    @property
    def success_rule(self) -> str:
        joints = ", ".join(f"qpos[{i}]" for i in self.qpos_indices)
        goal = ", ".join(f"{g:g}" for g in self.goal)
        return f"||({joints}) - ({goal})|| < {self.threshold:g}"


_REGISTRY: dict[str, TaskSpec] = {
    t.slug: t
    for t in (
        TaskSpec(
            slug="open_microwave",
            instruction="open microwave",
            env_key="microwave",
            object_name="microwave",
            object_bodies=("microwave",),
            site="microhandle_site",
            qpos_indices=(22,),
            goal=(-0.75,),
            horizon=160,
            expert="door",
            expert_options=(("joint", "microwave"),),
            reverse_instruction="close microwave",
        ),
        TaskSpec(
            slug="open_left_door",
            instruction="open left door",
            env_key=None,
            object_name="left door",
            object_bodies=("hingeleftdoor",),
            site="hinge_site1",
            # The env's "hinge cabinet" task opens the RIGHT door (qpos 21 -> 1.45, left door shut). Ours scores
            # the left door (qpos 20, range [-1.57, 0]) at R3M's goal -1.25 rad with the right door shut.
            qpos_indices=(20, 21),
            goal=(-1.25, 0.0),
            horizon=180,
            # The left door's handle (x = -0.68, z = 2.6) is ~7 cm beyond the Franka's reach from the stock mount
            # (joint 4 at its limit), and the opened door swings further left. As R3M moved the kitchen relative
            # to the robot, this task places the robot 0.4 m to the left (the camera stays with the kitchen).
            robot_offset=(-0.4, 0.0),
            notes="R3M's left-door goal (-1.25 rad); robot mounted 0.4 m further left; the env has no such task",
            expert="door",
            expert_options=(("joint", "left_hinge_cabinet"),),
            reverse_instruction="close left door",
        ),
        TaskSpec(  # not a benchmark task: the Robotic-CLIP action clips only
            slug="open_right_door",
            instruction="open right door",
            env_key="hinge cabinet",
            object_name="right door",
            object_bodies=("hingerightdoor",),
            site="hinge_site2",
            qpos_indices=(20, 21),
            goal=(0.0, 1.45),
            horizon=200,
            robot_offset=(-0.15, 0.0),  # 10/10 at sigma 0.15 from the stock mount too, but ~20 steps faster
            expert="door",
            expert_options=(("joint", "right_hinge_cabinet"), ("direction", 1.0)),
            reverse_instruction="close right door",
            benchmark=False,
        ),
        TaskSpec(
            slug="slide_cabinet",
            instruction="slide cabinet",
            env_key="slide cabinet",
            object_name="cabinet",
            object_bodies=("slidecabinet",),
            site="slide_site",
            qpos_indices=(19,),
            goal=(0.37,),
            horizon=120,
            expert="slide",
            reverse_instruction="close cabinet",
        ),
        TaskSpec(
            slug="switch_on_light",
            instruction="switch on light",
            env_key="light switch",
            object_name="light",
            object_bodies=("lightswitchbaseroot",),
            site="light_site",
            qpos_indices=(17, 18),
            goal=(-0.69, -0.05),
            horizon=120,
            expert="light",
            reverse_instruction="switch off light",
        ),
        TaskSpec(
            slug="turn_on_stove",
            instruction="turn on stove",
            env_key="top burner",
            object_name="stove",
            object_bodies=("knob 4",),
            site="knob4_site",
            # We use the upper-left knob (the env's "top burner"): of the two knobs the env scores it is the
            # one a scripted pinch-and-twist expert turns most reliably.
            qpos_indices=(15, 16),
            goal=(-0.92, -0.01),
            horizon=150,
            notes="upper-left knob ('knob 4', the env's 'top burner')",
            expert="knob",
            reverse_instruction="turn off stove",
        ),
    )
}
# The benchmark tasks, in table order (a view kept in step with the registry by register_task).
TASKS: dict[str, TaskSpec] = {slug: t for slug, t in _REGISTRY.items() if t.benchmark}

# Every articulated kitchen object (for masks, captions and action clips outside the benchmark tasks).
OBJECT_BODIES: dict[str, tuple[str, ...]] = {
    "microwave": ("microwave",),
    "left door": ("hingeleftdoor",),
    "right door": ("hingerightdoor",),
    "cabinet": ("slidecabinet",),
    "light": ("lightswitchbaseroot",),
    "stove": ("knob 4",),
    "kettle": ("kettle",),
}


def task_names() -> list[str]:
    """The benchmark tasks' slugs, in table order."""
    return list(TASKS)


def pretraining_tasks() -> list[str]:
    """The slugs of the tasks whose expert clips train Robotic-CLIP (those with a ``reverse_instruction``), in
    registry order: the order of the build's clip shards (their action index)."""
    return [s for s, t in _REGISTRY.items() if t.reverse_instruction is not None]


def get_task(slug: str) -> TaskSpec:
    """Look a task up by slug (benchmark or pretraining-only); unknown slugs fail with the list of valid ones."""
    try:
        return _REGISTRY[slug]
    except KeyError:
        raise UnknownNameError(f"unknown task {slug!r}; valid tasks: {', '.join(TASKS)}") from None


def add_task(task: TaskSpec, *, overwrite: bool = False) -> TaskSpec:
    """Add ``task`` to the registry (``envs.registration.register_task`` also gives it its gymnasium id).

    Its pretraining clips (``reverse_instruction``) are for a rebuild of the encoders: the shipped clip shards
    keep the order fixed when ``rclip_policy.pretrain.clips`` was imported (its ``ACTIONS``). Re-adding a slug
    needs ``overwrite=True``."""
    if task.slug in _REGISTRY and not overwrite:
        raise ValueError(f"task {task.slug!r} is registered already; pass overwrite=True to replace it")
    _REGISTRY[task.slug] = task
    if task.benchmark:
        TASKS[task.slug] = task
    return task


def remove_task(slug: str) -> None:
    """Remove a task from the registry (a test's, a plug-in's)."""
    _REGISTRY.pop(slug, None)
    TASKS.pop(slug, None)
