"""The ``rclip-bench`` app and what every command shares: the typer app, the console, clean failures, listings
that never cut names, record loading.
in-process (``tests/test_cli.py``).

``kitchen``'s options are generated from ``KitchenRunConfig``'s field settings (``pipeline.config.settings``), so
the CLI cannot drift from the config: a new field is a new option with the same default, bound and help. Argument
checks that need no torch run first, so a typo is refused in a second or two, not after the heavy imports.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from pathlib import Path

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


