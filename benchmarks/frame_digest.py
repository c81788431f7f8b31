"""Digest of rendered frames and masks: the pixel-identity check for rendering changes. Prints figures; not a test.

Runs ``--steps`` seeded random steps in each task's env (plus one shifted env) and prints one SHA-256 per task over
every frame and mask, byte for byte. Run it under two commits (``PYTHONPATH=<worktree of the old commit>``) or two
settings (``LP_NUM_THREADS=1`` / ``2``): equal digests mean the same pixels.

    python benchmarks/frame_digest.py [--steps 30] [--size 128]
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.envs.tasks import task_names


def digest(task: str, size: int, steps: int, shift: str | None = None) -> str:
    """SHA-256 over the pixels and masks of a reset and ``steps`` random steps of ``task``."""
    env = KitchenPixelEnv(task, image_size=size, horizon=10**6, shift=shift)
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
    args = ap.parse_args()
    for task in task_names():
        print(f"{task:20s} {digest(task, args.size, args.steps)}")
    print(f"{'open_microwave+shift':20s} {digest('open_microwave', args.size, args.steps, 'camera=0.05,light=0.5,texture=0.5,distractor=0.05')}")


if __name__ == "__main__":
    main()
