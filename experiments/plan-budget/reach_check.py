"""Where the open-loop warm starts leave the gripper, and the oracle planner from the `reach` warm start on the
CANONICAL reset (the one the warm start was recorded on: no reset noise), to separate the reset noise from the
planner's exploration. Prints figures.

    python experiments/plan-budget/reach_check.py gaps [TASK ...]
    python experiments/plan-budget/reach_check.py canonical --noise-std 1.0 [TASK ...]
"""

from __future__ import annotations

from rclip_policy import gl  # noqa: F401  - sets MUJOCO_GL before mujoco is imported

import argparse

import mujoco
import numpy as np

from rclip_policy.common.seeds import eval_seeds
from rclip_policy.envs.kitchen import DEFAULT_MOUNT_SHIFT, KitchenPixelEnv, ResetRandomization
from rclip_policy.envs.tasks import TASKS
from rclip_policy.planning.episode import plan_episode
from rclip_policy.planning.mppi import MPPIParams
from rclip_policy.planning.rewards import OracleScorer
from rclip_policy.planning.warmstart import CANONICAL_SEED, WARM_STARTS, prior_sequence, warm_start


def _gap(env: KitchenPixelEnv) -> float:
    ids = [mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, s) for s in ("end_effector", env.task.site)]
    return float(np.linalg.norm(env.data.site_xpos[ids[0]] - env.data.site_xpos[ids[1]]))


def gaps(task: str) -> None:
    """End-effector to site after each warm start + 5 hold steps: canonical reset, then the first 3 test resets."""
    for name, rand, seeds in (("canonical", ResetRandomization.off(), [CANONICAL_SEED]),
                              ("test", ResetRandomization.with_mount_shift(DEFAULT_MOUNT_SHIFT), eval_seeds(3))):
        env = KitchenPixelEnv(task, image_size=64, randomization=rand, render_observations=False)
        for kind in WARM_STARTS:
            ws, cm = warm_start(task, image_size=64, kind=kind), []
            for s in seeds:
                env.reset(seed=s)
                for a in ws.sequence(len(ws.approach) + 5):
                    env.step(a)
                cm.append(f"{100 * _gap(env):.1f}")
            print(f"{task:16s} {kind:8s} {name:9s} reset(s): {', '.join(cm)} cm", flush=True)
        env.close()


def canonical(task: str, noise_std: float) -> None:
    """One 50-step oracle episode (16 x 12) from the reach warm start on the canonical reset."""
    env = KitchenPixelEnv(task, image_size=64, horizon=50, randomization=ResetRandomization.off(),
                          render_observations=False)
    params = MPPIParams(16, 12, 1, 5.0, noise_std, (0.25, 0.8, 0.0))
    prior = prior_sequence(task, 50, image_size=64, kind="reach")
    o = plan_episode(env, CANONICAL_SEED, 50, prior, OracleScorer(0.98), params, np.random.default_rng([0, 0]))
    print(f"{task}: noise {noise_std}: success {o.success} after {o.length} steps, final joint distance "
          f"{o.distance:.3f} ({o.seconds:.0f} s)", flush=True)
    env.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("gaps", "canonical"))
    ap.add_argument("tasks", nargs="*", default=list(TASKS))
    ap.add_argument("--noise-std", type=float, default=1.0)
    args = ap.parse_args()
    for task in args.tasks:
        gaps(task) if args.what == "gaps" else canonical(task, args.noise_std)


if __name__ == "__main__":
    main()
