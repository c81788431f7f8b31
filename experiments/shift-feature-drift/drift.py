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
from dataclasses import dataclass, field
from itertools import permutations
from pathlib import Path

from rclip_policy import gl  # noqa: F401  - sets MUJOCO_GL before mujoco is imported

import numpy as np
import torch

from rclip_policy.baselines.bc import BCConfig, BCPolicy
from rclip_policy.common.errors import MissingWeightsError, UnknownNameError
from rclip_policy.common.seeds import EVAL_SEED_OFFSET, eval_seeds
from rclip_policy.encoders.featurize import encode_episode
from rclip_policy.encoders.contract import declared
from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization
from rclip_policy.envs.render import object_geom_ids
from rclip_policy.common.rows import KITCHEN_BASELINES
from rclip_policy.envs.shifts import KettleShift, ShiftSet
from rclip_policy.envs.tasks import get_task, task_names
from rclip_policy.experts.scripted import make_expert
from rclip_policy.pipeline.config import KitchenRunConfig
from rclip_policy.pipeline.encoder_source import (build_run_encoder,
                                                   check_local_weights, encoder_label)

__all__ = ["DriftConfig", "Views", "kept_steps", "episode_views", "cosine_distance", "bc_normalisation",
           "ratio", "rms_spread", "nn_hits", "nn_chance", "drift_rows", "aggregate", "roll_label", "main"]

SHIFTS = ("camera=0.003", "camera=0.01", "camera=0.05", "texture=0.15", "texture=0.5", "light=0.3", "light=0.6",
          "distractor=0.05")
ENCODERS = ("clip", "alpha", "robotic", "robotic-notriplet")
OTHER = "other seed"  # the reference row: another canonical episode in place of the shifted one
CANON = ""  # the canonical view's key
HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class DriftConfig:
    """What to measure (defaults: the ±10 cm sweep's demos, whose seed-0 policies collapsed under the shifts)."""

    tasks: tuple[str, ...] = tuple(task_names())
    seeds: tuple[int, ...] = tuple(eval_seeds(3))
    frames: int = 10
    shifts: tuple[str, ...] = SHIFTS
    encoders: tuple[str, ...] = ENCODERS
    mount_shift: float = 0.1
    noise: float = 0.1  # the demos' expert action noise
    image_size: int = 128
    roll: int = 2  # also the canonical frames translated by this many pixels (0: not)

    def __post_init__(self) -> None:
        for t in self.tasks:
            get_task(t)  # UnknownNameError listing the tasks
        sets = [ShiftSet.parse(s) for s in self.shifts]  # errors list the valid shifts
        if any(isinstance(one, KettleShift) for s in sets for one in s.shifts):
            raise ValueError("the kettle shift changes the simulator state; this experiment compares features of "
                             "the same state (use camera, light, texture or distractor)")
        if not self.tasks or not self.encoders:
            raise ValueError("give at least one task and one encoder")
        for name in self.encoders:  # before minutes of rendering: unknown names, missing weight files
            run = KitchenRunConfig(encoder=name)
            if encoder_label(run) in KITCHEN_BASELINES:
                raise ValueError(f"{name!r} has no image features; give frozen encoders ({', '.join(ENCODERS)})")
            check_local_weights(run)
        if self.roll < 0 or self.roll >= self.image_size:
            raise ValueError(f"--roll must be 0 .. {self.image_size - 1} pixels, got {self.roll}")
        if not self.shifts and not self.roll and len(self.seeds) < 2:
            raise ValueError("nothing to compare: give --shifts, or --seeds >= 2 for the 'other seed' row")
        if self.frames < 3:
            raise ValueError(f"--frames must be >= 3 (first, last and one between), got {self.frames}")
        object.__setattr__(self, "shifts", tuple(s.label for s in sets))

    @property
    def views(self) -> tuple[str, ...]:
        """The labels of the views compared with the canonical one: the shifts, then the pixel roll."""
        return (*self.shifts, *((roll_label(self.roll),) if self.roll else ()))


def roll_label(pixels: int) -> str:
    return f"roll {pixels}px"


@dataclass
class Views:
    """One expert episode's kept states, rendered canonically (key ``CANON``) and under each shift (its label)."""

    task: str
    seed: int
    length: int
    success: bool
    steps: np.ndarray  # (K,) kept step indices, 0 .. length
    rgb: dict[str, np.ndarray] = field(default_factory=dict)  # (K, H, W, 3) uint8
    mask: dict[str, np.ndarray] = field(default_factory=dict)  # (K, H, W) uint8


def kept_steps(length: int, frames: int) -> np.ndarray:
    """``frames`` evenly spaced step indices over 0..``length`` (first and last included; fewer when short)."""
    return np.unique(np.round(np.linspace(0, length, frames)).astype(int))


def _expert_actions(env: KitchenPixelEnv, seed: int, noise: float) -> tuple[np.ndarray, bool]:
    """The expert's actions from ``env.reset(seed=seed)`` until success or the horizon (state only)."""
    env.shift = None
    env.reset(seed=seed)
    expert = make_expert(env, noise=noise, seed=seed)  # seeded as in data.demos.rollout_expert
    actions, success = [], False
    for _ in range(env.horizon):
        action = expert.act()
        _, _, terminated, truncated, info = env.step(action)
        actions.append(action)
        success = bool(info["success"])
        if terminated or truncated:
            break
    return np.stack(actions), success


def _replay(env: KitchenPixelEnv, seed: int, actions: np.ndarray, steps: np.ndarray, shift: str | None,
            geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb, mask, qpos) at ``steps`` of the episode ``actions`` replay from ``reset(seed)`` under ``shift``.
    Frames are rendered right after the step, as ``KitchenPixelEnv`` renders its observations."""
    env.shift = shift
    env.reset(seed=seed)
    rgb, mask, qpos = [], [], []
    for t in range(int(steps[-1]) + 1):
        if t > 0:
            env.step(actions[t - 1])
        if t in steps:
            rgb.append(env.renderer.rgb(env.data))
            mask.append(env.renderer.mask(env.data, geoms))
            qpos.append(env.data.qpos.copy())
    env.shift = None
    return np.stack(rgb), np.stack(mask), np.stack(qpos)


def episode_views(env: KitchenPixelEnv, seed: int, cfg: DriftConfig) -> Views:
    """The expert episode of ``seed`` and its kept states under no shift and every shift of ``cfg``."""
    actions, success = _expert_actions(env, seed, cfg.noise)
    steps = kept_steps(len(actions), cfg.frames)
    geoms = object_geom_ids(env.model, env.task.object_bodies)
    views = Views(env.task.slug, seed, len(actions), success, steps)
    views.rgb[CANON], views.mask[CANON], qpos0 = _replay(env, seed, actions, steps, None, geoms)
    for shift in cfg.shifts:
        views.rgb[shift], views.mask[shift], qpos = _replay(env, seed, actions, steps, shift, geoms)
        if not np.array_equal(qpos, qpos0):  # the premise: the same state, only its picture differs
            raise RuntimeError(f"{shift} changed the simulator state of {env.task.slug} seed {seed}")
    if cfg.roll:  # a control without rendering: the canonical frame (and mask) moved sideways, wrapping around
        label = roll_label(cfg.roll)
        views.rgb[label], views.mask[label] = (np.roll(a, cfg.roll, axis=2) for a in
                                               (views.rgb[CANON], views.mask[CANON]))
    return views


# ---- statistics (pure) -----------------------------------------------------------------------------------
def cosine_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K,) 1 - cos of matching rows of (K, D) ``a`` and ``b``."""
    num = (a * b).sum(axis=1)
    return 1.0 - num / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)


def bc_normalisation(inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) per dimension as ``BCPolicy.set_normalisation`` stores them (near-constant dims: std 1)."""
    policy = BCPolicy(inputs.shape[1], 0, proprio_dim=0)
    policy.set_normalisation(inputs, BCConfig.min_std)
    return policy.in_mean.numpy().astype(np.float64), policy.in_std.numpy().astype(np.float64)


def ratio(canon: np.ndarray, other: np.ndarray) -> float:
    """Mean L2 distance of matching rows over the distance between the first and last canonical row."""
    return float(np.linalg.norm(other - canon, axis=1).mean() / max(np.linalg.norm(canon[-1] - canon[0]), 1e-12))


def rms_spread(canon: np.ndarray) -> float:
    """RMS distance of the rows to their mean (the episode's feature spread)."""
    return float(np.sqrt(((canon - canon.mean(axis=0)) ** 2).sum(axis=1).mean()))


def nn_hits(canon: np.ndarray, other: np.ndarray, tol: int = 1) -> float:
    """Fraction of rows i of ``other`` whose nearest row of ``canon`` (L2) is within ``tol`` of i."""
    d = np.linalg.norm(other[:, None, :] - canon[None, :, :], axis=2)
    return float(np.mean(np.abs(d.argmin(axis=1) - np.arange(len(other))) <= tol))


def nn_chance(k: int, tol: int = 1) -> float:
    """``nn_hits`` of a uniformly random nearest row among ``k``."""
    i = np.arange(k)
    return float(np.mean([(np.abs(np.arange(k) - j) <= tol).mean() for j in i]))


def _metrics(img_c: np.ndarray, img_o: np.ndarray, bc_c: np.ndarray, bc_o: np.ndarray) -> dict[str, float]:
    return {"cos": float(cosine_distance(img_c, img_o).mean()), "ratio_img": ratio(img_c, img_o),
            "ratio_bc": ratio(bc_c, bc_o),
            "ratio_bc_rms": float(np.linalg.norm(bc_o - bc_c, axis=1).mean() / max(rms_spread(bc_c), 1e-12)),
            "nn_img": nn_hits(img_c, img_o), "nn_bc": nn_hits(bc_c, bc_o), "nn_chance": nn_chance(len(img_c))}


# ---- encoding and the table ------------------------------------------------------------------------------
def _features(encoder, views: Views) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """view key -> (image (K, D), image + text (K, D + D')) of one episode."""
    out = {}
    instruction = get_task(views.task).instruction
    for key, rgb in views.rgb.items():
        image, text = encode_episode(encoder, instruction, rgb, views.mask[key] if declared(encoder).needs_mask else None)
        text = np.repeat(text, len(image), axis=0) if len(text) == 1 else text
        out[key] = (image.astype(np.float64), np.concatenate([image, text], axis=1).astype(np.float64))
    return out


def drift_rows(encoder_name: str, feats: list[tuple[Views, dict]], shifts: tuple[str, ...]) -> list[dict]:
    """CSV rows of one encoder: per task and over all tasks (``task = all``), per view label in ``shifts``
    (``DriftConfig.views``) and ``OTHER``."""
    by_task: dict[str, list[tuple[Views, dict]]] = {}
    for v, f in feats:
        by_task.setdefault(v.task, []).append((v, f))
    per: dict[tuple[str, str], list[dict[str, float]]] = {}
    for task, eps in by_task.items():
        mean, std = bc_normalisation(np.concatenate([f[CANON][1] for _, f in eps]))
        z = [{k: (img, (full - mean) / std) for k, (img, full) in f.items()} for _, f in eps]
        for e in z:
            for shift in shifts:
                per.setdefault((task, shift), []).append(_metrics(e[CANON][0], e[shift][0], e[CANON][1], e[shift][1]))
        for a, b in permutations(range(len(z)), 2):
            (ia, ba), (ib, bb) = z[a][CANON], z[b][CANON]
            if len(ia) == len(ib):  # the same kept indices = the same progress through the episode
                per.setdefault((task, OTHER), []).append(_metrics(ia, ib, ba, bb))
    rows = []
    for shift in (*shifts, OTHER):
        for task in (*by_task, "all"):
            ms = [m for (t, s), v in per.items() if s == shift and task in (t, "all") for m in v]
            if ms:
                rows.append({"encoder": encoder_name, "shift": shift, "task": task, "n": len(ms), **aggregate(ms)})
    return rows


def aggregate(per_episode: list[dict[str, float]]) -> dict[str, float]:
    """Over episodes: the median of the ratios (an episode whose features hardly move during the task has a
    tiny denominator: clip on slide_cabinet gives ratios of 15-30), the mean of everything else."""
    return {k: float((np.median if k.startswith("ratio") else np.mean)([m[k] for m in per_episode]))
            for k in per_episode[0]}


def collect_views(cfg: DriftConfig) -> list[Views]:
    """Every (task, seed) episode's views (one env per task, closed after it)."""
    out = []
    for task in cfg.tasks:
        # No observation rendering while stepping: only the kept states are rendered (``_replay``).
        env = KitchenPixelEnv(task, image_size=cfg.image_size, render_observations=False,
                              randomization=ResetRandomization.with_mount_shift(cfg.mount_shift))
        try:
            out += [episode_views(env, seed, cfg) for seed in cfg.seeds]
        finally:
            env.close()
    return out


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
            encoder = build_run_encoder(KitchenRunConfig(encoder=name))
            rows += drift_rows(name, [(v, _features(encoder, v)) for v in views], cfg.views)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()} for r in rows)
    print(markdown(rows))
    print(f"wrote {out} ({len(rows)} rows) in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
