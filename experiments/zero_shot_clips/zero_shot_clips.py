"""Leave-one-task-out check of Robotic-CLIP-mini: Gate 3 on the held-out clips of the left-out task vs the rest.

Compares the shipped adapter with one built without a task's training clips (``rclip-bench encoders build
--exclude TASK``, output in ``<work>/exclude-TASK/weights``), on the build's held-out clips split into that
task's clips and all others. With the paper's token replacement the 12-way choice is capped at 50% and
later-closer is exactly 50% (``results/encoders.md``, Gate 3), so only the object-only choice can move; the
additive variant (``--substitution add`` for both builds, ``--baseline`` naming the all-task one) is not capped.

    rclip-bench encoders build --exclude open_microwave
    python experiments/zero_shot_clips/zero_shot_clips.py --task open_microwave \
        --weights cache/build/exclude-open_microwave/weights
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rclip_policy.encoders import build_encoder, load_encoder
from rclip_policy.pretrain.data import render_pretraining_data
from rclip_policy.pretrain.datasets import ClipSet
from rclip_policy.pretrain.gates import robotic_gates


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="open_microwave", help="the left-out task slug")
    ap.add_argument("--weights", type=Path, required=True, help="folder of the exclude build's checkpoints")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="robotic-mini checkpoint trained on every task's clips, built like the exclude build "
                         "(e.g. the same --substitution); default: the shipped robotic")
    ap.add_argument("--root", type=Path, default=Path("cache/pretrain"))
    args = ap.parse_args()
    held = ClipSet.load(render_pretraining_data(args.root, "full", progress=False).heldout_clips)
    mine = held.of_tasks([args.task])
    baseline = build_encoder("robotic") if args.baseline is None else load_encoder(args.baseline)
    encoders = {"shipped robotic" if args.baseline is None else f"robotic ({args.baseline})": baseline,
                f"robotic without {args.task}": load_encoder(args.weights / "robotic-mini.safetensors")}
    print("| adapter | clips | items | 12-way | object only | later closer |\n|---|---|---|---|---|---|")
    for name, enc in encoders.items():
        for label, keep in ((args.task, mine), ("other tasks", ~mine)):
            g = robotic_gates(enc, held.select(keep))
            print(f"| {name} | {label} | {g['n_items']} | {100 * g['choice']:.1f}% | {100 * g['object_choice']:.1f}% "
                  f"| {100 * g['later_closer']:.1f}% |", flush=True)


if __name__ == "__main__":
    main()
