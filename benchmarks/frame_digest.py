"""Digest of rendered frames and masks: the pixel-identity check for rendering changes. Prints figures; not a test.

Runs ``--steps`` seeded random steps in each task's env (plus one shifted env) and prints one SHA-256 per task over
every frame and mask, byte for byte. Run it under two commits (``PYTHONPATH=<worktree of the old commit>``) or two
settings (``LP_NUM_THREADS=1`` / ``2``): equal digests mean the same pixels. ``--scene`` renders another scene
version (``envs.scenes``; ``benchmarks/bench_scenes.py`` compares two).

    python benchmarks/frame_digest.py [--steps 30] [--size 128] [--scene v1]
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.envs.scenes import DEFAULT_SCENE, scene_names
from rclip_policy.envs.tasks import task_names


def digest(task: str, size: int, steps: int, shift: str | None = None, scene: str = DEFAULT_SCENE) -> str:
    """SHA-256 over the pixels and masks of a reset and ``steps`` random steps of ``task``."""
    env = KitchenPixelEnv(task, image_size=size, horizon=10**6, shift=shift, scene=scene)
    h = hashlib.sha256()
    obs, _ = env.reset(seed=7)
    rng = np.random.default_rng(0)
    for i in range(steps + 1):
        h.update(obs["pixels"].tobytes())
        h.update(obs["mask"].tobytes())
        if i < steps:
            obs = env.step(rng.uniform(-0.5, 0.5, 9).astype(np.float32))[0]
    env.close()
    return h.hexdigest()[:16]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--scene", default=DEFAULT_SCENE, choices=scene_names())
    args = ap.parse_args()
    for task in task_names():
        print(f"{task:20s} {digest(task, args.size, args.steps, scene=args.scene)}")
    shift = "camera=0.05,light=0.5,texture=0.5,distractor=0.05"
    print(f"{'open_microwave+shift':20s} {digest('open_microwave', args.size, args.steps, shift, args.scene)}")


if __name__ == "__main__":
    main()
