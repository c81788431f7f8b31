"""Which code produced a result: the git commit of a checkout and whether tracked files differ from it.

Run records (``eval.records``) store it as one string, ``<sha>`` / ``<sha>-dirty`` / ``unknown``
(:func:`git_commit`); encoder checkpoints store ``{"commit": ..., "dirty": ...}`` (:func:`git_state`), leaving
out the shipped weights folder, which a build rewrites itself.

:func:`machine_facts` names the machine a record was made on (CPU model, core count, OS, GL backend): planning
and llvmpipe rendering are bit-reproducible on one machine but not across CPUs, so a record says which it was.
"""

from __future__ import annotations

import os
import platform
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["git_state", "git_commit", "cpu_model", "machine_facts"]


def git_state(repo_dir: str | Path = ".", exclude: Sequence[str | Path] = ()) -> dict[str, Any]:
    """``{"commit": HEAD, "dirty": tracked files differ}`` of the checkout at ``repo_dir``; both None outside git.

    ``exclude``: folders whose changes do not count (those outside ``repo_dir`` are ignored). With exclusions
    only ``repo_dir`` and below are checked, without them the whole repository."""
    root = Path(repo_dir).resolve()
    inside = [Path(p).resolve() for p in exclude if Path(p).resolve().is_relative_to(root)]
    specs = [f":(exclude){p.relative_to(root)}" for p in inside]
    pathspec = ["--", ".", *specs] if specs else []
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", *pathspec], cwd=root,
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    if head.returncode != 0 or dirty.returncode != 0:
        return {"commit": None, "dirty": None}
    return {"commit": head.stdout.strip(), "dirty": bool(dirty.stdout.strip())}


def git_commit(repo_dir: str | Path = ".") -> str:
    """The HEAD commit of ``repo_dir`` (suffixed ``-dirty`` with uncommitted changes), or ``unknown``."""
    state = git_state(repo_dir)
    if state["commit"] is None:
        return "unknown"
    return f"{state['commit']}-dirty" if state["dirty"] else state["commit"]


def cpu_model(cpuinfo: str | None = None) -> str:
    """The CPU's model name: the first ``model name`` line of ``/proc/cpuinfo`` (Linux), else ``platform``'s
    processor string, else ``unknown``. ``cpuinfo``: that file's text (tests pass their own)."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text(errors="replace")
        except OSError:
            cpuinfo = ""
    for line in cpuinfo.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() == "model name" and value.strip():
            return value.strip()
    return platform.processor() or "unknown"


def machine_facts() -> dict[str, str]:
    """``cpu`` (model), ``cpu_count`` (cores this process may use), ``os`` and ``gl`` (``MUJOCO_GL``)."""
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        usable = os.cpu_count() or 0
    return {"cpu": cpu_model(), "cpu_count": str(usable), "os": platform.platform(),
            "gl": os.environ.get("MUJOCO_GL", "unset")}
