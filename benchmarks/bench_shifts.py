"""Render cost per frame under each visual shift (``envs.shifts``) vs the canonical kitchen: RGB frame and
segmentation mask of one env step, plus the reset (where a shift is applied). Prints figures; not a test.

    python benchmarks/bench_shifts.py [--size 128] [--steps 40] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.envs.shifts import SHIFTS


def per_frame(env: KitchenPixelEnv, steps: int) -> tuple[float, float, float]:
    """(reset, RGB, mask) seconds: one reset, then the mean over ``steps`` steps of each render pass."""
    t0 = time.perf_counter()
    env.reset(seed=1_000_000)
    reset = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    rgb = mask = 0.0
    for _ in range(steps):
        env.step(rng.uniform(-0.3, 0.3, 9).astype(np.float32))  # render_observations=False: physics only
        t0 = time.perf_counter()
        env.renderer.rgb(env.data)
        t1 = time.perf_counter()
        env.renderer.mask(env.data, env._geoms)
        rgb, mask = rgb + t1 - t0, mask + time.perf_counter() - t1
    return reset, rgb / steps, mask / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="open_microwave")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3, help="best of this many runs per shift (shared CPUs)")
    args = ap.parse_args()
    env = KitchenPixelEnv(args.task, image_size=args.size, render_observations=False, horizon=10**6)
    shifts = [None] + [f"{n}={c.default:g}" for n, c in SHIFTS.items()]
    print(f"{args.task}, {args.size} px, {args.steps} steps, best of {args.repeats}")
    print(f"{'shift':<18} {'reset ms':>9} {'rgb ms':>8} {'mask ms':>8} {'rgb+mask vs canonical':>22}")
    base = None
    for shift in shifts:
        env.shift = shift
        best = min((per_frame(env, args.steps) for _ in range(args.repeats)), key=lambda t: t[1] + t[2])
        total = best[1] + best[2]
        base = total if base is None else base
        print(f"{shift or 'canonical':<18} {1e3 * best[0]:9.1f} {1e3 * best[1]:8.1f} {1e3 * best[2]:8.1f} "
              f"{total / base:21.2f}x")
    env.close()


if __name__ == "__main__":
    main()
