"""Planning cost: physics steps/s, renders/s, the share of time per part (physics, render, encode, MPPI update,
executed steps) and seconds per planning step and per 50-step episode, at the default budget and at LIV's
published 128 x 50. Prints figures; not a test (the machine is shared: quote bench_envs.py's figure beside them).

    python benchmarks/bench_plan.py [--task open_microwave] [--encoder robotic] [--steps 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from rclip_policy.common.seeds import eval_seeds
from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.pipeline.encoder_source import build_run_encoder
from rclip_policy.planning.config import PlanConfig
from rclip_policy.planning.episode import Timer, plan_episode
from rclip_policy.planning.rewards import LIVScorer, OracleScorer
from rclip_policy.planning.sim import rollout, save_state
from rclip_policy.planning.warmstart import prior_sequence

PARTS = ("physics", "render", "encode", "mppi", "execute")


def physics_rate(env: KitchenPixelEnv, steps: int = 200) -> float:
    env.reset(seed=eval_seeds(1)[0])
    state = save_state(env)
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (steps, 9))
    t0 = time.perf_counter()
    rollout(env, state, actions)
    return steps / (time.perf_counter() - t0)


def render_rate(env: KitchenPixelEnv, mask: bool, n: int = 30) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        env.renderer.rgb(env.data)
        if mask:
            env.renderer.mask(env.data, env._geoms)
    return n / (time.perf_counter() - t0)


def time_budget(env: KitchenPixelEnv, cfg: PlanConfig, scorer, steps: int) -> tuple[float, Timer]:
    """Seconds per planning step over ``steps`` planned steps of one episode, and the per-part timer."""
    prior = prior_sequence(cfg.tasks[0], 50, True, cfg.image_size, cfg.camera)
    timer = Timer()
    out = plan_episode(env, eval_seeds(1)[0], steps, prior, scorer, cfg.specs().mppi, np.random.default_rng(0), timer)
    return out.seconds / out.length, timer


def report(label: str, per_step: float, timer: Timer, length: int = 50) -> None:
    total = sum(timer.seconds.values())
    shares = " ".join(f"{p} {100 * timer.seconds.get(p, 0.0) / total:4.1f}%" for p in PARTS)
    print(f"{label:34s} {per_step:6.2f} s / planning step | {per_step * length / 60:5.1f} min / {length}-step episode"
          f" | {shares}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="open_microwave")
    ap.add_argument("--encoder", default="robotic")
    ap.add_argument("--steps", type=int, default=3, help="planned steps timed per budget (1 at 128 x 50)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    base = PlanConfig(encoder=args.encoder, tasks=(args.task,))
    encoder = build_run_encoder(base.encoder_choice())
    scorer = LIVScorer(encoder, None, "cpu")
    env = KitchenPixelEnv(args.task, horizon=10**6, render_mask=scorer.needs_mask)
    print(f"physics (env.step, no rendering): {physics_rate(env):6.1f} steps/s")
    print(f"renders: rgb {render_rate(env, False):5.1f}/s | rgb+mask {render_rate(env, True):5.1f}/s "
          f"({args.encoder} needs masks: {scorer.needs_mask})")
    for samples, horizon, steps in ((base.samples, base.horizon, args.steps), (32, 12, args.steps), (128, 50, 1)):
        cfg = PlanConfig(encoder=args.encoder, tasks=(args.task,), samples=samples, horizon=horizon)
        per_step, timer = time_budget(env, cfg, scorer, steps)
        report(f"{args.encoder} LIV {samples} x {horizon}", per_step, timer)
    per_step, timer = time_budget(env, base, OracleScorer(), args.steps)
    report(f"oracle {base.samples} x {base.horizon}", per_step, timer)
    env.close()


if __name__ == "__main__":
    main()
