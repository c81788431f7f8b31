"""The randomised renders of a demo dataset (``kitchen --demo-shift SPEC``, ``data.demo_shift``), collected and
stored like the demos.

Render ``view`` of the demo of reset seed ``s`` is the scripted expert rolled out again from ``reset(seed=s)`` in
an env whose shift is ``view_shift(spec, task, s, view)``: the expert is state-based and seeded by ``s``, and the
shifts allowed here change only the model's visual fields and the camera, so the states and actions are the
demo's and only the pixels (and the task mask, from the moved camera) differ. Every render is checked against
its demo (:func:`check_same_motion`); a shift that moved the state would be refused there with a clear error.

Collection is resumable as the demos' is (``data.demos``): each finished render is staged atomically
(``<data_dir>/.staging/<name>/view<k>_seed<s>.npz``), several at once over the render worker pool
(``common.workers.render_pool``, ``--eval-workers`` processes), then all are packed into their own Minari dataset
beside the demos, ``<data_dir>/rclip/<demo dataset>-dshift-<spec slug>-v0``, view-major (renders of view 0 of
every demo, then view 1...). Its ``rclip.json`` holds the spec and the demo dataset's identity, so the feature
cache's key (``rollouts.feature_cache.dataset_identity``) changes with either.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from concurrent.futures import as_completed
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from rclip_policy.common.locks import entry_lock
from rclip_policy.data.demo_shift import DemoShift, view_magnitudes, view_shift
from rclip_policy.data.demos import (META_FILE, DatasetError, DemoConfig, dataset_dir, load_demos, rollout_expert,
                                     save_staged, write_minari)
from rclip_policy.data.episodes import Episode
from rclip_policy.envs.kitchen import KitchenPixelEnv

__all__ = ["RenderMismatchError", "renders_name", "renders_dir", "render_view", "check_same_motion",
           "collect_renders"]


class RenderMismatchError(DatasetError):
    """A randomised render whose states or actions are not its demo's (the shift changed the physics)."""


def renders_name(cfg: DemoConfig, spec: DemoShift) -> str:
    """The renders' dataset name: the demo dataset's, then ``-dshift-`` and the spec's slug."""
    return f"{cfg.name}-dshift-{spec.slug}"


def renders_dir(cfg: DemoConfig, spec: DemoShift, out: Path | str) -> Path:
    return Path(out) / "rclip" / f"{renders_name(cfg, spec)}-v0"


def check_same_motion(render: Episode, proprio: np.ndarray, actions: np.ndarray, what: str) -> None:
    """``RenderMismatchError`` unless ``render`` has the demo's ``proprio`` and ``actions`` (``what`` names it)."""
    same = (render.proprio.shape == proprio.shape and render.actions.shape == actions.shape
            and np.allclose(render.proprio, proprio, rtol=0, atol=1e-6) and np.array_equal(render.actions, actions))
    if not same:
        raise RenderMismatchError(
            f"{what}: the expert re-rolled under the shift did not reproduce the demo (steps {render.length} vs "
            f"{len(actions)}); the shift changed the state, so the render is not a view of the same demo. Only "
            "visual shifts (camera, light, texture) may randomise demos (docs/demo-randomisation.md)")


def render_view(env: KitchenPixelEnv, seed: int, proprio: np.ndarray, actions: np.ndarray, spec: DemoShift,
                view: int, noise: float, expert: str) -> Episode:
    """Render ``view`` of the demo of reset ``seed`` (its ``proprio`` and ``actions``, checked) in ``env``."""
    shift = view_shift(spec, env.task.slug, seed, view)
    env.shift = shift
    try:
        ep = rollout_expert(env, seed, noise, expert)
    finally:
        env.shift = None
    check_same_motion(ep, proprio, actions, f"{env.task.slug} demo seed {seed} view {view} ({shift.label})")
    return ep


def _stage_path(staging: Path, view: int, seed: int) -> Path:
    return staging / f"view{view:03d}_seed{seed:07d}.npz"


_WORKER_ENVS: dict[DemoConfig, KitchenPixelEnv] = {}


def _stage_render(cfg: DemoConfig, spec: DemoShift, staging: Path, view: int, seed: int, proprio: np.ndarray,
                  actions: np.ndarray) -> None:
    """Render one view and stage it (a worker's body; the env is kept for the next render)."""
    env = _WORKER_ENVS.get(cfg) or _WORKER_ENVS.setdefault(cfg, cfg.env())
    save_staged(_stage_path(staging, view, seed), render_view(env, seed, proprio, actions, spec, view, cfg.noise,
                                                              cfg.expert))


def _render_all(cfg: DemoConfig, spec: DemoShift, staging: Path, todo: Sequence[tuple[int, Episode]],
                workers: int, progress: bool) -> None:
    """Stage the renders ``todo`` ((view, demo) pairs) in this process or over ``workers`` render processes."""
    bar = tqdm(total=len(todo), desc=f"demo renders {cfg.task} ({workers} workers)", disable=not progress,
               unit="ep")
    with bar:
        if workers <= 1 or len(todo) <= 1:
            for view, ep in todo:
                _stage_render(cfg, spec, staging, view, ep.seed, ep.proprio, ep.actions)
                bar.update(1)
            return
        from rclip_policy.common.workers import render_pool  # noqa: PLC0415 - process pools only when asked

        with render_pool(workers) as pool:
            futures = [pool.submit(_stage_render, cfg, spec, staging, v, ep.seed, ep.proprio, ep.actions)
                       for v, ep in todo]
            for f in as_completed(futures):
                f.result()  # a render's error (a mismatch) stops the collection; the staged ones are kept
                bar.update(1)


def _load_staged(path: Path, demo: Episode) -> Episode:
    with np.load(path) as z:
        return Episode(demo.task, demo.instruction, demo.seed, **{k: z[k] for k in z.files})


def collect_renders(cfg: DemoConfig, spec: DemoShift, out: Path | str, progress: bool = True,
                    workers: int = 1) -> Path:
    """The renders of the demo dataset of ``cfg`` under ``out`` (collected first) for ``spec``: their dataset
    folder, rendered (resuming staged renders) and packed if missing. Safe to call from several processes at once
    (one renders, holding the dataset's lock; the others wait and return the same folder)."""
    if not spec.active:
        raise ValueError("collect_renders needs an active --demo-shift spec (this one randomises nothing)")
    out = Path(out)
    target = renders_dir(cfg, spec, out)
    if (target / META_FILE).exists():
        return target
    with entry_lock(target, f"demo renders {renders_name(cfg, spec)}"):
        if (target / META_FILE).exists():
            return target
        t0, clean = time.perf_counter(), dataset_dir(cfg, out)
        demos = load_demos(clean)
        staging = out / ".staging" / renders_name(cfg, spec)
        staging.mkdir(parents=True, exist_ok=True)
        items = [(v, ep) for v in range(spec.views) for ep in demos]  # view-major
        _render_all(cfg, spec, staging, [(v, ep) for v, ep in items if not _stage_path(staging, v, ep.seed).exists()],
                    workers, progress)
        renders = [_load_staged(_stage_path(staging, v, ep.seed), ep) for v, ep in items]
        meta = {"demo_shift": spec.identity(), "demo_shift_label": spec.label, "views": [v for v, _ in items],
                "magnitudes": [view_magnitudes(spec, cfg.task, ep.seed, v) for v, ep in items],
                "demo_dataset": json.loads((clean / META_FILE).read_text())}
        path = write_minari(cfg, renders, out, time.perf_counter() - t0, name=renders_name(cfg, spec),
                            extra_meta=meta)
        shutil.rmtree(staging, ignore_errors=True)
    return path
