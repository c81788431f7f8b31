"""The one loop over pending units, shared by ``run_kitchen``, ``plan_kitchen`` and ``evaluate_runs``.

``run_pending(units, files, work, ...)``: every unit names the record files it writes (``files(unit)``); files
that exist and read are finished and skipped (a damaged one counts as not finished and is redone); the rest run
with the torch thread count set for the loop's duration, one unit at a time (``work(unit, todo, status)`` yields
``(path, record)`` pairs); each record gets the provenance of this call (git commit, versions and machine) and
is written atomically the moment it is yielded, so Ctrl-C or a crash keeps every finished one.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, TypeVar

import torch
from tqdm.auto import tqdm

from rclip_policy.eval.records import RunRecord, collect_versions, finished, git_commit, write_record

__all__ = ["finished", "run_pending"]

U = TypeVar("U")
_REPO_ROOT = Path(__file__).resolve().parents[2]
Work = Callable[[Any, list[Path], Callable[[str], None]], Iterable[tuple[Path, RunRecord]]]


def run_pending(units: Sequence[U], files: Callable[[U], Sequence[Path]], work: Work, *, threads: int,
                start: Callable[[], None] | None = None, close: Callable[[], None] | None = None,
                progress: bool = False, desc: str = "units") -> dict[Path, RunRecord]:
    """Run the units of ``units`` whose files are not all finished; returns every record, finished or new, by path.

    ``start`` runs once before the first pending unit (say, building the encoder, so a missing checkpoint fails
    before any work), ``close`` once after the last (also on an error or Ctrl-C)."""
    done = {p: r for u in units for p in files(u) if (r := finished(p)) is not None}
    pending = [u for u in units if any(p not in done for p in files(u))]
    if not pending:
        return done
    commit, versions = git_commit(_REPO_ROOT), collect_versions()
    old_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        if start is not None:
            start()
        with tqdm(pending, desc=desc, unit="run", disable=not progress) as bar:
            for unit in bar:
                todo = [p for p in files(unit) if p not in done]
                for path, rec in work(unit, todo, bar.set_postfix_str):
                    rec = replace(rec, commit=commit, versions=versions)
                    write_record(path, rec)
                    done[path] = rec
    finally:  # finished records are on disk already; only what the units share needs closing
        if close is not None:
            close()
        torch.set_num_threads(old_threads)
    return done
