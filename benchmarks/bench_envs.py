"""Env throughput: steps/s with rendering + masks (one env, vectorised on 2 workers) vs the raw env.step rate,
and demo-collection throughput. Prints figures; not a test.

    python benchmarks/bench_envs.py [--steps 100] [--demo-episodes 50] [--scene v1]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time

import numpy as np

from rclip_policy.data.demos import DemoConfig, collect_demos
from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.envs.scenes import DEFAULT_SCENE, scene_names
from rclip_policy.envs.vector import make_vector_env


def rate_single(task: str, size: int, steps: int, render: bool, scene: str = DEFAULT_SCENE) -> float:
    env = KitchenPixelEnv(task, image_size=size, render_observations=render, horizon=10**6, scene=scene)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(rng.uniform(-0.3, 0.3, 9).astype(np.float32))
    dt = time.perf_counter() - t0
    env.close()
    return steps / dt


def rate_vector(task: str, size: int, steps: int, n: int, scene: str = DEFAULT_SCENE) -> float:
    venv = make_vector_env(task, n, image_size=size, horizon=10**6, scene=scene)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(steps):
        venv.step(rng.uniform(-0.3, 0.3, (n, 9)).astype(np.float32))
    dt = time.perf_counter() - t0
    venv.close()
    return n * steps / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="open_microwave")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--demo-episodes", type=int, default=0, help="also time demo collection (0: skip)")
    ap.add_argument("--scene", default=DEFAULT_SCENE, choices=scene_names(), help="the scene version rendered")
    args = ap.parse_args()
    print(f"raw env.step (no rendering): {rate_single(args.task, 16, args.steps * 4, False):7.1f} steps/s")
    for size in (128, 224):
        one = rate_single(args.task, size, args.steps, True, args.scene)
        vec = rate_vector(args.task, size, args.steps, 2, args.scene)
        print(f"{size}x{size} rgb+mask: 1 env {one:6.1f} steps/s | 2 workers {vec:6.1f} steps/s | speed-up {vec / one:4.2f}x")
    if args.demo_episodes:
        out = tempfile.mkdtemp()
        cfg = DemoConfig(args.task, episodes=args.demo_episodes, image_size=128, scene=args.scene)
        t0 = time.perf_counter()
        collect_demos(cfg, out, progress=False)
        dt = time.perf_counter() - t0
        shutil.rmtree(out)
        print(f"demo collection {args.task} x{args.demo_episodes} @128px: {dt:.0f} s")


if __name__ == "__main__":
    main()
