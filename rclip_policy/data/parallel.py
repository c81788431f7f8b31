"""Demonstration episodes collected by worker processes: the same dataset as one process, sooner.

``prestage(cfg, staging, workers, ...)`` rolls the expert out for the attempt seeds in order, ``workers`` at a time
(:func:`rclip_policy.common.workers.render_pool`), each into the
staging file (or ``.failed`` marker) that ``data.demos`` writes itself, until the staged successes cover
``cfg.episodes``. ``data.demos``'s own sequential pass then packs the dataset from the staged files: an episode
depends only on its seed (``env.reset(seed)`` resets everything), so the kept seeds and their frames are those of
one process. At most ``workers - 1`` seeds beyond the last kept one are rolled out for nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from rclip_policy.common.workers import render_pool

__all__ = ["prestage"]


def prestage(cfg: Any, staging: Path, workers: int, stage_seed: Callable[[Any, Path, int], bool],
             staged: Callable[[Any, Path, int], bool | None], progress: bool = False) -> None:
    """Stage the attempt seeds of ``cfg`` (a ``DemoConfig``) over ``workers`` processes, in windows of
    ``workers`` seeds, until enough are kept or the attempts run out (``data.demos`` then reports the shortfall).

    ``stage_seed(cfg, staging, seed)`` (picklable: it runs in a worker) rolls one seed out and stages it, True when
    kept; ``staged(cfg, staging, seed)`` says what is staged already (True kept, False failed, None nothing)."""
    staging.mkdir(parents=True, exist_ok=True)
    attempts = cfg.max_attempts or 2 * cfg.episodes + 10
    seeds = list(range(cfg.first_seed, cfg.first_seed + attempts))
    kept = 0
    bar = tqdm(total=cfg.episodes, desc=f"demos {cfg.task} ({workers} workers)", disable=not progress, unit="ep")
    with bar, render_pool(workers) as pool:
        for lo in range(0, len(seeds), workers):
            if kept >= cfg.episodes:
                break
            window = seeds[lo:lo + workers]
            known = {s: staged(cfg, staging, s) for s in window}
            todo = {s: pool.submit(stage_seed, cfg, staging, s) for s, k in known.items() if k is None}
            for s in window:
                ok = known[s] if known[s] is not None else todo[s].result()
                if ok and kept < cfg.episodes:
                    kept += 1
                    bar.update(1)
