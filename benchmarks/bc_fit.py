"""How well does BC fit the demonstrations? Multi-task vs one policy per task, on cached frozen features.

No simulator: trains the LIV head + BC exactly as ``rclip-bench kitchen`` does (``pipeline.train_policy``) on
the first ``--train`` demos of each task and prints the action MSE on those demos and on the remaining ones.
Demos and features come from (or go to) the same folders as the benchmark's, so run it after a table sweep.

    python benchmarks/bc_fit.py --encoder robotic --demos 50 --train 40 --steps 20000
    python benchmarks/bc_fit.py --encoder robotic --head identity
    python benchmarks/bc_fit.py --encoder robotic --steps 100000 --single-tasks 0
    python benchmarks/bc_fit.py --encoder robotic --hidden 1024,1024 --mount-shift 0.1

Figures (2026-12-15, 2 CPU cores, robotic, seed 0) are in ``results/kitchen/README.md``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from rclip_policy.envs.kitchen import DEFAULT_MOUNT_SHIFT
from rclip_policy.envs.tasks import TASKS
from rclip_policy.pipeline import KitchenRunConfig, Session, bc_dataset, train_policy


def action_mse(policy: torch.nn.Module, head: torch.nn.Module | None, feats: Sequence) -> float:
    """Mean squared action error of ``policy`` over every step of ``feats``."""
    ds = bc_dataset(feats, head, torch.device("cpu"))
    with torch.no_grad():
        pred = policy(torch.as_tensor(ds.inputs())).numpy()
    return float(np.mean((pred - ds.actions) ** 2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encoder", default="robotic")
    ap.add_argument("--demos", type=int, default=50, help="demos per task (the benchmark's datasets)")
    ap.add_argument("--train", type=int, default=40, help="demos per task to train on; the rest are held out")
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--head", default="mlp", help="mlp, linear or identity")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hidden", default="256,256", help="BC MLP hidden widths (the benchmark's --bc-hidden)")
    ap.add_argument("--mount-shift", type=float, default=DEFAULT_MOUNT_SHIFT, help="which demo datasets (metres)")
    ap.add_argument("--single-tasks", type=int, default=2, help="also train one policy for the first N tasks")
    ap.add_argument("--data-dir", type=Path, default=Path("data/demos"))
    ap.add_argument("--cache-dir", type=Path, default=Path("cache"))
    args = ap.parse_args()
    torch.set_num_threads(1)

    tasks = list(TASKS)
    cfg = KitchenRunConfig(encoder=args.encoder, tasks=tuple(tasks), multitask=True, demos=args.demos,
                           steps=args.steps, head=args.head, liv_steps=0 if args.head == "identity" else 500,
                           bc_hidden=tuple(int(w) for w in args.hidden.split(",")), mount_shift=args.mount_shift,
                           data_dir=args.data_dir, cache_dir=args.cache_dir, out=Path("runs/bc_fit"))
    session = Session(cfg, progress=False)
    session.build_encoder()
    feats = {t: session.features(t) for t in tasks}
    train = {t: f[: args.train] for t, f in feats.items()}
    held = {t: f[args.train:] for t, f in feats.items()}

    def report(name: str, tp, which: Sequence[str]) -> None:
        policy = tp.result.load("final")
        cells = [f"{action_mse(policy, tp.head, train[t]):.4f} / {action_mse(policy, tp.head, held[t]):.4f}"
                 for t in which]
        print(f"{name:28s} " + "  ".join(f"{t}: {c}" for t, c in zip(which, cells)), flush=True)

    print(f"action MSE, train ({args.train} demos/task) / held-out ({args.demos - args.train}); {args.encoder}, "
          f"head {args.head}, BC {cfg.bc_hidden}, {args.steps} steps, seed {args.seed}, mount +-{cfg.mount_shift} m")
    t0 = time.perf_counter()
    spec = cfg.specs().training  # what kitchen trains with
    report("multi-task", train_policy([f for t in tasks for f in train[t]], spec, args.seed, cfg.device), tasks)
    for t in tasks[: args.single_tasks]:
        report(f"one policy: {t}", train_policy(train[t], spec, args.seed, cfg.device), [t])
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
