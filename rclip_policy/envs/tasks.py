"""The task registry: one table from a benchmark task slug to everything the code needs about it.

Success follows gymnasium-robotics' FrankaKitchen definition (``BONUS_THRESH``): the L2 distance between the
task's object joints and their goal is below ``threshold`` (0.3). R3M's definition differs (target joint within
15% of its range of the goal on >= 6 steps); the README compares the two.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rclip_policy.common.errors import UnknownNameError

__all__ = ["TaskSpec", "TASKS", "get_task", "task_names", "UnknownNameError", "OBJECT_BODIES"]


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


TASKS: dict[str, TaskSpec] = {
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
        ),
    )
}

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
    return list(TASKS)


def get_task(slug: str) -> TaskSpec:
    """Look a task up by slug; unknown slugs fail with the list of valid ones."""
    try:
        return TASKS[slug]
    except KeyError:
        raise UnknownNameError(f"unknown task {slug!r}; valid tasks: {', '.join(TASKS)}") from None
