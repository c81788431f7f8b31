"""The warm start: a fixed open-loop action sequence that brings the end-effector near the task's object.

LIV's planner starts its search from such a sequence (privileged: it is derived from simulator state). Ours is a
prefix of the scripted expert's phases (``experts/scripted.py``), recorded on a canonical reset (no joint noise, no
mount shift, reset seed 0), followed by a constant HOLD action. Kinds (``WARM_STARTS``):

- ``approach`` (the default): the FIRST phase, the pre-grasp / pre-push pose 10-16 cm in front of the object's site;
- ``reach``: the first TWO phases, i.e. up to the contact position but not the grasp / manipulation: door and
  microwave ``pre, reach`` (open fingers at the handle), slide cabinet ``pre, side`` (closed gripper beside the
  handle, before the push), light ``pre, straddle`` (open fingers around the lever), stove ``pre, reach`` (open
  fingers at the knob, before the pinch).

The hold The hold matters: the env's servo target is the observed joint position plus ``a * 0.16`` with no gravity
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
from rclip_policy.experts.versions import ORIGINAL_EXPERT

__all__ = ["WarmStart", "WARM_STARTS", "warm_start", "prior_sequence", "check_warm_start"]

CANONICAL_SEED = 0
WARM_STARTS = {"approach": 1, "reach": 2}  # kind -> number of the expert's phases it executes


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


def check_warm_start(kind: str) -> str:
    """``kind`` if it is a warm start's name, else ``ValueError`` listing the valid ones."""
    if kind not in WARM_STARTS:
        raise ValueError(f"unknown warm start {kind!r}; valid warm starts: {', '.join(WARM_STARTS)}")
    return kind


def _expert_prefix(env: KitchenPixelEnv, phases: int) -> list[np.ndarray]:
    """The expert's actions through its first ``phases`` phases (each ends when done or after its max_steps),
    executed on ``env``; the action that would start the next phase is not taken."""
    expert = make_expert(env, version=ORIGINAL_EXPERT)  # the planning table's warm starts (no expert setting yet)
    last = phases - 1
    actions: list[np.ndarray] = []
    while True:
        action = expert.act()
        if expert.k > last:  # act() moved on (the last phase timed out): that action belongs to the next phase
            break
        actions.append(action)
        env.step(action)
        if expert.k == last and expert.phases[last].done(expert):
            break
    return actions


@lru_cache(maxsize=None)
def _warm_start(task: str, image_size: int, camera: str, kind: str = "approach") -> tuple[np.ndarray, np.ndarray]:
    env = KitchenPixelEnv(task, image_size=image_size, camera=camera, randomization=ResetRandomization.off(),
                          render_observations=False)
    try:
        env.reset(seed=CANONICAL_SEED)
        approach = np.asarray(_expert_prefix(env, WARM_STARTS[check_warm_start(kind)]), dtype=np.float64)
        return approach, _hold_action(env, float(approach[-1, 7]))
    finally:
        env.close()


def warm_start(task: str, image_size: int = 128, camera: str = "default", kind: str = "approach") -> WarmStart:
    """The task's warm start of ``kind`` (``WARM_STARTS``; computed once per process, task and kind)."""
    approach, hold = _warm_start(task, image_size, camera, kind)
    return WarmStart(approach.copy(), hold.copy())


def prior_sequence(task: str, length: int, enabled: bool = True, image_size: int = 128,
                   camera: str = "default", kind: str = "approach") -> np.ndarray:
    """The MPPI prior of an episode of ``length`` steps: the warm start of ``kind``, or zeros when ``enabled`` is
    False."""
    if not enabled:
        return np.zeros((length, 9))
    return warm_start(task, image_size, camera, kind).sequence(length)
