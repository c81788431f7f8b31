"""The warm start: a fixed open-loop action sequence that brings the end-effector near the task's object.

LIV's planner starts its search from such a sequence (privileged: it is derived from simulator state). Ours is the
scripted expert's FIRST phase (``experts/scripted.py``: the pre-grasp / pre-push approach in front of the object's
site), recorded on a canonical reset (no joint noise, no mount shift, reset seed 0), followed by a constant HOLD
action. The hold matters: the env's servo target is the observed joint position plus ``a * 0.16`` with no gravity
compensation, so zero actions let the arm sag (~36 cm in 50 steps, measured); the hold action is the gravity
term ``qfrc_bias / kp / 0.16`` at the approach's end (as in ``experts/ik.py``), with the last gripper command.

The same sequence is used for every test reset (open loop), so the reset noise leaves it only "near" the object.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization
from rclip_policy.experts.ik import MAX_JOINT_STEP
from rclip_policy.experts.scripted import make_expert

__all__ = ["WarmStart", "warm_start", "prior_sequence"]

CANONICAL_SEED = 0


class WarmStart:
    """The approach actions (W, 9) and the hold action (9,) that follows them."""

    def __init__(self, approach: np.ndarray, hold: np.ndarray) -> None:
        self.approach, self.hold = approach, hold

    def sequence(self, length: int) -> np.ndarray:
        """(length, 9): the approach, then the hold action repeated (cut to ``length``)."""
        tail = np.repeat(self.hold[None], max(0, length - len(self.approach)), axis=0)
        return np.concatenate([self.approach, tail])[:length]


def _hold_action(env: KitchenPixelEnv, gripper: float) -> np.ndarray:
    kp = env.model.actuator_gainprm[:7, 0]
    arm = env.data.qfrc_bias[:7] / kp / MAX_JOINT_STEP
    return np.clip(np.concatenate([arm, [gripper, gripper]]), -1.0, 1.0)


@lru_cache(maxsize=None)
def _warm_start(task: str, image_size: int, camera: str) -> tuple[np.ndarray, np.ndarray]:
    env = KitchenPixelEnv(task, image_size=image_size, camera=camera, randomization=ResetRandomization.off(),
                          render_observations=False)
    try:
        env.reset(seed=CANONICAL_SEED)
        expert = make_expert(env)
        actions = []
        while expert.k == 0 and len(actions) < expert.phases[0].max_steps:
            actions.append(expert.act())
            env.step(actions[-1])
            if expert.phases[0].done(expert):
                break
        approach = np.asarray(actions, dtype=np.float64)
        return approach, _hold_action(env, float(approach[-1, 7]))
    finally:
        env.close()


def warm_start(task: str, image_size: int = 128, camera: str = "default") -> WarmStart:
    """The task's warm start (computed once per process and task)."""
    approach, hold = _warm_start(task, image_size, camera)
    return WarmStart(approach.copy(), hold.copy())


def prior_sequence(task: str, length: int, enabled: bool = True, image_size: int = 128,
                   camera: str = "default") -> np.ndarray:
    """The MPPI prior of an episode of ``length`` steps: the warm start, or zeros when ``enabled`` is False."""
    if not enabled:
        return np.zeros((length, 9))
    return warm_start(task, image_size, camera).sequence(length)
