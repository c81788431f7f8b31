"""How far does each frozen encoder's feature move under a visual shift, against how far it moves during a task?

For each task and reset seed the scripted expert runs in the canonical kitchen (up to the task's horizon; the
episode ends at success, as a demonstration does). ``--frames`` evenly spaced states of the episode are kept and
each is rendered canonically and under every shift: the same env is reset with the same seed and the shift, and
the recorded actions are replayed, so the simulator state is identical (checked: qpos equal bit for bit; the
visual shifts leave the state alone, ``tests/test_shifts.py``). The frames (+ masks for encoders that use them)
go through ``encoders.featurize.encode_episode``, the rule the policy pipeline feeds BC with.

Two feature spaces:

* ``img``: the encoder's image features (unit norm), as the feature cache stores them;
* ``bc``: what the BC policy's first layer sees, image and instruction features (frame-dependent for
  Robotic-CLIP, so a shift moves them too) standardised per dimension with ``BCPolicy.set_normalisation``
  fitted on the task's canonical kept frames (a proxy for the demos). The LIV head the pipeline puts before it (a
  residual MLP that starts at the identity, 500 steps) is left out: its effect is not measured here.

Per (encoder, shift), over episodes (every task x seed; the ratios: median, the rest: mean):

* ``cos``: cosine distance between the canonical and the shifted image features of the same state;
* ``ratio_img`` / ``ratio_bc``: the mean L2 displacement of a state's features over the distance between the
  episode's first and last canonical frame (the within-episode path the policy reads progress from);
* ``ratio_bc_rms``: the same displacement over the RMS distance of the canonical frames to their mean;
* ``nn_img`` / ``nn_bc``: the fraction of shifted frames whose nearest canonical frame of the same episode is the
  right one within +-1 kept frame (``nn_chance``: a random pick).

A control without rendering, ``roll 2px`` (``--roll``): the canonical frames and masks translated 2 pixels
sideways (``np.roll``, wrapping around): how much of a shift's displacement a plain image translation of that size
explains (``camera=0.01`` turns the view by 1 degree, ~3 pixels of the 128-pixel, 45-degree frame).

The reference row ``other seed`` puts another canonical episode of the same task (its frame at the same kept
index) in place of the shifted one: the variation between episodes that the policy is trained across (mount
+-``--mount-shift``, arm noise).

    nice -n 5 python experiments/shift-feature-drift/drift.py                      # ~2.5 min on 2 shared cores
    python experiments/shift-feature-drift/drift.py --tasks open_microwave --seeds 1 --frames 6 --shifts camera=0.01
"""

from __future__ import annotations

import argparse
import csv
import time
from dataclasses import dataclass
from pathlib import Path

from rclip_policy import gl  # noqa: F401  - sets MUJOCO_GL before mujoco is imported

import torch

from rclip_policy.common.errors import MissingWeightsError, UnknownNameError
from rclip_policy.common.rows import KITCHEN_BASELINES
from rclip_policy.common.seeds import EVAL_SEED_OFFSET, eval_seeds
from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization  # noqa: F401 - used by the tests
from rclip_policy.envs.tasks import task_names
from rclip_policy.pipeline.config import KitchenRunConfig
# the design is the invariance gate's (rclip-bench encoders gates): its views and statistics, re-exported here
from rclip_policy.pretrain.expert_views import (CANON, Views, ViewsConfig, collect_views, episode_views,  # noqa: F401
                                                kept_steps, roll_label)
from rclip_policy.pretrain.invariance import (OTHER, aggregate, bc_normalisation, cosine_distance,  # noqa: F401
                                              episode_features, nn_chance, nn_hits, per_episode_metrics, ratio,
                                              rms_spread)
from rclip_policy.pipeline.encoder_source import build_run_encoder, check_local_weights, encoder_label

__all__ = ["DriftConfig", "Views", "kept_steps", "episode_views", "cosine_distance", "bc_normalisation",
           "ratio", "rms_spread", "nn_hits", "nn_chance", "drift_rows", "aggregate", "roll_label", "main"]

SHIFTS = ("camera=0.003", "camera=0.01", "camera=0.05", "texture=0.15", "texture=0.5", "light=0.3", "light=0.6",
          "distractor=0.05")
ENCODERS = ("clip", "alpha", "robotic", "robotic-notriplet")
HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class DriftConfig(ViewsConfig):
    """What to measure (defaults: the ±10 cm sweep's demos, whose seed-0 policies collapsed under the shifts);
    the views are ``pretrain.expert_views.ViewsConfig``'s, plus the encoders compared."""

    shifts: tuple[str, ...] = SHIFTS
    encoders: tuple[str, ...] = ENCODERS

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.encoders:
            raise ValueError("give at least one task and one encoder")
        for name in self.encoders:  # before minutes of rendering: unknown names, missing weight files
            run = KitchenRunConfig(encoder=name).encoder_choice()
            if encoder_label(run) in KITCHEN_BASELINES:
                raise ValueError(f"{name!r} has no image features; give frozen encoders ({', '.join(ENCODERS)})")
            check_local_weights(run)
        if not self.shifts and not self.roll and len(self.seeds) < 2:
            raise ValueError("nothing to compare: give --shifts, or --seeds >= 2 for the 'other seed' row")


def drift_rows(encoder_name: str, feats: list[tuple[Views, dict]], shifts: tuple[str, ...]) -> list[dict]:
    """CSV rows of one encoder: per task and over all tasks (``task = all``), per view label in ``shifts``
    (``DriftConfig.views``) and ``OTHER``."""
    per = per_episode_metrics(feats, shifts)
    tasks = list(dict.fromkeys(v.task for v, _ in feats))
    rows = []
    for shift in (*shifts, OTHER):
        for task in (*tasks, "all"):
            ms = [m for (t, s), v in per.items() if s == shift and task in (t, "all") for m in v]
            if ms:
                rows.append({"encoder": encoder_name, "shift": shift, "task": task, "n": len(ms), **aggregate(ms)})
    return rows


def markdown(rows: list[dict]) -> str:
    """The over-all-tasks table: one line per encoder and shift."""
    cols = ("cos", "ratio_img", "ratio_bc", "ratio_bc_rms", "nn_img", "nn_bc")
    lines = ["| encoder | shift | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for r in rows:
        if r["task"] == "all":
            lines.append(f"| {r['encoder']} | {r['shift']} | " + " | ".join(f"{r[c]:.3f}" for c in cols) + " |")
    return "\n".join(lines)


def _parse(argv: list[str] | None) -> tuple[DriftConfig, Path]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default="all", help="comma-separated task slugs, or 'all'")
    ap.add_argument("--seeds", type=int, default=3, help="reset seeds per task: test seeds 1_000_000 + 0..N-1")
    ap.add_argument("--frames", type=int, default=DriftConfig.frames, help="kept frames per episode, evenly spaced")
    ap.add_argument("--shifts", default=";".join(SHIFTS), help="shift sets separated by ';'")
    ap.add_argument("--encoders", default=",".join(ENCODERS), help="comma-separated encoder names")
    ap.add_argument("--roll", type=int, default=DriftConfig.roll, help="also the frames moved by this many pixels")
    ap.add_argument("--mount-shift", type=float, default=DriftConfig.mount_shift, help="reset mount shift, +- m")
    ap.add_argument("--out", type=Path, default=HERE / "drift.csv", help="the CSV written")
    a = ap.parse_args(argv)
    if a.seeds < 1:
        ap.error(f"--seeds must be >= 1, got {a.seeds}")
    tasks = tuple(task_names()) if a.tasks == "all" else tuple(t.strip() for t in a.tasks.split(",") if t.strip())
    try:
        cfg = DriftConfig(tasks=tasks, seeds=tuple(eval_seeds(a.seeds)), frames=a.frames,
                          shifts=tuple(s for s in a.shifts.split(";") if s.strip()),
                          encoders=tuple(e.strip() for e in a.encoders.split(",") if e.strip()),
                          mount_shift=a.mount_shift, roll=a.roll)
    except (ValueError, UnknownNameError, MissingWeightsError) as err:
        ap.error(str(err.args[0]) if err.args else str(err))
    return cfg, a.out


def main(argv: list[str] | None = None) -> None:
    cfg, out = _parse(argv)
    torch.set_num_threads(1)  # the pipeline's default (KitchenRunConfig.threads); deterministic
    t0 = time.perf_counter()
    views = collect_views(cfg)
    t_render = time.perf_counter() - t0
    print(f"rendered {len(views)} episodes x {len(cfg.views) + 1} views in {t_render:.0f} s; lengths "
          + ", ".join(f"{v.task}/{v.seed - EVAL_SEED_OFFSET}: {v.length}{'' if v.success else ' (fail)'}"
                      for v in views))
    rows = []
    with torch.no_grad():
        for name in cfg.encoders:
            encoder = build_run_encoder(KitchenRunConfig(encoder=name).encoder_choice())
            rows += drift_rows(name, [(v, episode_features(encoder, v)) for v in views], cfg.views)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()} for r in rows)
    print(markdown(rows))
    print(f"wrote {out} ({len(rows)} rows) in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
