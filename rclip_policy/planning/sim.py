"""The simulator as the planner's dynamics model: save and restore the kitchen's full state, roll sequences out.

What one ``KitchenPixelEnv.step`` depends on besides MuJoCo's state (read from gymnasium-robotics'
``FrankaRobot.step``): the servo target is ``_last_robot_qpos + a * dt`` (the LAST NOISY OBSERVATION, kept by the
robot env), and the observation noise draws from the robot env's ``np_random``. So a snapshot holds MuJoCo's
integration state (``mjSTATE_INTEGRATION``: qpos, qvel, act, time, warm-start accelerations, ctrl, applied
forces, mocap, ...), ``_last_robot_qpos``, the robot RNG's state, and the env's step counter and proprio. Restoring
all of it and replaying the same actions reproduces ``qpos`` exactly (``tests/test_planning_sim.py``).

This module works on ``env.model`` / ``env.data`` / ``env._robot`` from outside, so ``envs/kitchen.py`` needs no
hook. Rollouts call the env's own ``step`` with observation rendering switched off (the reward needs only the last
frame, rendered by the caller).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from rclip_policy import gl  # noqa: F401  - sets MUJOCO_GL before mujoco is imported

import mujoco
import numpy as np

__all__ = ["SimState", "save_state", "restore_state", "no_rendering", "rollout"]

_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass(frozen=True)
class SimState:
    """A snapshot of everything a kitchen step reads (see the module docstring)."""

    physics: np.ndarray
    last_robot_qpos: np.ndarray
    robot_rng: dict[str, Any]
    t: int
    proprio: np.ndarray


def save_state(env: Any) -> SimState:
    """Snapshot ``env`` (a ``KitchenPixelEnv`` after ``reset``)."""
    model, data, robot = env.model, env.data, env._robot
    physics = np.empty(mujoco.mj_stateSize(model, _SPEC))
    mujoco.mj_getState(model, data, physics, _SPEC)
    return SimState(physics, np.array(robot._last_robot_qpos, copy=True), robot.np_random.bit_generator.state,
                    int(env._t), np.array(env._proprio, copy=True))


def restore_state(env: Any, state: SimState) -> None:
    """Put ``env`` back to ``state`` (derived quantities recomputed by ``mj_forward``)."""
    model, data, robot = env.model, env.data, env._robot
    mujoco.mj_setState(model, data, state.physics, _SPEC)
    mujoco.mj_forward(model, data)
    robot._last_robot_qpos = state.last_robot_qpos.copy()
    robot.np_random.bit_generator.state = state.robot_rng
    env._t, env._proprio = state.t, state.proprio.copy()


@contextlib.contextmanager
def no_rendering(env: Any) -> Iterator[None]:
    """Step ``env`` without rendering observations (pixels and mask stay zero) for the duration."""
    old = env.render_observations
    env.render_observations = False
    try:
        yield
    finally:
        env.render_observations = old


def rollout(env: Any, state: SimState, actions: np.ndarray) -> None:
    """From ``state``, execute ``actions`` (H, A) with the env's own step (no rendering); the env is left in the
    final state (render or read it, then restore). Stepping past success goes on: the potential is scored at the
    sequence's end."""
    restore_state(env, state)
    with no_rendering(env):
        for a in actions:
            env.step(a)
