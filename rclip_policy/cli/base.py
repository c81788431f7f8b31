"""The ``rclip-bench`` app and what every command shares: the typer app, the console, clean failures, listings
that never cut names, record loading, and what the commands that run units on Ray (``sweep``, ``plan --workers``)
share: their Ray options, the unit counts and Ctrl-C message, the failure report.
in-process (``tests/test_cli.py``).

``kitchen``'s options are generated from ``KitchenRunConfig``'s field settings (``pipeline.config.settings``), so
the CLI cannot drift from the config: a new field is a new option with the same default, bound and help. Argument
checks that need no torch run first, so a typo is refused in a second or two, not after the heavy imports.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Annotated, Any, Optional, TypeVar

import typer
from rich.console import Console
from rich.table import Table

from rclip_policy.envs.tasks import TASKS, UnknownNameError, get_task

APP_HELP = (
    "Which frozen vision-language encoder gives the best robot policies? rclip-bench benchmarks CLIP, Alpha-CLIP "
    "and Robotic-CLIP (and your own encoders) as the eyes of language-conditioned policies on five MuJoCo "
    "FrankaKitchen tasks.\n\n"
    "Start with `rclip-bench tasks` and `rclip-bench encoders` (what can be run), then `rclip-bench kitchen "
    "--encoder alpha --task each --seeds 0-2` (trains and tests the policies; resumable; records under "
    "runs/records) and `rclip-bench table runs` (success tables with confidence intervals, in runs/tables). "
    "`rclip-bench compare OLD NEW` compares two sets of records, say before and after an encoder rebuild."
)

app = typer.Typer(add_completion=False, no_args_is_help=True, help=APP_HELP)
encoders_app = typer.Typer(help="List the registered encoders, or build the offline default checkpoints.")
app.add_typer(encoders_app, name="encoders")
console = Console()
T = TypeVar("T")


def _fail(message: str, code: int = 2) -> None:
    console.print(f"[bold red]error:[/] {message}")
    raise typer.Exit(code)


def expand_tasks(task: str) -> list[str]:
    """``all`` / ``each`` -> every task; otherwise one validated slug (unknown slugs list the valid ones).
    (For ``kitchen``, ``all`` trains one multi-task policy and ``each`` one policy per task.)"""
    if task in ("all", "each"):
        return list(TASKS)
    try:
        return [get_task(task).slug]
    except UnknownNameError as err:
        raise UnknownNameError(f"{err}; or 'all' / 'each' for every task") from None


def listing(header: Sequence[str], rows: Sequence[Sequence[str]], names: Collection[int] = (0,)) -> Table:
    """A rich table whose ``names`` columns (what a user types: task, encoder, weight names) never wrap; the
    other cells wrap and fold."""
    table = Table()
    for i, title in enumerate(header):
        table.add_column(title, no_wrap=i in names, overflow="fold")
    for r in rows:
        table.add_row(*r)
    return table


def print_listing(table: Table) -> None:
    """Print ``table``: fitted to the terminal on one; piped or in CI (where rich assumes 80 columns and would cut
    names to ``switch_on_lig…``), at its natural width, one line per row, so nothing is cut and rows grep."""
    if console.is_terminal:
        console.print(table)
        return
    width = Console(width=10_000).measure(table).maximum
    Console(width=max(width, 80)).print(table)


def _load(paths: Sequence[Path]) -> list:
    from rclip_policy.eval.records import RecordError, load_records  # noqa: PLC0415

    try:
        return load_records(paths)
    except RecordError as err:
        _fail(str(err), 1)
    return []  # not reached: _fail raises


# ------------------------------------------------------------- units as Ray tasks: `sweep`, `plan --workers`
ADDRESS = Annotated[Optional[str], typer.Option(  # noqa: UP045 - typer
    help="join this Ray cluster instead (e.g. ray://head:10001); --out, --data-dir, --cache-dir must then be "
         "shared folders")]
CPUS_PER_RUN = Annotated[float, typer.Option(min=0.01, help="CPUs each unit reserves")]
GPUS_PER_RUN = Annotated[float, typer.Option(min=0.0, help="GPUs each unit reserves (fractional: 0.25 = four units "
                                                           "per GPU)")]
RETRIES = Annotated[int, typer.Option(min=0, help="further tries of a unit that fails")]


def unit_line(k: int, total: int, label: str, records: Sequence[Any] | None, now: str) -> str:
    """One finished unit, for logs: ``[3/36 01:23:45Z] clip open_left_door s1: 7/20 (35%), 412 s`` (a unit of
    several tasks: one count per task, the percentage over all; the wall time is its records' longest)."""
    head = f"[{k}/{total} {now}] {label}: "
    if records is None:
        return head + "FAILED (its error is listed at the end)"
    wins = [sum(map(bool, r.outcomes)) for r in records]
    counts = [f"{w}/{len(r.outcomes)}" + (f" {r.task}" if len(records) > 1 else "") for w, r in zip(wins, records)]
    episodes = sum(len(r.outcomes) for r in records)
    secs = max(float((r.timings or {}).get("total") or 0.0) for r in records) if records else 0.0
    return head + ", ".join(counts) + f" ({100 * sum(wins) / max(1, episodes):.0f}%), {secs:.0f} s"


def run_units_cli(units: Sequence[Any], run: Callable[[Callable[[Any, Any], None] | None], T],
                  log_units: bool = False) -> T:
    """Say how many ``units`` are finished (reused) and how many run, then ``run(on_done)`` them; with
    ``log_units`` (no progress bar: a log file) ``on_done`` prints one :func:`unit_line` per finished unit. On
    Ctrl-C say what is kept and exit 130."""
    import datetime  # noqa: PLC0415

    done = sum(u.done() for u in units)
    console.print(f"{len(units)} unit(s): {done} finished earlier (reused), {len(units) - done} to run",
                  highlight=False)
    count = [0]

    def on_done(unit: Any, records: Any) -> None:
        count[0] += 1
        now = datetime.datetime.now(datetime.timezone.utc).strftime("%H:%M:%SZ")
        console.print(unit_line(count[0], len(units) - done, unit.label(), records, now), highlight=False)

    try:
        return run(on_done if log_units else None)
    except KeyboardInterrupt:
        console.print("interrupted: outstanding units cancelled; finished records are kept; rerun the same command "
                      "to resume")
        raise typer.Exit(130) from None


def fail_units(failures: Sequence[Any], n_units: int, log: Path) -> None:
    """List the failed units with their errors, write their tracebacks to ``log``, and exit 1."""
    from rclip_policy.pipeline.ray_units import write_failures  # noqa: PLC0415

    write_failures(log, failures)
    console.print(listing(("failed unit", "error"), [(f.unit.label(), f.error) for f in failures]))
    _fail(f"{len(failures)} of {n_units} unit(s) failed (tracebacks: {log}); the others finished; fix the cause "
          "and rerun the same command to run only what is missing", 1)
