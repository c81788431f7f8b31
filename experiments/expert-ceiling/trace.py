"""Where an expert episode stalls: per phase, the steps spent, the position error left to the phase's target when
it ended, and the arm joints within 0.05 rad of a limit (0-based; 5 is the wrist's joint 6), at +-10 cm.

    PYTHONPATH=$PWD python experiments/expert-ceiling/trace.py turn_on_stove v1 1000001 1000003
"""

from __future__ import annotations

import sys

import numpy as np

from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization
from rclip_policy.experts import make_expert


def trace(env: KitchenPixelEnv, version: str, seed: int) -> str:
    env.reset(seed=seed)
    expert = make_expert(env, version=version)
    lo, hi = env.model.jnt_range[:7, 0], env.model.jnt_range[:7, 1]
    spans, info = [], {"success": False}
    for t in range(env.horizon):
        action = expert.act()
        pos, _, _ = expert.phases[expert.k].target(expert)
        q = env.data.qpos[:7]
        at_limit = [i for i in range(7) if min(q[i] - lo[i], hi[i] - q[i]) < 0.05]
        err = float(np.linalg.norm(pos - expert.ik.pos))
        if spans and spans[-1][0] == expert.phase:
            spans[-1][1:] = [spans[-1][1] + 1, err, at_limit]
        else:
            spans.append([expert.phase, 1, err, at_limit])
        *_, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    phases = ", ".join(f"{p} {n} steps (err {e:.3f} m, limits {lim})" for p, n, e, lim in spans)
    return f"{seed} {version}: {'success' if info['success'] else 'FAIL'} -- {phases}"


def main() -> None:
    task, version, seeds = sys.argv[1], sys.argv[2], [int(s) for s in sys.argv[3:]]
    env = KitchenPixelEnv(task, image_size=16, render_observations=False,
                          randomization=ResetRandomization.with_mount_shift(0.1))
    for seed in seeds:
        print(trace(env, version, seed), flush=True)
    env.close()


if __name__ == "__main__":
    main()
