"""Worker processes that render: how many (:func:`usable_cores`, :func:`resolve_workers`) and the pool itself
(:func:`render_pool`), shared by the parallel evaluation (:mod:`rclip_policy.rollouts.parallel`) and the parallel
demonstration collection (:mod:`rclip_policy.data.parallel`).

The pool uses ``spawn`` (an EGL context cannot cross a fork) and gives each worker one llvmpipe rasteriser thread
(``LP_NUM_THREADS=1``, set before the worker's first GL context), since the workers already run side by side.
A worker whose parent is gone (killed, so it never shut the pool down) exits by itself within seconds: a
``ProcessPoolExecutor`` worker would otherwise wait on its queue forever, holding its envs and encoder.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

__all__ = ["usable_cores", "resolve_workers", "render_pool"]


def usable_cores() -> int:
    """CPUs this process may run on (its affinity mask; ``os.cpu_count()`` where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def resolve_workers(workers: int) -> int:
    """A worker count; 0 means one per usable core."""
    return int(workers) or usable_cores()


PARENT_CHECK_SECONDS = 2.0


def _exit_with_parent(parent: int, every: float = PARENT_CHECK_SECONDS) -> None:
    """Exit this process once it is re-parented (its parent died); polled, since ``getppid`` has no event."""
    while True:
        time.sleep(every)
        if os.getppid() != parent:
            os._exit(1)  # no cleanup: nobody waits for this worker's results any more


def _init_render_worker(initializer: Callable[..., None] | None, initargs: tuple[Any, ...]) -> None:
    os.environ.setdefault("LP_NUM_THREADS", "1")
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True, name="exit-with-parent").start()
    if initializer is not None:
        initializer(*initargs)


def render_pool(workers: int, initializer: Callable[..., None] | None = None,
                initargs: tuple[Any, ...] = ()) -> ProcessPoolExecutor:
    """A ``spawn`` pool of ``workers`` processes with one rasteriser thread each; ``initializer(*initargs)`` (a
    picklable, top-level function) then runs in each worker."""
    return ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_init_render_worker,
                               initargs=(initializer, initargs))
