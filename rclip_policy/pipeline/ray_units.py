"""``run_units``: units of work as Ray tasks, each one call of a picklable ``body(config) -> list[RunRecord]``.

The engine behind ``rclip-bench sweep`` (kitchen units, ``pipeline.sweep``) and ``rclip-bench plan --workers``
(planning units, ``planning.parallel``). A unit (``RayUnit``) is a run resolved once in the driver (a
``ResolvedRun`` or ``ResolvedPlan`` with absolute folders: the worker gets it as it is) and the run ids of the
records its body writes under ``config.records_dir``; units whose records all exist are read back, not run, before
Ray starts (so a rerun resumes, and a finished one starts no Ray).

Ray runs locally (``address=None``: a fresh local instance with ``workers`` CPUs) or joins a cluster
(``address``: its nodes need this package installed and the config's folders on a shared file system, given as
paths valid on every node). Each unit asks for ``cpus_per_run`` CPUs and ``gpus_per_run`` (fractional) GPUs, and
its worker runs with the run's ``threads`` OpenMP / MKL / Mesa llvmpipe threads (``thread_env``; the body sets torch's
own), so N workers on N cores do not oversubscribe them.

A unit that raises is retried ``retries`` times (Ray's ``max_retries`` / ``retry_exceptions``), then reported
with its error while the others go on. Ctrl-C cancels the outstanding units; finished records are on disk.

Ray is imported here only, inside ``run_units``: nothing else in the package imports it.
"""

from __future__ import annotations

import inspect

import logging
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from rclip_policy.common.io import atomic_write_text
from rclip_policy.eval.records import RunRecord, is_done, read_record, record_path

__all__ = ["RayUnit", "FINISHED", "RETEST", "TO_RUN", "SweepOptions", "UnitFailure", "SweepResult", "run_units", "thread_env",
           "write_failures"]

_SOURCE_ROOT = Path(__file__).resolve().parents[2]  # the folder holding this rclip_policy package
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


FINISHED, RETEST, TO_RUN = "finished", "to re-test", "to run"  # RayUnit.status(), as the dry run lists them


@dataclass(frozen=True)
class RayUnit:
    """One Ray task: ``config``, what its body is called with: a run resolved once in the driver (a kitchen
    ``ResolvedRun`` or a planning ``ResolvedPlan``, narrowed to the unit, with absolute folders; picklable, so the
    worker resolves nothing again), and the run ids of the records it writes under ``config.records_dir``."""

    config: Any
    run_ids: tuple[str, ...]

    def label(self) -> str:
        """What the progress bar, Ray and the failure report call the unit."""
        return ", ".join(self.run_ids)

    def records_dir(self) -> Path:
        """Where the unit's records go."""
        return self.config.records_dir

    def threads(self) -> int:
        """OpenMP / MKL / llvmpipe threads of the unit's worker (``thread_env``): the run's own."""
        return self.config.specs.threads

    def trained(self) -> bool:
        """Whether all the unit's records exist (and are valid)."""
        return all(is_done(self.records_dir(), rid) for rid in self.run_ids)

    def owes(self) -> bool:
        """Whether a unit whose records exist still owes files beside them (here never; a sweep unit's shifted
        re-tests override this)."""
        return False

    def status(self) -> str:
        """``FINISHED``, ``RETEST`` (records exist, something it owes does not: it runs without training again) or
        ``TO_RUN``; reads the unit's files once (callers that need it twice keep the answer)."""
        if not self.trained():
            return TO_RUN
        return RETEST if self.owes() else FINISHED

    def done(self) -> bool:
        """Whether nothing of the unit is left to run."""
        return self.status() == FINISHED

    def retest(self) -> bool:
        """Whether the unit's records exist but something it owes does not."""
        return self.status() == RETEST


@dataclass(frozen=True)
class SweepOptions:
    """How the units run (not what they compute: nothing here changes a record).

    Attributes:
        workers: CPUs of the local Ray instance, i.e. units side by side (None: every core); ignored with
            ``address``.
        address: a Ray cluster to join (``ray://host:10001`` or ``host:6379``); None: a fresh local instance.
        cpus_per_run: CPUs each unit reserves.
        gpus_per_run: GPUs each unit reserves (fractional: 0.25 fits four units on a GPU).
        retries: further tries of a unit that raised or whose worker died.
        progress: one progress bar over the units (with ETA).
    """

    workers: int | None = None
    address: str | None = None
    cpus_per_run: float = 1.0
    gpus_per_run: float = 0.0
    retries: int = 1
    progress: bool = True

    def check(self) -> None:
        """ValueError saying which option is out of range."""
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if not self.cpus_per_run > 0:
            raise ValueError(f"cpus_per_run must be > 0, got {self.cpus_per_run}")
        if not self.gpus_per_run >= 0:
            raise ValueError(f"gpus_per_run must be >= 0, got {self.gpus_per_run}")
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")
        if self.address is None and self.cpus_per_run > (self.workers or _cores()):
            raise ValueError(f"cpus_per_run {self.cpus_per_run:g} is more than the local Ray instance's "
                             f"{self.workers or _cores()} CPUs (--workers); no unit could start")


@dataclass(frozen=True)
class UnitFailure:
    """A unit that failed on every try: ``error`` is its exception in one line, ``details`` the full text."""

    unit: RayUnit
    error: str
    details: str


@dataclass
class SweepResult:
    """Records by run id (finished earlier or now), the run ids that were finished before, those of units that
    were trained before and ran again only for what they still owed (``RayUnit.retest``), and the failures."""

    records: dict[str, RunRecord] = field(default_factory=dict)
    reused: set[str] = field(default_factory=set)
    retested: set[str] = field(default_factory=set)
    failures: list[UnitFailure] = field(default_factory=list)


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def thread_env(threads: int) -> dict[str, str]:
    """Environment of a worker with ``threads`` threads for OpenMP, MKL, OpenBLAS and Mesa's llvmpipe rasteriser
    (torch's own count is set by the unit's body, e.g. ``run_kitchen``, from ``config.threads``)."""
    n = str(threads)
    return {"OMP_NUM_THREADS": n, "MKL_NUM_THREADS": n, "OPENBLAS_NUM_THREADS": n, "LP_NUM_THREADS": n}


def _start_ray(ray: Any, options: SweepOptions) -> bool:
    """Start (or join) Ray unless this process already has; returns whether this call started it."""
    if ray.is_initialized():
        return False
    quiet = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
    if options.address is None:  # "local": a fresh instance, never someone's `ray start` cluster on this machine
        ray.init(address="local", num_cpus=options.workers or _cores(), object_store_memory=200 * 2**20, **quiet)
    else:
        quiet.pop("include_dashboard")
        ray.init(address=options.address, **quiet)
    return True


def _task_options(threads: int, options: SweepOptions) -> dict[str, Any]:
    env = thread_env(threads)
    if options.address is None:  # local workers import this very package (a checkout may shadow an install)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_SOURCE_ROOT), os.environ.get("PYTHONPATH")) if p)
    return {"num_cpus": options.cpus_per_run, "num_gpus": options.gpus_per_run, "max_retries": options.retries,
            "retry_exceptions": True, "runtime_env": {"env_vars": env}}


def _failure(unit: RayUnit, err: Exception) -> UnitFailure:
    cause = getattr(err, "cause", None) or err  # RayTaskError wraps the unit's own exception
    lines = str(cause).strip().splitlines() or [""]
    return UnitFailure(unit, f"{type(cause).__name__}: {lines[0]}", _ANSI.sub("", str(err)))  # Ray colours it


def _finished(units: Sequence[RayUnit], result: SweepResult) -> list[RayUnit]:
    """Read the finished units' records into ``result``; returns the others."""
    todo = []
    for u in units:
        status = u.status()
        if status == FINISHED:
            result.records |= {rid: read_record(record_path(u.records_dir(), rid)) for rid in u.run_ids}
            result.reused |= set(u.run_ids)
        else:
            todo.append(u)
            if status == RETEST:
                result.retested |= set(u.run_ids)
    return todo


def run_units(units: Sequence[RayUnit], body: Callable[[Any], list[RunRecord]],
              options: SweepOptions = SweepOptions(),
              on_done: Callable[[RayUnit, list[RunRecord] | None], None] | None = None,
              desc: str = "units") -> SweepResult:
    """Run ``body(unit.config)`` as a Ray task for each unit that is not finished; returns every unit's records and
    the failures. ``body`` is a module-level function (Ray pickles it by name for the workers; ``ray.remote``
    refuses a ``functools.partial``): whatever else it needs travels in the unit's config.

    ``on_done(unit, records or None)`` is called as each unit finishes (None: it failed). KeyboardInterrupt
    cancels the outstanding units and propagates (finished records are on disk already)."""
    options.check()
    if not inspect.isfunction(body):
        raise TypeError(f"run_units needs a module-level function as the unit body, not {type(body).__name__}; "
                        "put what it needs in the unit's config")
    result = SweepResult()
    todo = _finished(units, result)
    if not todo:
        return result
    import ray  # noqa: PLC0415 - only running units needs Ray

    owns = _start_ray(ray, options)
    remote = ray.remote(body)
    refs = {remote.options(name=u.label(), **_task_options(u.threads(), options)).remote(u.config): u
            for u in todo}
    bar = tqdm(total=len(refs), desc=desc, unit="unit", disable=not options.progress)
    try:
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=1.0)  # a timeout keeps Ctrl-C responsive
            for ref in ready:
                unit = refs.pop(ref)
                try:
                    records = ray.get(ref)
                except ray.exceptions.RayError as err:  # the unit raised on every try, or its worker died
                    result.failures.append(_failure(unit, err))
                    records = None
                else:
                    result.records |= {r.run_id: r for r in records}
                if on_done is not None:
                    on_done(unit, records)
                bar.update(1)
                bar.set_postfix_str(f"{len(result.failures)} failed" if result.failures else unit.label())
    except KeyboardInterrupt:
        for ref in refs:
            ray.cancel(ref)
        raise
    finally:
        bar.close()
        if owns:
            ray.shutdown()
    return result


def write_failures(path: Path, failures: Sequence[UnitFailure]) -> Path:
    """Write the failed units with their full error text (tracebacks) to ``path``; returns it."""
    text = "\n\n".join(f"== {f.unit.label()} (run ids: {', '.join(f.unit.run_ids)})\n{f.details}" for f in failures)
    return atomic_write_text(path, text + "\n")
