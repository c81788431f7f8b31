"""`rclip-bench sweep`: a grid of kitchen runs as Ray tasks."""

from __future__ import annotations

import inspect
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from rclip_policy.cli.base import ADDRESS, CPUS_PER_RUN, EXIT_FAILED, GPUS_PER_RUN, MULTI_TASK, RETRIES, _fail, app, \
    check_weight_files, console, fail_units, listing, print_listing, run_units_cli, show_markdown, warn
from rclip_policy.envs.tasks import UnknownNameError


# --------------------------------------------------------------------------------------------------- sweep
SWEEP_HELP_SUFFIX = "; comma-separated values sweep over them"


def sweep_grid_options() -> list[inspect.Parameter]:
    """The grid options of ``rclip-bench sweep``: ``--task`` and one per ``KitchenRunConfig`` option of
    ``kitchen``, all unset by default (unset: the grid file's values, else kitchen's default, shown in the help)."""
    from rclip_policy.pipeline.config import KitchenRunConfig, settings  # noqa: PLC0415
    from rclip_policy.pipeline.grid import SEMICOLON_AXES  # noqa: PLC0415

    hints = typing.get_type_hints(KitchenRunConfig)
    task_help = ("task slugs, 'each' (one policy per task) or 'multi' (one multi-task policy); comma-separated values "
                 "sweep over them (kitchen default: open_microwave)")
    params = [inspect.Parameter("task", inspect.Parameter.KEYWORD_ONLY, default=None,
                                annotation=Annotated[Optional[str], typer.Option(help=task_help)])]
    for name, (default, s) in settings(KitchenRunConfig).items():
        if not s.cli:
            continue
        shown = (s.show or str)(default) if default is not None else "none"
        typ = bool if hints[name] is bool else str
        extra = ("" if typ is bool or name == "seeds" else "; ';'-separated values sweep over them"
                 if name in SEMICOLON_AXES else "; one value here (sweep over several in a --grid file)"
                 if s.parse else SWEEP_HELP_SUFFIX)
        option = typer.Option(help=f"{s.help}{extra} (kitchen default: {shown})")
        params.append(inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=None,
                                        annotation=Annotated[Optional[typ], option]))  # noqa: UP045 - typer
    return params


def sweep_cmd(
    grid: Annotated[Optional[Path], typer.Option(help="TOML grid file: `setting = value` or a list of values per setting (format: rclip_policy/pipeline/grid.py); options override it")] = None,
    workers: Annotated[Optional[int], typer.Option(min=1, help="units side by side on the local Ray instance (default: every core)")] = None,
    address: ADDRESS = None,
    cpus_per_run: CPUS_PER_RUN = 1.0,
    gpus_per_run: GPUS_PER_RUN = 0.0,
    retries: RETRIES = 1,
    dry_run: Annotated[bool, typer.Option(help="list the units and which are finished; run nothing")] = False,
    progress: Annotated[bool, typer.Option(help="a progress bar over the units")] = True,
    **values: Any,
) -> None:
    """Run a grid (encoders x tasks x seeds x settings) as parallel Ray tasks, one `kitchen` unit each.

    Each (encoder, task, seed) unit is `rclip-bench kitchen` with those settings: the same records in OUT/records,
    so a rerun skips finished units. Demos and demo features are made once and shared between the workers.
    A failing unit is retried, then reported while the others go on (exit 1); Ctrl-C keeps what finished."""
    from rclip_policy.pipeline.grid import axes_from_text, expand_grid, merge_axes, read_grid  # noqa: PLC0415
    from rclip_policy.pipeline.sweep import SweepOptions  # noqa: PLC0415
    from rclip_policy.common.errors import CheckpointError, MissingWeightsError  # noqa: PLC0415 - light

    values["task"] = _task_words(values.get("task"))
    try:
        options = SweepOptions(workers=workers, address=address, cpus_per_run=cpus_per_run,
                               gpus_per_run=gpus_per_run, retries=retries, progress=progress)
        options.check()
        points = expand_grid(merge_axes(read_grid(grid) if grid else {}, axes_from_text(values)))
        for p in points:  # weight files before the heavy imports, as `kitchen` does (names: plan_sweep, once)
            check_weight_files(p.config.weights)
    except (MissingWeightsError, CheckpointError) as err:  # the inputs, not a typo (exit 1)
        _fail(str(err), EXIT_FAILED)
    except (UnknownNameError, ValueError) as err:  # before torch and Ray
        _fail(str(err))
    _run_sweep(points, options, dry_run)


def _task_words(text: str | None) -> str | None:
    """``--task`` as the grid reads it: ``multi`` (one multi-task policy, as in kitchen) is the grid's ``all``;
    the old ``all`` still works, with a note. (In a grid file, ``task = "all"`` keeps its meaning.)"""
    if text is None:
        return None
    words = [w.strip() for w in text.split(",")]
    if "all" in words:
        warn(f"`--task all` is spelled `--task {MULTI_TASK}` (one multi-task policy)")
    return ",".join("all" if w == MULTI_TASK else w for w in words)


def _run_sweep(points: Sequence[Any], options: Any, dry_run: bool) -> None:
    from rclip_policy import pipeline  # noqa: PLC0415 - torch; attribute look-ups so tests can patch them
    from rclip_policy.pipeline import sweep  # noqa: PLC0415

    from rclip_policy.common.errors import MissingWeightsError  # noqa: PLC0415

    try:
        units = sweep.plan_sweep(points)  # every name and local checkpoint checked before Ray starts
    except (UnknownNameError, ValueError) as err:
        _fail(str(err))
    except MissingWeightsError as err:
        _fail(str(err), 1)
    if dry_run:
        statuses = [u.status() for u in units]
        rows = [(u.label(), s, ", ".join(u.run_ids)) for u, s in zip(units, statuses)]
        print_listing(listing(("unit", "status", "run ids"), rows, names=(0, 2)))
        console.print(_estimate_line(units, statuses, options), highlight=False)
        return
    result = run_units_cli(units, lambda on_done: sweep.run_sweep(units, options, on_done),
                           log_units=not options.progress)
    points = sweep.point_records(units, result.records)
    for label, records in points.items():
        if label:
            console.print(f"\n[bold]{label}[/]", highlight=False)
        if records:
            show_markdown(pipeline.print_summary(records, echo=False))
    outs = sorted({str(u.config.specs.folders.out) for u in units})
    retested = len(result.retested & result.records.keys())
    new = len(result.records) - len(result.reused) - retested
    again = f", {retested} re-tested" if retested else ""
    console.print(f"records: {', '.join(f'{o}/records/' for o in outs)} ({new} new{again}, {len(result.reused)} "
                  f"reused); "
                  f"tables: {_table_hint(outs, points)}", highlight=False)
    if result.failures:
        fail_units(result.failures, len(units), Path(outs[0]) / "sweep-failures.log")


def _estimate_line(units: Sequence[Any], statuses: Sequence[str], options: Any) -> str:
    """The dry run's cost line: the units to run, estimated from this grid's finished units (their records'
    ``timings.total``, medians per encoder and tasks), and divided over the local workers."""
    import os  # noqa: PLC0415

    from rclip_policy.eval.records import read_record, record_path  # noqa: PLC0415
    from rclip_policy.pipeline.ray_units import FINISHED, TO_RUN  # noqa: PLC0415
    from rclip_policy.pipeline.sweep import estimate_sweep  # noqa: PLC0415

    todo = [u for u, s in zip(units, statuses) if s != FINISHED]
    train = [u for u, s in zip(units, statuses) if s == TO_RUN]  # a re-test only evaluates: no training time fits
    done = [(u, [read_record(record_path(u.records_dir(), rid)) for rid in u.run_ids])
            for u, s in zip(units, statuses) if s != TO_RUN]
    head = f"{len(todo)} of {len(units)} unit(s) to run"
    if len(train) < len(todo):
        head += f" ({len(todo) - len(train)} of them trained earlier, to re-test only: not in the estimate)"
    if not train:
        return head + "."
    est = estimate_sweep(train, done)
    if not est.estimated:
        return f"{head}; no finished unit of their encoders to estimate the time from."
    workers = options.workers or (None if options.address else os.cpu_count())
    wall = f", about {est.seconds / 3600 / workers:.1f} h on {workers} local workers" if workers else ""
    rest = f" ({est.unknown} more without an estimate: no finished unit of their encoder)" if est.unknown else ""
    return (f"{head}; estimated {est.seconds / 3600:.1f} unit-hours for {est.estimated} of them{wall}{rest}, "
            "from the wall times of this grid's finished units (the same machine and load assumed).")


def _table_hint(outs: Sequence[str], points: dict[str, list[Any]]) -> str:
    """The ``rclip-bench table`` command(s) for the sweep's records: one per grid point when several points share
    a run folder (a table holds one setting per cell), each with the ``--where`` clauses that pick its records."""
    from rclip_policy.eval.select import distinguishing_settings, where_flags  # noqa: PLC0415

    filled = {label: recs for label, recs in points.items() if recs}
    if len(outs) != 1 or len(filled) < 2:
        return f"rclip-bench table {outs[0]}"
    clauses = distinguishing_settings(filled)
    if not all(clauses.values()):  # points that no setting tells apart (units shared by every point)
        return f"rclip-bench table {outs[0]} --where SETTING=VALUE (one table per grid point)"
    return "; ".join(f"rclip-bench table {outs[0]} {where_flags(w)} --out {outs[0]}/tables-{_slug(label)}"
                     for label, w in clauses.items())


def _slug(label: str) -> str:
    """``mount_shift=0.1 demos=10`` -> ``mount_shift-0.1_demos-10`` (a folder name)."""
    return "_".join(part.replace("=", "-") for part in label.split()) or "all"


def _register_sweep() -> None:
    hints = typing.get_type_hints(sweep_cmd, include_extras=True)  # the options' Annotated help, not strings
    own = [p.replace(annotation=hints[p.name]) for p in inspect.signature(sweep_cmd).parameters.values()
           if p.kind is not inspect.Parameter.VAR_KEYWORD]
    sweep_cmd.__signature__ = inspect.Signature([*own, *sweep_grid_options()])
    app.command("sweep")(sweep_cmd)


_register_sweep()

