"""Demonstration episodes collected by worker processes: the same dataset as one process, sooner.

``prestage(cfg, staging, workers, ...)`` rolls the expert out for the attempt seeds in order, ``workers`` at a time
(a ``concurrent.futures.ProcessPoolExecutor``, ``spawn``: an EGL context cannot cross a fork), each into the
staging file (or ``.failed`` marker) that ``data.demos`` writes itself, until the staged successes cover
``cfg.episodes``. ``data.demos``'s own sequential pass then packs the dataset from the staged files: an episode
depends only on its seed (``env.reset(seed)`` resets everything), so the kept seeds and their frames are those of
one process. At most ``workers - 1`` seeds beyond the last kept one are rolled out for nothing.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

__all__ = ["prestage"]

def _init_worker() -> None:
    os.environ.setdefault("LP_NUM_THREADS", "1")  # one rasteriser thread per worker: they run side by side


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
    with bar, ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_init_worker) as pool:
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
