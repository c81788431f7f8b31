"""Does a policy look? Test success against the size of the episode's robot-mount shift, per encoder.

A blind policy replays the demonstrated motion from where the robot stands, so its success should fall as the
mount moves further from where the demos started it; a policy that reads the robot's position off the pixels
should fall less. The mount shift of a test episode is a function of its reset seed only (the records keep the
seeds' order), so this script recomputes it with state-only resets (no rendering) and bins the recorded outcomes.
Every task and encoder uses the same test seeds, hence the same few shifts: the Spearman p-value treats episodes
as independent and is optimistic.

    python experiments/mount_offsets/mount_offsets.py runs/table_m10
    python experiments/mount_offsets/mount_offsets.py results/kitchen-per-task/records.jsonl --edges 0,2,4,6
    python experiments/mount_offsets/mount_offsets.py runs/table_m10 --checkpoint final
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import stats

from rclip_policy.envs.kitchen import DEFAULT_MOUNT_SHIFT, KitchenPixelEnv, ResetRandomization
from rclip_policy.eval.records import load_records
from rclip_policy.rollouts.rollout import eval_seeds
from rclip_policy.eval.tables import final_checkpoint_records


def mount_offsets(task: str, mount_shift: float, n: int) -> np.ndarray:
    """(n,) |mount shift| (m) of the first ``n`` test episodes of ``task``."""
    env = KitchenPixelEnv(task, image_size=16, render_observations=False, render_mask=False,
                          randomization=ResetRandomization.with_mount_shift(mount_shift))
    try:
        out = []
        for seed in eval_seeds(n):
            env.reset(seed=seed)
            out.append(float(np.linalg.norm(env.mount_offset)))
        return np.asarray(out)
    finally:
        env.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("records", nargs="+", type=Path, help="run folders or records.jsonl bundles")
    ap.add_argument("--edges", default="0,4,8,15", help="bin edges of |mount shift| in cm")
    ap.add_argument("--checkpoint", choices=("best", "final"), default="best")
    args = ap.parse_args()
    edges = [float(e) / 100 for e in args.edges.split(",")]

    cache: dict[tuple[str, float, int], np.ndarray] = {}
    by_enc: dict[str, list[tuple[float, bool]]] = defaultdict(list)
    records = load_records(args.records)
    for r in final_checkpoint_records(records) if args.checkpoint == "final" else records:
        shift = float(r.config.get("mount_shift", DEFAULT_MOUNT_SHIFT))
        res = r.outcomes
        key = (r.task, shift, len(res))
        if key not in cache:
            cache[key] = mount_offsets(*key)
        by_enc[r.encoder].extend(zip(cache[key], res))

    bins = list(zip(edges[:-1], edges[1:]))
    head = " | ".join(f"{100 * lo:.0f}-{100 * hi:.0f} cm" for lo, hi in bins)
    print(f"success (%) by |mount shift| ({args.checkpoint} checkpoint); n episodes in brackets\n")
    print(f"| encoder | {head} | Spearman rho (shift, success) | p |")
    print("|---|" + "---|" * (len(bins) + 2))
    for enc, pairs in sorted(by_enc.items()):
        d, ok = np.asarray([p[0] for p in pairs]), np.asarray([p[1] for p in pairs], float)
        cells = []
        for lo, hi in bins:
            sel = (d >= lo) & (d < hi)
            cells.append(f"{100 * ok[sel].mean():.1f} ({int(sel.sum())})" if sel.any() else "-")
        rho, p = stats.spearmanr(d, ok) if ok.std() > 0 else (float("nan"), float("nan"))
        print(f"| {enc} | " + " | ".join(cells) + f" | {rho:+.2f} | {p:.3f} |")


if __name__ == "__main__":
    main()
