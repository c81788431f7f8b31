"""Is the expert's grasp pose reachable at all? Per reset seed, the smallest end-effector position error any arm
configuration within the joint limits reaches for the pose the expert's grasp phase asks for (bounded least squares
over the 7 arm joints from the reset posture and 5 random ones; rotation weighted 0.3 m/rad), for v1 and v2.

    PYTHONPATH=$PWD python experiments/expert-ceiling/reach.py open_microwave 1000005 1000010 1000000
"""

from __future__ import annotations

import sys

import mujoco
import numpy as np
from scipy.optimize import least_squares

from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization
from rclip_policy.experts import make_expert
from rclip_policy.experts.ik import rotation_error

GRASP_PHASE = {"door": "reach", "knob": "reach"}


def best_error(env: KitchenPixelEnv, pos: np.ndarray, rot: np.ndarray, starts: int = 6) -> float:
    """The smallest position error (m) over bounded least-squares solves of the pose (pos, rot)."""
    m, d = env.model, env.data
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
    lo, hi = m.jnt_range[:7, 0], m.jnt_range[:7, 1]
    q_reset = d.qpos.copy()

    def residual(q: np.ndarray) -> np.ndarray:
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        return np.concatenate([d.site_xpos[site] - pos, 0.3 * rotation_error(rot, d.site_xmat[site].reshape(3, 3))])

    rng, best = np.random.default_rng(0), np.inf
    for k in range(starts):
        x0 = np.clip(q_reset[:7], lo, hi) if k == 0 else rng.uniform(lo, hi)
        best = min(best, float(np.linalg.norm(least_squares(residual, x0, bounds=(lo, hi)).fun[:3])))
    d.qpos[:] = q_reset
    mujoco.mj_kinematics(m, d)
    return best


def main() -> None:
    task, seeds = sys.argv[1], [int(s) for s in sys.argv[2:]]
    env = KitchenPixelEnv(task, image_size=16, render_observations=False,
                          randomization=ResetRandomization.with_mount_shift(0.1))
    print(f"| seed | mount offset (m) | v1 grasp: best error (m) | v2 grasp: best error (m) |\n|---|---|---|---|")
    for seed in seeds:
        errors = []
        for version in ("v1", "v2"):
            env.reset(seed=seed)
            expert = make_expert(env, version=version)
            phase = next(p for p in expert.phases if p.name == GRASP_PHASE[env.task.expert])
            pos, rot, _ = phase.target(expert)
            errors.append(best_error(env, pos, rot))
        print(f"| {seed} | {np.round(env.mount_offset, 3).tolist()} | {errors[0]:.3f} | {errors[1]:.3f} |", flush=True)
    env.close()


if __name__ == "__main__":
    main()
