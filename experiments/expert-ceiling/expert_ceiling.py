"""The scripted expert's success per task on the benchmark's seed sets (physics only, no rendering).

Prints, per expert version, mount shift and seed set, each task's successes and the seeds that failed: the test
resets (``EVAL_SEED_OFFSET + i``, noise 0: the ceiling row), the 20 after them, the validation resets
(``VAL_SEED_OFFSET + i``, noise 0) and the demo attempts (seeds 0.., the demos' noise 0.1).

    PYTHONPATH=$PWD python experiments/expert-ceiling/expert_ceiling.py --versions v1 v2 --shifts 0.1 0.04
"""

from __future__ import annotations

import argparse
import time

from rclip_policy.common.seeds import EVAL_SEED_OFFSET, VAL_SEED_OFFSET
from rclip_policy.envs.tasks import task_names
from rclip_policy.experts import score_expert

# name -> (first seed, episodes, noise)
SEED_SETS = {
    "test": (EVAL_SEED_OFFSET, 20, 0.0),
    "test+20": (EVAL_SEED_OFFSET + 20, 20, 0.0),
    "val": (VAL_SEED_OFFSET, 20, 0.0),
    "demo": (0, 50, 0.1),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--versions", nargs="+", default=["v1", "v2"])
    ap.add_argument("--shifts", nargs="+", type=float, default=[0.1, 0.04])
    ap.add_argument("--sets", nargs="+", default=list(SEED_SETS), choices=list(SEED_SETS))
    ap.add_argument("--tasks", nargs="+", default=task_names())
    args = ap.parse_args()
    print("| version | shift | seeds | " + " | ".join(args.tasks) + " | failed seeds |")
    print("|---|---|---|" + "---|" * len(args.tasks) + "---|")
    for version in args.versions:
        for shift in args.shifts:
            for name in args.sets:
                first, n, noise = SEED_SETS[name]
                t0 = time.perf_counter()
                scores = [score_expert(t, n, noise, first, mount_shift=shift, version=version) for t in args.tasks]
                cells = [f"{s.successes}/{s.episodes}" for s in scores]
                failed = "; ".join(f"{s.task}: {', '.join(map(str, s.failed))}" for s in scores if s.failed) or "-"
                print(f"| {version} | {shift:g} | {name} (noise {noise:g}) | " + " | ".join(cells) +
                      f" | {failed} |  <!-- {time.perf_counter() - t0:.0f} s -->", flush=True)


if __name__ == "__main__":
    main()
