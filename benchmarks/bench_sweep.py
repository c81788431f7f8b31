"""Sweep speed-up: one small grid run as a Ray sweep with N workers and sequentially (one ``run_kitchen`` per
unit, in this process, one thread), each from empty folders (demos, features and records made anew); prints the
wall times, the speed-up and whether the two give identical per-episode outcomes. Prints figures; not a test.

    python benchmarks/bench_sweep.py [--workers 2] [--encoders proprio,clip] [--tasks switch_on_light,slide_cabinet]
                                     [--seeds 0-1] [--demos 5] [--steps 400] [--episodes 10] [--keep DIR]
    python benchmarks/bench_sweep.py --scenes v1,light-arm,fast ...   # the same sweep once per scene version

``--scenes A,B[,C...]`` (issue 28's throughput goal) runs the grid as a sweep once in each scene version instead,
each from empty folders, alternating A, B, ... for ``--rounds`` rounds, and prints the walls, their ratios to A,
the summed per-phase times of the records (demos, encode, bc, val_eval, test_eval) and their ratios.

Both runs use one torch / OpenMP / llvmpipe thread per unit, so the sequential run uses one core and the sweep
N. The machine's load average is printed before each run: other processes on the cores skew the figures.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "LP_NUM_THREADS"):
    os.environ[_var] = "1"  # the sequential run gets what each sweep worker gets (set before torch / Mesa load)

import argparse  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from rclip_policy.eval.records import RunRecord  # noqa: E402
from rclip_policy.pipeline import run_kitchen  # noqa: E402
from rclip_policy.pipeline.grid import axes_from_text, expand_grid  # noqa: E402
from rclip_policy.pipeline.sweep import SweepOptions, SweepUnit, plan_sweep, run_sweep  # noqa: E402


def plan(args: argparse.Namespace, root: Path, scene: str | None = None) -> list[SweepUnit]:
    """The grid's units with their folders under ``root`` (in ``scene`` when given)."""
    flags = {**({"scene": scene} if scene else {}), "encoder": args.encoders, "task": args.tasks, "seeds": args.seeds, "demos": str(args.demos),
             "episodes": str(args.episodes), "val_episodes": str(args.val_episodes), "steps": str(args.steps),
             "eval_every": str(args.eval_every), "liv_steps": str(args.liv_steps), "image_size": str(args.image_size),
             "out": str(root / "runs"), "data_dir": str(root / "demos"), "cache_dir": str(root / "cache")}
    return plan_sweep(expand_grid(axes_from_text(flags)))


def sequential(units: list[SweepUnit]) -> dict[str, RunRecord]:
    out: dict[str, RunRecord] = {}
    for u in units:
        out |= {r.run_id: r for r in run_kitchen(u.config, progress=False)}
    return out


def parallel(units: list[SweepUnit], workers: int) -> dict[str, RunRecord]:
    res = run_sweep(units, SweepOptions(workers=workers, progress=False))
    if res.failures:
        raise RuntimeError("; ".join(f"{f.unit.label()}: {f.error}" for f in res.failures))
    return res.records


def timed(label: str, fn, *a) -> tuple[float, dict[str, RunRecord]]:
    load = os.getloadavg()
    print(f"{label}: starting (load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})", flush=True)
    t0 = time.perf_counter()
    records = fn(*a)
    dt = time.perf_counter() - t0
    print(f"{label}: {dt:.1f} s for {len(records)} records", flush=True)
    return dt, records


def compare(a: dict[str, RunRecord], b: dict[str, RunRecord]) -> dict[str, bool]:
    """Which parts of the records agree between the two runs (same run ids first)."""
    same = set(a) == set(b)

    def agree(get) -> bool:
        return same and all(get(a[k]) == get(b[k]) for k in a)

    return {"run ids": same, "best-checkpoint outcomes": agree(lambda r: r.outcomes),
            "final-checkpoint outcomes": agree(lambda r: r.config["details"].get("final_outcomes")),
            "episode lengths": agree(lambda r: r.config["details"].get("episode_lengths")),
            "validation curves": agree(lambda r: r.eval_curve),
            "BC loss curves": agree(lambda r: r.config["details"].get("loss_curve"))}


PHASES = ("demos", "encode", "bc", "val_eval", "test_eval", "total")


def phases(records: dict[str, RunRecord]) -> dict[str, float]:
    """The records' per-phase seconds, summed over units (a unit's own process time, not the sweep's wall)."""
    return {p: sum(float((r.timings or {}).get(p, 0.0)) for r in records.values()) for p in PHASES}


def compare_scenes(args: argparse.Namespace, root: Path) -> None:
    """The same sweep in two or more scene versions, alternated, each from empty folders; walls, phases and their
    ratios to the first scene."""
    scenes = args.scenes.split(",")
    walls: dict[str, list[float]] = {s: [] for s in scenes}
    summed: dict[str, dict[str, float]] = {s: dict.fromkeys(PHASES, 0.0) for s in scenes}
    wins: dict[str, int] = dict.fromkeys(scenes, 0)
    for rnd in range(args.rounds):
        for scene in scenes:
            units = plan(args, root / f"{scene}-{rnd}", scene)
            dt, recs = timed(f"round {rnd}, scene {scene} ({len(units)} units, {args.workers} workers)", parallel,
                             units, args.workers)
            walls[scene].append(dt)
            summed[scene] = {p: summed[scene][p] + v for p, v in phases(recs).items()}
            wins[scene] += sum(sum(r.outcomes) for r in recs.values())
    a = scenes[0]
    wa = sum(walls[a])
    print(f"sweep wall, {args.rounds} round(s): " + ", ".join(f"{s} {sum(walls[s]):.1f} s" for s in scenes)
          + "; ratios to " + a + ": " + ", ".join(f"{s} {sum(walls[s]) / wa:.2f}" for s in scenes[1:]))
    print(f"{'phase (summed over units)':26s} " + " ".join(f"{s:>10s}" for s in scenes)
          + " " + " ".join(f"{s + '/' + a:>14s}" for s in scenes[1:]))
    for p in PHASES:
        x = summed[a][p]
        print(f"{p:26s} " + " ".join(f"{summed[s][p]:10.1f}" for s in scenes) + " "
              + " ".join(f"{(summed[s][p] / x if x else float('nan')):14.2f}" for s in scenes[1:]))
    print("successes (best checkpoint, all rounds): " + ", ".join(f"{s} {wins[s]}" for s in scenes))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--encoders", default="proprio,clip")
    ap.add_argument("--tasks", default="switch_on_light,slide_cabinet")
    ap.add_argument("--seeds", default="0-1")
    ap.add_argument("--demos", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--val-episodes", type=int, default=2)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--eval-every", type=int, default=200)
    ap.add_argument("--liv-steps", type=int, default=100)
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--keep", type=Path, default=None, help="keep both runs' folders here (default: deleted)")
    ap.add_argument("--scenes", default=None, help="A,B[,C...]: the sweep once per scene version instead (e.g. v1,light-arm,fast); ratios to A")
    ap.add_argument("--rounds", type=int, default=1, help="with --scenes: alternated rounds of A then B")
    args = ap.parse_args()
    root = Path(args.keep or tempfile.mkdtemp(prefix="bench_sweep_"))
    try:
        if args.scenes:
            print(f"{os.cpu_count()} CPUs; grid {args.encoders} x {args.tasks} x seeds {args.seeds}", flush=True)
            compare_scenes(args, root)
            return
        seq_units, par_units = plan(args, root / "sequential"), plan(args, root / "sweep")
        print(f"grid: {len(seq_units)} units ({args.encoders} x {args.tasks} x seeds {args.seeds}); "
              f"{os.cpu_count()} CPUs", flush=True)
        t_seq, seq = timed("sequential (1 process)", sequential, seq_units)
        t_par, par = timed(f"sweep ({args.workers} Ray workers)", parallel, par_units, args.workers)
        print(f"speed-up: {t_seq / t_par:.2f}x ({t_seq:.1f} s -> {t_par:.1f} s)")
        for what, ok in compare(seq, par).items():
            print(f"identical {what}: {'yes' if ok else 'NO'}")
        wins = sum(sum(r.outcomes) for r in seq.values())
        print(f"successes (best checkpoint): {wins} of {sum(len(r.outcomes) for r in seq.values())} test episodes")
        load = os.getloadavg()
        print(f"load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
