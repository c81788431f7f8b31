"""The render pool's workers (``common.workers``): a worker whose parent was killed exits by itself."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

# a parent that starts a one-worker pool, prints the worker's pid and waits (to be killed, never shutting down)
PARENT = """
import os, sys, time
from rclip_policy.common.workers import render_pool
pool = render_pool(1)
print(pool.submit(os.getpid).result(), flush=True)
time.sleep(120)
"""


def _alive(pid: int) -> bool:
    """Running (a zombie left for a non-reaping init counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def test_a_worker_exits_when_its_parent_is_killed() -> None:
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True,
                              cwd=Path(__file__).resolve().parents[1])
    try:
        worker = int(parent.stdout.readline())
        assert _alive(worker)
        time.sleep(1.0)
        assert _alive(worker)  # a live parent keeps its worker
        os.kill(parent.pid, signal.SIGKILL)  # no shutdown: the pool's queue just goes quiet
        parent.wait(timeout=10)
        deadline = time.monotonic() + 15
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _alive(worker)
    finally:
        parent.kill()
        parent.wait(timeout=10)
