"""The ``rclip-bench`` app and what every command shares: the typer app, the console, clean failures, listings
that never cut names, record loading, and what the commands that run units on Ray (``sweep``, ``plan --workers``)
share: their Ray options, the unit counts and Ctrl-C message, the failure report. Tested in-process
(``tests/test_cli.py``).

Failures are one line on stderr (``error: ...``) with one exit-code convention for every command (docs/cli.md):
0 done; 1 the inputs or the work failed (missing or corrupt weights, records or datasets; failed units); 2 the
command line is wrong (unknown name, bad or conflicting values: click's usage errors too); 130 interrupted
(finished work is kept). Output: rich tables on a terminal; plain aligned columns when piped or with ``--plain``;
CSV with ``--csv``.
"""

from __future__ import annotations

import csv
import os
import sys
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Annotated, Any, NoReturn, Optional, TypeVar

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text
from typer.core import TyperGroup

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

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
# rich help (boxes) only on a terminal: piped, in CI or with RCLIP_PLAIN=1, click's plain help, wrapped at words
_RICH_HELP = sys.stdout.isatty() and not os.environ.get("RCLIP_PLAIN")
_DEFAULT_MODE = "rich" if _RICH_HELP else "plain"
OUTPUT = {"mode": _DEFAULT_MODE}  # set by the --plain / --csv options on every invocation


class OneLineErrors(TyperGroup):
    """The app's group: click's usage errors (bad option values, unknown options) become one ``error:`` line on
    stderr with exit code 2, like the commands' own refusals, instead of a usage block or a rich panel."""

    def main(self, args: Any = None, prog_name: Any = None, complete_var: Any = None, standalone_mode: bool = True,
             **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except typer.TyperException as err:  # click's (vendored by typer) usage and file errors
            path = getattr(getattr(err, "ctx", None), "command_path", None)
            hint = f" (`{path} --help` lists the options)" if path else ""
            message = err.format_message() if hasattr(err, "format_message") else str(err)
            error_line(message + hint)
            sys.exit(getattr(err, "exit_code", EXIT_USAGE))
        except typer.Abort:
            sys.exit(EXIT_INTERRUPTED)
        sys.exit(rv if isinstance(rv, int) else EXIT_OK)


app = typer.Typer(add_completion=False, no_args_is_help=True, help=APP_HELP, cls=OneLineErrors,
                  rich_markup_mode="rich" if _RICH_HELP else None)
encoders_app = typer.Typer(help="List the registered encoders, or build the offline default checkpoints.",
                           rich_markup_mode="rich" if _RICH_HELP else None)
app.add_typer(encoders_app, name="encoders")
console = Console(soft_wrap=not sys.stdout.isatty())  # piped: long lines are not wrapped at 80 columns
T = TypeVar("T")


@app.callback()
def _output_options(
    plain: Annotated[bool, typer.Option("--plain", help="plain aligned columns, no boxes or colour (the default "
                                                        "when piped)")] = False,
    csv_: Annotated[bool, typer.Option("--csv", help="listings and tables as CSV on stdout")] = False,
) -> None:
    """Output options of every command: rclip-bench [--plain | --csv] COMMAND ..."""
    OUTPUT["mode"] = "csv" if csv_ else "plain" if plain else _DEFAULT_MODE


def error_line(message: str) -> None:
    """``error: MESSAGE`` as one line on stderr (the message's own line breaks become spaces)."""
    typer.secho("error: ", fg="red", bold=True, err=True, nl=False)
    typer.echo(" ".join(message.split()), err=True)


def warn(message: str) -> None:
    """A one-line notice on stderr (deprecated spellings, settings groups): stdout stays the command's output."""
    typer.echo(f"note: {' '.join(message.split())}", err=True)


def interrupted(message: str) -> NoReturn:
    """Ctrl-C: ``interrupted: MESSAGE`` as one line on stderr (what is kept, how to resume), then exit 130."""
    typer.echo(f"interrupted: {' '.join(message.split())}", err=True)
    raise typer.Exit(130)


def _fail(message: str, code: int = EXIT_USAGE) -> None:
    error_line(message)
    raise typer.Exit(code)


EVERY_TASK, MULTI_TASK = "each", "multi"  # --task words: every task (one unit each); one multi-task policy


def expand_tasks(task: str, multi: bool = False) -> list[str]:
    """``each`` -> every task; otherwise one validated slug (unknown slugs list the valid ones). ``multi``: the
    command takes ``--task multi`` (kitchen: one multi-task policy over every task). The old ``all`` still works
    with a note: every task here, ``multi`` where the command trains one multi-task policy."""
    if task == "all":
        warn(f"`--task all` is spelled `--task {MULTI_TASK}` (one multi-task policy)" if multi else
             f"`--task all` is spelled `--task {EVERY_TASK}` (every task) in every command")
        return list(TASKS)
    if task == EVERY_TASK or (multi and task == MULTI_TASK):
        return list(TASKS)
    try:
        return [get_task(task).slug]
    except UnknownNameError as err:
        words = f"'{EVERY_TASK}' for every task" + (f", '{MULTI_TASK}' for one multi-task policy" if multi else "")
        raise UnknownNameError(f"{err}; or {words}") from None


def check_encoder_name(name: Any, baselines: Collection[str] = ()) -> None:
    """Refuse an unknown encoder name (``UnknownNameError`` listing the valid ones) from the registries alone
    (``encoders.names``: no torch, no open_clip); ``baselines``: rows the command takes besides encoders."""
    if not isinstance(name, str) or name in baselines:
        return
    from rclip_policy.encoders.names import canonical_name  # noqa: PLC0415 - light

    try:
        canonical_name(name)
    except UnknownNameError as err:
        raise UnknownNameError(f"{err}; or {', '.join(baselines)}" if baselines else str(err)) from None


def check_weight_files(spec: str | None) -> None:
    """Refuse a ``--weights`` spec whose ``file:`` parts are not on disk (``MissingWeightsError``), before the
    heavy imports: a missing file is refused in about a second, not after torch and open_clip load."""
    from rclip_policy.common.errors import CheckpointError, MissingWeightsError  # noqa: PLC0415 - light

    for part in (spec or "").split("+"):
        scheme, sep, target = part.strip().partition(":")
        if not (sep and scheme == "file"):
            continue
        if not Path(target).is_file():
            raise MissingWeightsError(f"weight file {target} does not exist (--weights {spec})")
        if not _plausible_weight_file(Path(target)):
            raise CheckpointError(f"{target}: cannot be read as weights: not a readable {Path(target).suffix[1:]} "
                                  "file (its first bytes are not that format's header); check the file or "
                                  "download it again")


def _plausible_weight_file(path: Path) -> bool:
    """A cheap look at the first bytes: a safetensors header (8-byte length, then JSON), or a PyTorch file (a zip
    archive or a pickle); other suffixes are left to the loader."""
    import zipfile  # noqa: PLC0415

    with path.open("rb") as f:
        head = f.read(9)
    if path.suffix == ".safetensors":
        return len(head) == 9 and int.from_bytes(head[:8], "little") < path.stat().st_size and head[8:] == b"{"
    if path.suffix in (".pt", ".pth", ".bin", ".ckpt"):
        return zipfile.is_zipfile(path) or head[:1] == b"\x80"
    return True


def default_out(sources: Sequence[Path], name: str) -> Path:
    """A command's output folder when ``--out`` is not given: ``RUN/<name>`` for exactly one run folder. Curated
    folders are written only when named: a table folder (it holds a ``records.jsonl`` bundle) or anything under
    ``results/`` as the source needs an explicit ``--out``."""
    from rclip_policy.eval.records import BUNDLE_NAME  # noqa: PLC0415 - light

    if len(sources) != 1 or not Path(sources[0]).is_dir():
        _fail(f"give --out: where should the output go? (the default, RUNS/{name}, needs exactly one run folder)")
    root = Path(sources[0])
    if (root / BUNDLE_NAME).is_file() or "results" in root.resolve().parts:
        _fail(f"{root} is a curated table folder: name where the output goes with --out (it is written only when "
              "named, e.g. --out runs/tables)")
    return root / name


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
    """Print ``table``: fitted to the terminal on one; piped, in CI or with ``--plain`` (where rich assumes 80
    columns and would cut names to ``switch_on_lig…``), as plain aligned columns at their natural width, one line
    per row, so nothing is cut and rows grep; with ``--csv`` as CSV."""
    mode = OUTPUT["mode"]
    if mode == "csv":
        writer = csv.writer(sys.stdout, lineterminator="\n")
        writer.writerow([str(c.header) for c in table.columns])
        for row in zip(*(c.cells for c in table.columns)):
            writer.writerow([Text.from_markup(c).plain if isinstance(c, str) else str(c) for c in row])
        return
    if mode == "rich" and console.is_terminal:
        console.print(table)
        return
    table.box, table.show_edge, table.pad_edge = None, False, False
    width = Console(width=10_000).measure(table).maximum
    Console(width=max(width, 80), no_color=True, highlight=False).print(table)


def show_markdown(text: str) -> None:
    """Markdown (a command's tables and notes): rendered on a terminal; piped or ``--plain`` as the Markdown text
    itself (pipe tables: nothing cut or wrapped); ``--csv``: its tables as CSV rows, the rest as it is."""
    mode = OUTPUT["mode"]
    if mode == "rich" and console.is_terminal:
        from rich.markdown import Markdown  # noqa: PLC0415

        console.print(Markdown(text))
        return
    if mode == "csv":
        text = "\n".join(_csv_line(line) for line in text.splitlines())
    typer.echo(text.rstrip("\n"))


def _csv_line(line: str) -> str:
    """A Markdown table row as a CSV row (the ``|---|`` separator dropped); other lines unchanged."""
    if not line.startswith("|"):
        return line
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    if all(set(c) <= set("-:") for c in cells):
        return ""
    import io  # noqa: PLC0415

    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow(cells)
    return buf.getvalue()


def _load(paths: Sequence[Path]) -> list:
    from rclip_policy.eval.records import RecordError, load_records  # noqa: PLC0415

    try:
        return load_records(paths)
    except RecordError as err:
        _fail(str(err), EXIT_FAILED)
    return []  # not reached: _fail raises


# ------------------------------------------------------------- units as Ray tasks: `sweep`, `plan --workers`
ADDRESS = Annotated[Optional[str], typer.Option(  # noqa: UP045 - typer
    help="join this Ray cluster instead (e.g. ray://head:10001); --out, --data-dir, --cache-dir must then be "
         "shared folders")]
CPUS_PER_RUN = Annotated[float, typer.Option(min=0.01, help="CPUs each unit reserves")]
GPUS_PER_RUN = Annotated[float, typer.Option(min=0.0, help="GPUs each unit reserves (fractional: 0.25 = four units "
                                                           "per GPU)")]
RETRIES = Annotated[int, typer.Option(min=0, help="further tries of a unit that fails")]


def unit_line(k: int, total: int, label: str, records: Sequence[Any] | None, now: str, retest: bool = False) -> str:
    """One finished unit, for logs: ``[3/36 01:23:45Z] clip open_left_door s1: 7/20 (35%), 412 s`` (a unit of
    several tasks: one count per task, the percentage over all; the wall time is its records' longest). A unit
    that only re-tested (``retest``): ``...: re-tested; canonical 7/20 (35%)``, without the training's seconds."""
    head = f"[{k}/{total} {now}] {label}: "
    if records is None:
        return head + "FAILED (its error is listed at the end)"
    if retest:
        return head + f"re-tested; canonical {_counts(records)}"
    secs = max(float((r.timings or {}).get("total") or 0.0) for r in records) if records else 0.0
    return head + f"{_counts(records)}, {secs:.0f} s"


def _counts(records: Sequence[Any]) -> str:
    """``7/20 (35%)``; several tasks: ``7/20 open_left_door, 2/2 slide_cabinet (41%)``."""
    wins = [sum(map(bool, r.outcomes)) for r in records]
    counts = [f"{w}/{len(r.outcomes)}" + (f" {r.task}" if len(records) > 1 else "") for w, r in zip(wins, records)]
    episodes = sum(len(r.outcomes) for r in records)
    return ", ".join(counts) + f" ({100 * sum(wins) / max(1, episodes):.0f}%)"


def run_units_cli(units: Sequence[Any], run: Callable[[Callable[[Any, Any], None] | None], T],
                  log_units: bool = False) -> T:
    """Say how many ``units`` are finished (reused) and how many run, then ``run(on_done)`` them; with
    ``log_units`` (no progress bar: a log file) ``on_done`` prints one :func:`unit_line` per finished unit. On
    Ctrl-C say what is kept and exit 130."""
    import datetime  # noqa: PLC0415

    from rclip_policy.pipeline.ray_units import FINISHED, RETEST  # noqa: PLC0415 - no Ray: names only

    statuses = [u.status() for u in units]  # each unit's files read once
    done = statuses.count(FINISHED)
    retests = {u.run_ids for u, s in zip(units, statuses) if s == RETEST}  # trained earlier, owing re-tests only
    again = f", {len(retests)} trained earlier to re-test" if retests else ""
    console.print(f"{len(units)} unit(s): {done} finished earlier (reused){again}, "
                  f"{len(units) - done - len(retests)} to run", highlight=False)
    count = [0]

    def on_done(unit: Any, records: Any) -> None:
        count[0] += 1
        now = datetime.datetime.now(datetime.timezone.utc).strftime("%H:%M:%SZ")
        console.print(unit_line(count[0], len(units) - done, unit.label(), records, now, unit.run_ids in retests),
                      highlight=False)

    try:
        return run(on_done if log_units else None)
    except KeyboardInterrupt:
        interrupted("outstanding units cancelled; finished records are kept; rerun the same command "
                      "to resume")


def fail_units(failures: Sequence[Any], n_units: int, log: Path) -> None:
    """List the failed units with their errors, write their tracebacks to ``log``, and exit 1."""
    from rclip_policy.pipeline.ray_units import write_failures  # noqa: PLC0415

    write_failures(log, failures)
    console.print(listing(("failed unit", "error"), [(f.unit.label(), f.error) for f in failures]))
    _fail(f"{len(failures)} of {n_units} unit(s) failed (tracebacks: {log}); the others finished; fix the cause "
          "and rerun the same command to run only what is missing", 1)
