"""The README's quick start, an old commit against this tree in one run: its phases, the per-step cost and
bench_envs.py's rate, printed as ratios (new / old). Prints figures; not a test.

The old commit is checked out as a temporary ``git worktree`` and run with ``PYTHONPATH`` pointing at it (the
package is installed in editable mode elsewhere, so the path decides which code runs). Each side collects its own
demos and writes its own records in a temporary folder: the phases are the record's ``timings`` (demos, encode,
LIV head, BC, validation, test) and the command's wall time; the outcomes of both sides are compared per test
seed (the same pixels and protocol give the same outcomes). A shared machine's load moves absolute times; the
ratios of one run are comparable, so the load (``os.getloadavg``) is printed before and after each side.

    python benchmarks/bench_run.py [--old main] [--steps 2000 --episodes 4 --val-episodes 2 --demos 5]
    python benchmarks/bench_run.py --full        # the quick start's own budget (~8 min a side on 2 idle cores)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PHASES = ("demos", "encode", "liv", "bc", "val_eval", "test_eval", "total")

# Seconds per rendered step (RGB + mask, RGB only) of one env at 128 px, run inside each tree.
STEP_COST = """
import time, numpy as np
from rclip_policy.envs.kitchen import KitchenPixelEnv
out = {}
for key, mask in (("step_rgb_mask", True), ("step_rgb", False)):
    env = KitchenPixelEnv("open_microwave", image_size=128, horizon=10**6, render_mask=mask)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(STEPS):
        env.step(rng.uniform(-0.3, 0.3, 9).astype(np.float32))
    out[key] = (time.perf_counter() - t0) / STEPS
    env.close()
print("STEP_COST", out)
"""


def _rev(rev: str) -> str:
    return subprocess.run(["git", "rev-parse", "--short", rev], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()


def _env(tree: Path) -> dict[str, str]:
    return os.environ | {"PYTHONPATH": str(tree), "PYTHONWARNINGS": "ignore"}


def _load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def step_cost(tree: Path, steps: int) -> dict[str, float]:
    """Seconds per rendered step in ``tree`` (a fresh process)."""
    out = subprocess.run([sys.executable, "-c", STEP_COST.replace("STEPS", str(steps))], env=_env(tree), cwd=tree,
                         capture_output=True, text=True, check=True).stdout
    line = next(x for x in out.splitlines() if x.startswith("STEP_COST"))
    return eval(line.split(" ", 1)[1])  # noqa: S307 - our own snippet's dict literal


def quick_start(tree: Path, work: Path, args: argparse.Namespace) -> dict[str, object]:
    """Run the quick start in ``tree`` with its own folders under ``work``; phases, wall, outcomes, peak RSS."""
    cmd = [sys.executable, "-m", "rclip_policy.cli", "kitchen", "--encoder", args.encoder, "--task", args.task,
           "--out", str(work / "runs"), "--data-dir", str(work / "demos"), "--cache-dir", str(work / "cache")]
    if not args.full:
        cmd += ["--steps", str(args.steps), "--episodes", str(args.episodes), "--val-episodes", str(args.val_episodes),
                "--demos", str(args.demos), "--eval-every", str(args.eval_every)]
    before = _load()
    t0 = time.perf_counter()
    with open(work / "log.txt", "w") as log:
        proc = subprocess.Popen(cmd, env=_env(tree), cwd=work, stdout=log, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)  # usage: this run's tree of processes (ru_maxrss: the largest)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed in {tree}:\n{(work / 'log.txt').read_text()[-3000:]}")
    (rec_file,) = (work / "runs" / "records").glob("*/record.json")
    rec = json.loads(rec_file.read_text())
    d = rec["config"]["details"]
    return {"wall": wall, "timings": rec["timings"], "outcomes": rec["outcomes"], "load": f"{before} -> {_load()}",
            "final_outcomes": d.get("final_outcomes"), "best_step": d.get("best_step"),
            "peak_rss_mb": usage.ru_maxrss / 1024}


def bench_envs_rate(tree: Path, steps: int) -> str:
    """``bench_envs.py --steps N``'s lines from ``tree`` (the machine's rate at this moment)."""
    out = subprocess.run([sys.executable, str(tree / "benchmarks" / "bench_envs.py"), "--steps", str(steps)],
                         env=_env(tree), cwd=tree, capture_output=True, text=True, check=True).stdout
    return "\n".join("  " + x for x in out.splitlines() if "steps/s" in x)


def _ratio(new: float, old: float) -> str:
    return f"{new / old:5.2f}x" if old > 0 else "   - "


def report(old: dict, new: dict, cost_old: dict, cost_new: dict) -> None:
    print(f"{'phase':16s} {'old s':>8s} {'new s':>8s} {'new/old':>8s}")
    for k in PHASES:
        a, b = float(old["timings"].get(k, 0.0)), float(new["timings"].get(k, 0.0))
        print(f"{k:16s} {a:8.1f} {b:8.1f} {_ratio(b, a):>8s}")
    print(f"{'command wall':16s} {old['wall']:8.1f} {new['wall']:8.1f} {_ratio(new['wall'], old['wall']):>8s}")
    print("(encode and liv are the same code on both sides: their ratio shows how the load moved between the sides)")
    for k in cost_old:
        print(f"{k + ' ms':16s} {1000 * cost_old[k]:8.1f} {1000 * cost_new[k]:8.1f} {_ratio(cost_new[k], cost_old[k]):>8s}")
    print(f"peak RSS of the largest process: old {old['peak_rss_mb']:.0f} MB, new {new['peak_rss_mb']:.0f} MB")
    same = old["outcomes"] == new["outcomes"] and old["final_outcomes"] == new["final_outcomes"]
    print(f"same test outcomes per seed (best and final): {same}  (old {old['outcomes']}, new {new['outcomes']})")
    print(f"load (1/5/15 min) during old: {old['load']}; during new: {new['load']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", default="main", help="the commit to compare with (a git revision)")
    ap.add_argument("--new", default=None, help="a revision to check out as the new side (default: this working "
                                                 "tree, as it is)")
    ap.add_argument("--encoder", default="robotic")
    ap.add_argument("--task", default="open_microwave")
    ap.add_argument("--full", action="store_true", help="the quick start's own budget (ignores the options below)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--eval-every", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--val-episodes", type=int, default=2)
    ap.add_argument("--demos", type=int, default=5)
    ap.add_argument("--step-cost-steps", type=int, default=40)
    ap.add_argument("--bench-envs-steps", type=int, default=40, help="0: skip bench_envs.py")
    args = ap.parse_args()
    old_rev = _rev(args.old)
    new_rev = _rev(args.new or "HEAD")
    with tempfile.TemporaryDirectory(prefix="bench_run_") as tmp:
        tmp = Path(tmp)
        old_tree, new_tree = tmp / "old-tree", (tmp / "new-tree" if args.new else ROOT)
        trees = [old_tree] + ([new_tree] if args.new else [])
        for tree, rev in zip(trees, (old_rev, new_rev)):
            subprocess.run(["git", "worktree", "add", "--detach", str(tree), rev], cwd=ROOT, check=True,
                           capture_output=True)
        try:
            print(f"old {old_rev}, new {new_rev}{'' if args.new else ' + working tree'}; cores {os.cpu_count()}")
            cost_old, cost_new = step_cost(old_tree, args.step_cost_steps), step_cost(new_tree, args.step_cost_steps)
            sides = {}
            for name, tree in (("old", old_tree), ("new", new_tree)):
                (tmp / name).mkdir()
                sides[name] = quick_start(tree, tmp / name, args)
            report(sides["old"], sides["new"], cost_old, cost_new)
            if args.bench_envs_steps:
                rate = bench_envs_rate(new_tree, args.bench_envs_steps)
                print(f"bench_envs.py --steps {args.bench_envs_steps} (new side, just after):\n{rate}")
        finally:
            for tree in trees:
                subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=False)


if __name__ == "__main__":
    main()
