"""Damped-least-squares inverse kinematics on the Franka's ``end_effector`` site, turned into env actions.

The env's servo target is ``last observed qpos + 2 * a * 0.08`` and the position servos have no gravity
compensation, so an action that should move the arm to ``q_des`` is
``a = (q_des + qfrc_bias / kp - q_observed) / 0.16`` (the bias term cancels the steady-state sag).
"""

from __future__ import annotations

from dataclasses import dataclass

from rclip_policy import gl  # noqa: F401

import mujoco
import numpy as np

__all__ = ["IKConfig", "IKController", "rotation_error", "rot_z", "rot_y", "rot_axis"]

MAX_JOINT_STEP = 0.16  # rad per env step at |a| = 1 (2 rad/s * 0.08 s)


@dataclass(frozen=True)
class IKConfig:
    """Gains and limits of the IK step.

    Attributes:
        damping: DLS damping lambda.
        max_pos_step: cap on the Cartesian position error per step (m).
        max_rot_step: cap on the rotation error per step (rad).
        nullspace_gain: pull of the redundant DoF towards the rest posture.
        limit_margin: joints closer than this (rad) to a limit, and moving into it, are dropped from the solve.
    """

    damping: float = 0.05
    max_pos_step: float = 0.04
    max_rot_step: float = 0.25
    nullspace_gain: float = 0.1
    limit_margin: float = 0.05


def rot_axis(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix about a unit axis (Rodrigues)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def rot_z(angle: float) -> np.ndarray:
    return rot_axis(np.array([0.0, 0.0, 1.0]), angle)


def rot_y(angle: float) -> np.ndarray:
    return rot_axis(np.array([0.0, 1.0, 0.0]), angle)


def rotation_error(r_target: np.ndarray, r_current: np.ndarray) -> np.ndarray:
    """Axis-angle vector (world frame) rotating ``r_current`` onto ``r_target``."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (r_target @ r_current.T).ravel())
    vel = np.zeros(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


def _cap(v: np.ndarray, limit: float) -> np.ndarray:
    n = np.linalg.norm(v)
    return v if n <= limit else v * (limit / n)


class IKController:
    """Maps a desired end-effector pose (and gripper command) to a 9-d env action."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, rest_qpos: np.ndarray, cfg: IKConfig = IKConfig()):
        self.model, self.data, self.cfg = model, data, cfg
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        self.rest = np.asarray(rest_qpos[:7], float).copy()
        self.kp = model.actuator_gainprm[:9, 0].copy()
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    @property
    def pos(self) -> np.ndarray:
        return self.data.site_xpos[self.site].copy()

    @property
    def rot(self) -> np.ndarray:
        return self.data.site_xmat[self.site].reshape(3, 3).copy()

    def joint_delta(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """One capped DLS step (7 joints) towards the target pose."""
        c, q = self.cfg, self.data.qpos[:7]
        err = np.concatenate([_cap(pos - self.pos, c.max_pos_step), _cap(rotation_error(rot, self.rot), c.max_rot_step)])
        mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site)
        jac = np.vstack([self._jacp[:, :7], self._jacr[:, :7]])
        lo, hi = self.model.jnt_range[:7, 0], self.model.jnt_range[:7, 1]
        active = np.ones(7, bool)
        for _ in range(2):  # drop joints that sit at a limit and would be pushed further into it
            ja = jac[:, active]
            dq_a = ja.T @ np.linalg.solve(ja @ ja.T + c.damping**2 * np.eye(6), err)
            dq = np.zeros(7)
            dq[active] = dq_a
            blocked = ((q - lo < c.limit_margin) & (dq < 0)) | ((hi - q < c.limit_margin) & (dq > 0))
            if not blocked.any():
                break
            active &= ~blocked
        ja = jac[:, active]
        pinv = ja.T @ np.linalg.inv(ja @ ja.T + c.damping**2 * np.eye(6))
        null = np.eye(int(active.sum())) - pinv @ ja
        dq[active] += null @ (c.nullspace_gain * (self.rest - q)[active])
        return dq

    def action(self, pos: np.ndarray, rot: np.ndarray, gripper: float, observed_qpos: np.ndarray) -> np.ndarray:
        """The env action that moves towards (pos, rot); gripper +1 opens, -1 closes."""
        dq = self.joint_delta(pos, rot)
        q_des = self.data.qpos[:7] + dq
        gravity = self.data.qfrc_bias[:7] / self.kp[:7]
        arm = (q_des + gravity - observed_qpos[:7]) / MAX_JOINT_STEP
        return np.clip(np.concatenate([arm, [gripper, gripper]]), -1.0, 1.0).astype(np.float32)
