"""Sanity check of the planner's machinery: the oracle-reward MPPI started from a LONGER privileged prior (the
scripted expert's approach, reach and grasp phases on the canonical reset, then hold), so that only the pull is
left to the planner. Not the protocol (its warm start stops at the approach); prints outcomes.

    python experiments/plan-budget/grasp_prior.py [--episodes 2] [--samples 16] [--noise-std 0.3] [--length 100]
        [--canonical]
"""

from __future__ import annotations

import argparse

import numpy as np

from rclip_policy.common.seeds import eval_seeds
from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization
from rclip_policy.experts.scripted import make_expert
from rclip_policy.planning.episode import plan_episode
from rclip_policy.planning.mppi import MPPIParams
from rclip_policy.planning.rewards import OracleScorer
from rclip_policy.planning.warmstart import CANONICAL_SEED, WarmStart, warm_start


def grasp_prior(task: str, last_phase: str = "pull") -> WarmStart:
    """The expert's actions until it enters ``last_phase`` (canonical reset), then the warm start's hold action."""
    env = KitchenPixelEnv(task, randomization=ResetRandomization.off(), render_observations=False)
    env.reset(seed=CANONICAL_SEED)
    expert, actions = make_expert(env, version="v1"), []  # the expert its README's figures were made with
    while expert.phase != last_phase and len(actions) < 200:
        actions.append(expert.act())
        env.step(actions[-1])
    env.close()
    hold = warm_start(task).hold.copy()
    hold[7:] = actions[-1][7:]  # keep the gripper closed
    return WarmStart(np.asarray(actions[:-1], dtype=np.float64), hold)


def _prefix_reset(env: KitchenPixelEnv, prefix: np.ndarray) -> None:
    """Make ``env.reset`` also execute ``prefix`` (so an episode starts where the prefix ends)."""
    reset = env.reset

    def prefixed(**kw):
        obs, info = reset(**kw)
        for a in prefix:
            obs, _, _, _, info = env.step(a)
        env._t = 0
        return obs, info

    env.reset = prefixed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="open_microwave")
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--noise-std", type=float, default=0.3)
    ap.add_argument("--length", type=int, default=100, help="episode steps (the prior alone takes ~44)")
    ap.add_argument("--canonical", action="store_true", help="test on the canonical reset (the prior's own)")
    ap.add_argument("--open-loop", action="store_true",
                    help="execute the expert prefix open loop before planning (the planner only pulls)")
    args = ap.parse_args()
    prior = grasp_prior(args.task)
    print(f"prior: {len(prior.approach)} expert steps, then hold")
    rand = ResetRandomization.off() if args.canonical else ResetRandomization()
    env = KitchenPixelEnv(args.task, render_observations=False, horizon=args.length, randomization=rand)
    params = MPPIParams(args.samples, 12, 1, 5.0, args.noise_std, (0.25, 0.8, 0.0))
    if args.open_loop:
        _prefix_reset(env, prior.approach)
        prior = WarmStart(prior.approach[:0], prior.hold)
    for seed in [CANONICAL_SEED] if args.canonical else eval_seeds(args.episodes):
        for name, scorer in (("prior alone", None), ("oracle MPPI", OracleScorer())):
            out = plan_episode(env, seed, args.length, prior.sequence(args.length), scorer, params,
                               np.random.default_rng([0, seed]))
            print(f"seed {seed} {name:12s}: success {out.success} after {out.length} steps, final joint distance "
                  f"{out.distance:.3f} ({out.seconds:.0f} s)", flush=True)
    env.close()


if __name__ == "__main__":
    main()
