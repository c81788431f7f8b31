"""Can a multi-task policy tell the five tasks apart from its inputs? Per encoder, on cached demo features.

Prints, per encoder: the cosine similarity between the five instructions' text features (mean over frames for
Robotic-CLIP, whose text features depend on the frames), and for the first frame of every demo the spread of
the image features between tasks against their spread within a task. With the same kitchen and camera for
every task, a plain CLIP image says nothing about the task at t=0; Alpha-CLIP and Robotic-CLIP see the task
object's mask. No simulator; run it after a sweep (it encodes missing datasets otherwise).

    python benchmarks/task_separation.py --encoders clip,alpha,robotic --demos 50
    python benchmarks/task_separation.py --mount-shift 0.1
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from rclip_policy.envs.kitchen import DEFAULT_MOUNT_SHIFT
from rclip_policy.envs.tasks import TASKS
from rclip_policy.pipeline import KitchenRunConfig, Session


def _rows(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float32)
    return x.reshape(-1, x.shape[-1])


def separation(feats: dict[str, list]) -> tuple[np.ndarray, float, float]:
    """(cosine matrix of the tasks' mean text features, between-task and within-task std of first frames)."""
    means = np.stack([np.concatenate([_rows(f.text) for f in fs]).mean(0) for fs in feats.values()])
    unit = means / np.linalg.norm(means, axis=1, keepdims=True)
    first = [np.stack([f.image[0] for f in fs]) for fs in feats.values()]
    between = float(np.stack([x.mean(0) for x in first]).std(0).mean())
    within = float(np.mean([x.std(0).mean() for x in first]))
    return unit @ unit.T, between, within


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encoders", default="clip,alpha,robotic")
    ap.add_argument("--demos", type=int, default=50)
    ap.add_argument("--mount-shift", type=float, default=DEFAULT_MOUNT_SHIFT)
    ap.add_argument("--data-dir", type=Path, default=Path("data/demos"))
    ap.add_argument("--cache-dir", type=Path, default=Path("cache"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    tasks = list(TASKS)
    for enc in args.encoders.split(","):
        cfg = KitchenRunConfig(encoder=enc, tasks=tuple(tasks), multitask=True, demos=args.demos,
                               mount_shift=args.mount_shift, data_dir=args.data_dir, cache_dir=args.cache_dir,
                               out=Path("runs/task_separation"))
        session = Session(cfg, progress=False)
        try:
            session.build_encoder()
            cos, between, within = separation({t: session.features(t) for t in tasks})
        finally:
            session.close()
        print(f"\n{enc}: first-frame image features, std between tasks {between:.4f} / within a task {within:.4f}")
        print("cosine of the instructions' text features:")
        print("| | " + " | ".join(tasks) + " |\n|---|" + "---|" * len(tasks))
        for t, row in zip(tasks, cos):
            print(f"| {t} | " + " | ".join(f"{c:.3f}" for c in row) + " |")


if __name__ == "__main__":
    main()
