"""Scripted experts: one phase machine per task over privileged simulator state, driven by IK.

Each phase computes an end-effector target (position, orientation, gripper) from the current simulator
state and says when it is done. Strategies (see the field notes):

- slide cabinet: push the handle sideways (+x) with a closed gripper;
- light switch: straddle the lever with open fingers and follow its arc, leading the current angle;
- microwave / left door: pre-grasp out along the door normal, grasp the bar, pull along the arc about the
  hinge leading the current angle; re-approach when the grasp closed on nothing;
- stove knob: pinch the knob and twist the gripper about the knob's axis.

Optional Gaussian action noise (sigma on all 9 dims, clipped to the action box) diversifies demonstrations.
``version`` (``experts.versions``: ``v1`` the original scripts, ``v2`` the default) adds script options per task
(the knob's ``along_axis``, the door's ``grasp_height`` / ``yaw`` / ``pre_along_approach``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from rclip_policy.common.errors import UnknownNameError
from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.envs.tasks import TaskSpec
from rclip_policy.experts.ik import IKController, rot_axis, rot_z
from rclip_policy.experts.versions import DEFAULT_EXPERT, ExpertVersion, get_expert

__all__ = ["Phase", "ScriptedExpert", "make_expert"]

OPEN, CLOSE = 1.0, -1.0
Target = tuple[np.ndarray, np.ndarray, float]


@dataclass
class Phase:
    """One stage of a script: ``target(expert)`` -> (pos, rot, gripper); ``done(expert)`` ends the stage."""

    name: str
    target: Callable[["ScriptedExpert"], Target]
    done: Callable[["ScriptedExpert"], bool]
    max_steps: int = 60


class ScriptedExpert:
    """Runs a task's phases on a ``KitchenPixelEnv`` (reads its MjData; call ``reset`` after ``env.reset``)."""

    def __init__(self, env: KitchenPixelEnv, noise: float = 0.0, seed: int | None = None,
                 version: str | ExpertVersion = DEFAULT_EXPERT):
        self.env = env.unwrapped if hasattr(env, "unwrapped") else env
        self.model, self.data = self.env.model, self.env.data
        self.version = get_expert(version)
        self.noise = float(noise)
        self.rng = np.random.default_rng(seed)
        self.ik = IKController(self.model, self.data, self.env._init_qpos)
        self.phases = script(self.env.task, self.version)(self)
        self.reset()

    # -- state helpers used by the scripts ----------------------------------------------------------------
    def site(self, name: str) -> np.ndarray:
        return self.data.site_xpos[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, name)].copy()

    def joint(self, name: str) -> tuple[float, np.ndarray, np.ndarray]:
        """(qpos, world anchor, world axis) of a 1-dof joint."""
        j = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
        return float(self.data.qpos[self.model.jnt_qposadr[j]]), self.data.xanchor[j].copy(), self.data.xaxis[j].copy()

    def rest_turned(self, direction: np.ndarray, fraction: float = 1.0) -> np.ndarray:
        """``rest_rot`` turned (by the shortest rotation) so that its approach axis (z) points ``fraction`` of the
        way from the reset approach towards the unit vector ``direction``."""
        z0 = self.rest_rot[:, 2]
        z1 = (1.0 - fraction) * z0 + fraction * np.asarray(direction, float)
        z1 /= np.linalg.norm(z1)
        axis = np.cross(z0, z1)
        sin = float(np.linalg.norm(axis))
        if sin < 1e-9:
            return self.rest_rot
        return rot_axis(axis / sin, float(np.arctan2(sin, z0 @ z1))) @ self.rest_rot

    @property
    def shoulder(self) -> np.ndarray:
        """World position of the arm's shoulder (``panda0_link2``'s origin)."""
        return self.data.xpos[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "panda0_link2")].copy()

    def near(self, pos: np.ndarray, tol: float) -> bool:
        return bool(np.linalg.norm(self.ik.pos - pos) < tol)

    @property
    def finger_gap(self) -> float:
        return float(self.data.qpos[7] + self.data.qpos[8])

    # -- control loop ------------------------------------------------------------------------------------
    def reset(self) -> None:
        self.k, self.t_phase, self.memo = 0, 0, {}
        self.rest_rot = self.ik.rot  # gripper orientation at reset: approach axis ~ world +y

    @property
    def phase(self) -> str:
        return self.phases[min(self.k, len(self.phases) - 1)].name

    def goto(self, name: str) -> None:
        self.k, self.t_phase = next(i for i, p in enumerate(self.phases) if p.name == name), 0

    def act(self) -> np.ndarray:
        k = self.k
        ph = self.phases[k]
        finished = ph.done(self) or self.t_phase >= ph.max_steps  # done() may also jump (goto)
        if self.k == k and finished and k < len(self.phases) - 1:
            self.k, self.t_phase = k + 1, 0
        ph = self.phases[self.k]
        self.t_phase += 1
        pos, rot, grip = ph.target(self)
        action = self.ik.action(pos, rot, grip, self.env._proprio)
        if self.noise > 0:
            action = np.clip(action + self.rng.normal(0.0, self.noise, 9), -1.0, 1.0).astype(np.float32)
        return action


def make_expert(env: KitchenPixelEnv, noise: float = 0.0, seed: int | None = None,
                version: str | ExpertVersion = DEFAULT_EXPERT) -> ScriptedExpert:
    """The scripted expert of ``env``'s task (``version``: ``experts.versions.EXPERTS``)."""
    return ScriptedExpert(env, noise=noise, seed=seed, version=version)


# ---- task scripts ---------------------------------------------------------------------------------------
def _slide(e: ScriptedExpert) -> list[Phase]:
    side = np.array([-0.07, 0.0, 0.0])
    front = np.array([-0.07, -0.12, 0.0])

    def handle() -> np.ndarray:
        return e.site("slide_site")

    return [
        Phase("pre", lambda e: (handle() + front, e.rest_rot, CLOSE), lambda e: e.near(handle() + front, 0.03), 80),
        Phase("side", lambda e: (handle() + side, e.rest_rot, CLOSE), lambda e: e.near(handle() + side, 0.015), 40),
        Phase("push", lambda e: (handle() + np.array([0.06, 0, 0]), e.rest_rot, CLOSE), lambda e: False, 400),
    ]


def _arc_point(point: np.ndarray, anchor: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """``point`` rotated by ``angle`` about the line (anchor, axis)."""
    return anchor + rot_axis(axis, angle) @ (point - anchor)


def _light(e: ScriptedExpert) -> list[Phase]:
    front = np.array([0.0, -0.1, 0.0])

    def lever() -> np.ndarray:
        return e.site("light_site")

    def arc(e: ScriptedExpert) -> Target:
        q, anchor, axis = e.joint("light_switch")
        return _arc_point(lever(), anchor, axis, -0.6), e.rest_rot, OPEN

    return [
        Phase("pre", lambda e: (lever() + front, e.rest_rot, OPEN), lambda e: e.near(lever() + front, 0.02), 80),
        Phase("straddle", lambda e: (lever(), e.rest_rot, OPEN), lambda e: e.near(lever(), 0.012), 40),
        Phase("sweep", arc, lambda e: False, 400),
    ]


def _knob(along_axis: bool = False) -> Callable[[ScriptedExpert], list[Phase]]:
    """Pinch-and-twist script for the stove knob; ``along_axis``: approach along the knob's axis (else with the
    reset orientation, which the reset's joint noise tilts by up to ~0.2 rad)."""
    return lambda e: _knob_phases(e, along_axis)


def _knob_phases(e: ScriptedExpert, along_axis: bool) -> list[Phase]:
    front = np.array([0.0, -0.1, 0.0])
    inset = np.array([0.0, -0.025, 0.0])

    def knob() -> np.ndarray:
        return e.site("knob4_site")

    def rot(e: ScriptedExpert) -> np.ndarray:
        if not along_axis:
            return e.rest_rot
        # into the knob along its axis (which points out of the stove, -y)
        return e.memo.setdefault("knob_rot", e.rest_turned(-e.joint("knob_Joint_4")[2]))

    def twist(e: ScriptedExpert) -> Target:
        q, anchor, axis = e.joint("knob_Joint_4")
        base = e.memo.setdefault("grasp_rot", e.ik.rot)
        # Knob qpos decreases about its axis (-y): lead the current angle by 0.5 rad.
        return e.memo.setdefault("grasp_pos", e.ik.pos), rot_axis(axis, q - 0.5) @ base, CLOSE

    return [
        Phase("pre", lambda e: (knob() + front, rot(e), OPEN), lambda e: e.near(knob() + front, 0.02), 80),
        Phase("reach", lambda e: (knob() + inset, rot(e), OPEN), lambda e: e.near(knob() + inset, 0.012), 40),
        Phase("pinch", lambda e: (knob() + inset, rot(e), CLOSE), lambda e: e.t_phase >= 8, 10),
        Phase("twist", twist, lambda e: False, 400),
    ]


def _door(site: str, joint: str, yaw_gain: float = 0.0, direction: float = -1.0, grasp_height: float = 0.0,
          yaw: float = 0.0, pre_along_approach: bool = False) -> Callable[[ScriptedExpert], list[Phase]]:
    """Grasp-and-pull script for a door hinged about world z; ``direction`` is the sign of the opening angle.

    ``grasp_height``: grasp the (vertical) handle bar this far (m) above the site; ``yaw``: turn the gripper about
    world z this fraction of the way from its reset approach towards the horizontal line from the shoulder to the
    grasp point (a straighter arm reaches further); ``pre_along_approach``: the pre-grasp lies 12 cm back along
    the gripper's approach axis (else out along the door's normal)."""

    def build(e: ScriptedExpert) -> list[Phase]:
        lift = np.array([0.0, 0.0, grasp_height])

        def grasp_point(e: ScriptedExpert) -> np.ndarray:
            return e.site(site) + lift

        def base_rot(e: ScriptedExpert) -> np.ndarray:
            if not yaw:
                return e.rest_rot
            if "door_rot" not in e.memo:  # fixed at the first step: towards the handle, seen from the shoulder
                line = grasp_point(e) - e.shoulder
                line[2] = 0.0
                e.memo["door_rot"] = e.rest_turned(line / np.linalg.norm(line), yaw)
            return e.memo["door_rot"]

        def grip_rot(e: ScriptedExpert) -> np.ndarray:
            q, _, _ = e.joint(joint)
            # yaw_gain 0 keeps the reset orientation: turning the gripper with the door (gain 1) slipped the grasp
            # more often under action noise (21/30 vs 30/30 on the microwave, sigma 0.1).
            return rot_z(yaw_gain * q) @ base_rot(e)

        def normal(e: ScriptedExpert) -> np.ndarray:
            r = e.data.site_xmat[mujoco.mj_name2id(e.model, mujoco.mjtObj.mjOBJ_SITE, site)].reshape(3, 3)
            return -r[:, 1]  # the door's outward normal (towards the robot)

        def pre(e: ScriptedExpert) -> Target:
            back = -base_rot(e)[:, 2] if pre_along_approach else normal(e)
            return grasp_point(e) + 0.12 * back, grip_rot(e), OPEN

        def pull(e: ScriptedExpert) -> Target:
            q, anchor, axis = e.joint(joint)
            return _arc_point(grasp_point(e), anchor, axis, 0.25 * direction), grip_rot(e), CLOSE

        def missed(e: ScriptedExpert) -> bool:
            if e.finger_gap < 0.004:  # closed on nothing: go back to the pre-grasp
                e.goto("pre")
                return False
            return False

        return [
            Phase("pre", pre, lambda e: e.near(pre(e)[0], 0.02), 80),
            Phase("reach", lambda e: (grasp_point(e), grip_rot(e), OPEN), lambda e: e.near(grasp_point(e), 0.012), 40),
            Phase("grasp", lambda e: (grasp_point(e), grip_rot(e), CLOSE), lambda e: e.t_phase >= 8, 10),
            Phase("pull", pull, missed, 400),
        ]

    return build


# A task's ``expert`` names its script; each entry makes the script from the task and its options (the task's
# ``expert_options`` and the expert version's for the task).
SCRIPTS: dict[str, Callable[..., Callable[[ScriptedExpert], list[Phase]]]] = {
    "slide": lambda task: _slide,
    "light": lambda task: _light,
    "knob": lambda task, **options: _knob(**options),
    "door": lambda task, **options: _door(task.site, **options),  # grasps the task's site, pulls about `joint`
}


def script(task: TaskSpec, version: str | ExpertVersion = DEFAULT_EXPERT) -> Callable[[ScriptedExpert], list[Phase]]:
    """The phases builder of ``task``'s expert (``task.expert``; an unknown script lists the valid ones) in
    ``version`` (``experts.versions``)."""
    if task.expert not in SCRIPTS:
        raise UnknownNameError(f"task {task.slug!r}: unknown expert script {task.expert!r}; valid scripts: "
                               f"{', '.join(SCRIPTS)}")
    options = dict(task.expert_options) | get_expert(version).script_options(task.slug)
    return SCRIPTS[task.expert](task, **options)
