"""``rclip-bench``, the command line: each command is a thin shell over an importable function, tested
in-process (``tests/test_cli.py``).

``kitchen``'s options are generated from ``KitchenRunConfig``'s field settings (``pipeline.config.settings``), so
the CLI cannot drift from the config: a new field is a new option with the same default, bound and help. Argument
checks that need no torch run first, so a typo is refused in a second or two, not after the heavy imports.
"""

from __future__ import annotations

import inspect
import types
import typing
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.console import Console
from rich.table import Table

from rclip_policy.envs.tasks import TASKS, UnknownNameError, get_task
from rclip_policy.pretrain.config import STAGES, BuildConfig  # light: the defaults of `encoders build`'s options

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


@app.command("tasks")
def tasks_cmd() -> None:
    """List the benchmark tasks with instruction, object, horizon and success rule."""
    rows = [(t.slug, t.instruction, f"{t.object_name} ({', '.join(t.object_bodies)})", str(t.horizon), t.success_rule)
            for t in TASKS.values()]
    print_listing(listing(("task", "instruction", "object (mask bodies)", "horizon", "success rule"), rows))


@app.command("demos")
def demos_cmd(
    task: Annotated[str, typer.Option(help="task slug or 'all'")] = "all",
    episodes: Annotated[int, typer.Option(min=1, help="successful episodes per task")] = 50,
    noise: Annotated[float, typer.Option(min=0.0, help="expert action-noise std")] = 0.1,
    image_size: Annotated[int, typer.Option(min=16, help="frame size (pixels)")] = 128,
    camera: Annotated[str, typer.Option(help="camera name")] = "default",
    out: Annotated[Path, typer.Option(help="folder of the Minari datasets")] = Path("data/demos"),
    first_seed: Annotated[int, typer.Option(help="reset seed of the first attempt")] = 0,
    keep_failures: Annotated[bool, typer.Option(help="also keep unsuccessful episodes")] = False,
    mount_shift: Annotated[float, typer.Option(min=0.0, help="reset shift of the robot's mount, +- metres")] = 0.04,
) -> None:
    """Collect scripted-expert demonstrations as local Minari datasets (resumable: rerun after Ctrl-C)."""
    from rclip_policy.data.demos import DatasetError, DemoConfig, collect_demos  # noqa: PLC0415
    from rclip_policy.envs.render import camera_names  # noqa: PLC0415

    try:
        slugs = expand_tasks(task)
        if camera not in camera_names():
            raise UnknownNameError(f"unknown camera {camera!r}; valid cameras: {', '.join(camera_names())}")
        for slug in slugs:
            cfg = DemoConfig(slug, episodes, noise, image_size, camera, first_seed, keep_failures,
                             mount_shift=mount_shift)
            console.print(f"{slug}: {collect_demos(cfg, out)}")
    except UnknownNameError as err:
        _fail(str(err))
    except DatasetError as err:
        _fail(str(err), 1)
    except KeyboardInterrupt:
        console.print("interrupted: finished episodes are kept; rerun the same command to resume")
        raise typer.Exit(130) from None


@encoders_app.callback(invoke_without_command=True)
def encoders_cmd(ctx: typer.Context) -> None:
    """List the registered encoders with backbone, weight source and whether the weights are here."""
    if ctx.invoked_subcommand is not None:
        return
    from rclip_policy.encoders import list_encoders  # noqa: PLC0415

    rows = [(row["name"], ", ".join(row.get("aliases", ())), row["backbone"], row["weights"],
             row.get("source", "built-in"), "yes" if row["available"] else "[red]no[/]") for row in list_encoders()]
    print_listing(listing(("encoder", "aliases", "backbone", "weights", "source", "available"), rows, names=(0, 1, 3)))


@encoders_app.command("build")
def encoders_build_cmd(
    stage: Annotated[str, typer.Option(help=f"{', '.join(STAGES)} (earlier stages are reused or built)")] = BuildConfig.stage,
    out: Annotated[Optional[Path], typer.Option(help="where the checkpoints go (default: the package's shipped weights)")] = BuildConfig.out,
    smoke: Annotated[bool, typer.Option(help="a few steps per stage on a few renders (for tests and CI)")] = BuildConfig.smoke,
    work: Annotated[Path, typer.Option(help="training states (resume from here) and a non-shipped build's gate results")] = BuildConfig.work,
    data_root: Annotated[Path, typer.Option(help="rendered pretraining data (content-keyed cache)")] = BuildConfig.data_root,
    seed: Annotated[int, typer.Option(help="model-initialisation, batch and caption seed of every stage")] = BuildConfig.seed,
    device: Annotated[str, typer.Option(help="torch device of the training")] = BuildConfig.device,
    threads: Annotated[int, typer.Option(min=1, help="torch CPU threads")] = BuildConfig.threads,
    render_workers: Annotated[int, typer.Option(min=1, help="processes rendering the pretraining data")] = BuildConfig.render_workers,
    camera_jitter: Annotated[float, typer.Option(help="camera jitter of the training renders (0 = the fixed benchmark camera, as shipped)")] = BuildConfig.camera_jitter,
    exclude: Annotated[Optional[list[str]], typer.Option(help="leave this task's action clips out (zero-shot check; repeatable)")] = None,
    substitution: Annotated[str, typer.Option(help="Robotic-CLIP prompt substitution: replace (the paper, shipped) or add (experiment)")] = BuildConfig.substitution,
    gates: Annotated[bool, typer.Option(help="measure the quality gates afterwards")] = BuildConfig.gates,
    results: Annotated[Optional[Path], typer.Option(help="folder of encoders_gates.json and the plot (default: results/ for the shipped build, else --work)")] = BuildConfig.results,
    restart: Annotated[bool, typer.Option(help="start stages over instead of resuming (needed after changing a stage's settings or inputs)")] = BuildConfig.restart,
    progress: Annotated[bool, typer.Option(help="progress bars")] = True,
) -> None:
    """Render the pretraining data and train CLIP-mini -> Alpha-CLIP-mini -> Robotic-CLIP-mini (resumable)."""
    import json  # noqa: PLC0415
    import logging  # noqa: PLC0415

    from rclip_policy.encoders import CheckpointError, MissingWeightsError  # noqa: PLC0415
    from rclip_policy.pretrain.build import build_encoders  # noqa: PLC0415
    from rclip_policy.pretrain.gates import gates_markdown  # noqa: PLC0415
    from rclip_policy.encoders.loop import TrainingStateError  # noqa: PLC0415

    cfg = BuildConfig(stage=stage, out=out, work=work, data_root=data_root, smoke=smoke, seed=seed, device=device,
                      threads=threads, render_workers=render_workers, camera_jitter=camera_jitter,
                      exclude=tuple(exclude or ()), substitution=substitution, gates=gates, results=results,
                      restart=restart)
    try:
        cfg.validate()
        for slug in cfg.exclude:
            get_task(slug)
    except (ValueError, UnknownNameError) as err:
        _fail(str(err))
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    try:
        result = build_encoders(cfg, progress=progress)
    except (TrainingStateError, MissingWeightsError, CheckpointError) as err:
        _fail(str(err), 1)
    except KeyboardInterrupt:
        console.print("interrupted: rendered shards and stage checkpoints are kept; rerun the same command to resume")
        raise typer.Exit(130) from None
    gate_figures = result.pop("gates")
    console.print_json(json.dumps(result, default=str))
    if gate_figures:
        console.print(gates_markdown(gate_figures))


# ------------------------------------------------------------------------------------------------- kitchen
# KitchenRunConfig fields the CLI sets another way: `--task` gives both the tasks and whether one policy is
# trained over all of them ('all') or one per task ('each' or a slug).
KITCHEN_DERIVED = {"tasks": "--task", "multitask": "--task"}
_PLAIN_TYPES = (str, int, float, bool, Path)


def _cli_type(hint: Any, name: str) -> tuple[type, bool]:
    """(option type, optional) of a field's type hint; TypeError for a type that needs ``setting(parse=...)``."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        optional = len(args) < len(typing.get_args(hint))
        if str in args:  # e.g. a name or an object: the command line gives the name
            return str, optional
        if len(args) == 1 and args[0] in _PLAIN_TYPES:
            return args[0], optional
    elif hint in _PLAIN_TYPES:
        return hint, False
    raise TypeError(f"KitchenRunConfig.{name}: give its setting a parse= and show= for the command line ({hint})")


def config_options(cls: type, skip: Collection[str] = ()) -> list[inspect.Parameter]:
    """One typer option per field of ``cls`` declared with ``pipeline.config.setting`` (``cli=True``, not in
    ``skip``): its help, default (as text through ``show`` for parsed fields) and lower bound."""
    from rclip_policy.pipeline.config import settings  # noqa: PLC0415

    hints = typing.get_type_hints(cls)
    params = []
    for name, (default, s) in settings(cls).items():
        if not s.cli or name in skip:
            continue
        typ, optional = (str, default is None) if s.parse else _cli_type(hints[name], name)
        if s.parse and default is not None:
            default = (s.show or str)(default)
        bound = {"min": s.min} if s.min is not None and typ in (int, float) else {}
        option = typer.Option(help=s.help, **bound)
        annotation = Annotated[Optional[typ] if optional else typ, option]  # noqa: UP045 - typer reads Optional
        params.append(inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=annotation))
    return params


def kitchen_config(task: str, values: dict[str, Any]) -> Any:
    """The ``KitchenRunConfig`` of ``rclip-bench kitchen --task TASK`` with option ``values`` (text of parsed
    fields is parsed here: ``typer.BadParameter`` naming the option when it does not parse)."""
    from rclip_policy.pipeline.config import KitchenRunConfig, settings  # noqa: PLC0415

    fields = settings(KitchenRunConfig)
    kw = {}
    for name, value in values.items():
        parse = fields[name][1].parse
        try:
            kw[name] = parse(value) if parse is not None and isinstance(value, str) else value
        except ValueError as err:
            raise typer.BadParameter(str(err), param_hint=f"--{name.replace('_', '-')}") from None
    return KitchenRunConfig(tasks=tuple(expand_tasks(task)), multitask=task == "all", **kw)


def kitchen_cmd(task: str = "open_microwave", **values: Any) -> None:
    """Run the benchmark: demos -> frozen encoder -> LIV head -> BC -> evaluation -> success tables.

    Prints the tables of the best and the final checkpoint and where the records, demos and feature cache are.
    Finished runs are reused: rerun the same command to resume."""
    from rclip_policy.pipeline.config import check_settings  # noqa: PLC0415 - no torch yet

    try:
        cfg = kitchen_config(task, values)
        check_settings(cfg)  # bounds, seeds, task names, folders: before the heavy imports
    except (UnknownNameError, ValueError) as err:
        _fail(str(err))
    _run_kitchen(cfg)


def _run_kitchen(cfg: Any) -> None:
    from rclip_policy import pipeline  # noqa: PLC0415 - torch; attribute look-ups so tests can patch them
    from rclip_policy.common.errors import (  # noqa: PLC0415
        CheckpointError,
        EncoderContractError,
        MissingWeightsError,
        WeightsUnavailableError,
    )

    try:
        try:
            pipeline.validate_config(cfg)  # head and encoder names, text source
        except ValueError as err:  # conflicting options (e.g. --text onehot with --text-encoder): the user's input
            _fail(str(err))
        reused = pipeline.finished_runs(cfg)
        if reused:
            console.print(f"reusing {len(reused)} finished run record(s) from {cfg.out / 'records'}/ "
                          "(same settings; delete a run's folder to redo it)")
        records = pipeline.run_kitchen(cfg)
    except UnknownNameError as err:
        _fail(str(err))
    except (MissingWeightsError, WeightsUnavailableError, CheckpointError, EncoderContractError) as err:
        _fail(str(err), 1)
    except KeyboardInterrupt:
        console.print(f"interrupted: finished runs are kept under {cfg.out}/records; rerun the same command to resume")
        raise typer.Exit(130) from None
    pipeline.print_summary(records)
    console.print(pipeline.describe_outputs(cfg, records, reused), highlight=False)


def _register_kitchen() -> None:
    from rclip_policy.pipeline.config import KitchenRunConfig  # noqa: PLC0415

    task = inspect.Parameter("task", inspect.Parameter.KEYWORD_ONLY, default="open_microwave", annotation=Annotated[
        str, typer.Option(help="task slug; 'all': one multi-task policy over the five tasks; 'each': one policy "
                               "per task")])
    kitchen_cmd.__signature__ = inspect.Signature([task, *config_options(KitchenRunConfig, KITCHEN_DERIVED)])
    app.command("kitchen")(kitchen_cmd)


_register_kitchen()


# --------------------------------------------------------------------------------------------------- sweep
SWEEP_HELP_SUFFIX = "; comma-separated values sweep over them"


def sweep_grid_options() -> list[inspect.Parameter]:
    """The grid options of ``rclip-bench sweep``: ``--task`` and one per ``KitchenRunConfig`` option of
    ``kitchen``, all unset by default (unset: the grid file's values, else kitchen's default, shown in the help)."""
    from rclip_policy.pipeline.config import KitchenRunConfig, settings  # noqa: PLC0415

    hints = typing.get_type_hints(KitchenRunConfig)
    task_help = ("task slugs, 'each' (one policy per task) or 'all' (one multi-task policy); comma-separated values "
                 "sweep over them (kitchen default: open_microwave)")
    params = [inspect.Parameter("task", inspect.Parameter.KEYWORD_ONLY, default=None,
                                annotation=Annotated[Optional[str], typer.Option(help=task_help)])]
    for name, (default, s) in settings(KitchenRunConfig).items():
        if not s.cli:
            continue
        shown = (s.show or str)(default) if default is not None else "none"
        typ = bool if hints[name] is bool else str
        extra = ("" if typ is bool or name == "seeds" else "; one value here (sweep over several in a --grid file)"
                 if s.parse else SWEEP_HELP_SUFFIX)
        option = typer.Option(help=f"{s.help}{extra} (kitchen default: {shown})")
        params.append(inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=None,
                                        annotation=Annotated[Optional[typ], option]))  # noqa: UP045 - typer
    return params


def sweep_cmd(
    grid: Annotated[Optional[Path], typer.Option(help="TOML grid file: `setting = value` or a list of values per setting (format: rclip_policy/pipeline/grid.py); options override it")] = None,
    workers: Annotated[Optional[int], typer.Option(min=1, help="units side by side on the local Ray instance (default: every core)")] = None,
    address: Annotated[Optional[str], typer.Option(help="join this Ray cluster instead (e.g. ray://head:10001); --out, --data-dir, --cache-dir must then be shared folders")] = None,
    cpus_per_run: Annotated[float, typer.Option(min=0.01, help="CPUs each unit reserves")] = 1.0,
    gpus_per_run: Annotated[float, typer.Option(min=0.0, help="GPUs each unit reserves (fractional: 0.25 = four units per GPU)")] = 0.0,
    retries: Annotated[int, typer.Option(min=0, help="further tries of a unit that fails")] = 1,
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

    try:
        options = SweepOptions(workers=workers, address=address, cpus_per_run=cpus_per_run,
                               gpus_per_run=gpus_per_run, retries=retries, progress=progress)
        options.check()
        points = expand_grid(merge_axes(read_grid(grid) if grid else {}, axes_from_text(values)))
    except (UnknownNameError, ValueError) as err:  # before torch and Ray
        _fail(str(err))
    _run_sweep(points, options, dry_run)


def _run_sweep(points: Sequence[Any], options: Any, dry_run: bool) -> None:
    from rclip_policy import pipeline  # noqa: PLC0415 - torch; attribute look-ups so tests can patch them
    from rclip_policy.pipeline import sweep  # noqa: PLC0415

    try:
        units = sweep.plan_sweep(points)  # every name checked before Ray starts
    except (UnknownNameError, ValueError) as err:
        _fail(str(err))
    finished = [u.done() for u in units]
    if dry_run:
        rows = [(u.label(), "finished" if f else "to run", ", ".join(u.run_ids)) for u, f in zip(units, finished)]
        print_listing(listing(("unit", "status", "run ids"), rows, names=(0, 2)))
        return
    console.print(f"{len(units)} unit(s): {sum(finished)} finished earlier (reused), "
                  f"{len(units) - sum(finished)} to run", highlight=False)
    try:
        result = sweep.run_sweep(units, options)
    except KeyboardInterrupt:
        console.print("interrupted: outstanding units cancelled; finished records are kept; rerun the same command "
                      "to resume")
        raise typer.Exit(130) from None
    for label, records in sweep.point_records(units, result.records).items():
        if label:
            console.print(f"\n[bold]{label}[/]", highlight=False)
        if records:
            pipeline.print_summary(records)
    outs = sorted({str(u.config.out) for u in units})
    new = len(result.records) - len(result.reused)
    console.print(f"records: {', '.join(f'{o}/records/' for o in outs)} ({new} new, {len(result.reused)} reused); "
                  f"tables: rclip-bench table {outs[0]}", highlight=False)
    if result.failures:
        log = sweep.write_failures(Path(outs[0]) / "sweep-failures.log", result.failures)
        console.print(listing(("failed unit", "error"), [(f.unit.label(), f.error) for f in result.failures]))
        _fail(f"{len(result.failures)} of {len(units)} unit(s) failed (tracebacks: {log}); the others finished; "
              "fix the cause and rerun the same command to run only what is missing", 1)


def _register_sweep() -> None:
    hints = typing.get_type_hints(sweep_cmd, include_extras=True)  # the options' Annotated help, not strings
    own = [p.replace(annotation=hints[p.name]) for p in inspect.signature(sweep_cmd).parameters.values()
           if p.kind is not inspect.Parameter.VAR_KEYWORD]
    sweep_cmd.__signature__ = inspect.Signature([*own, *sweep_grid_options()])
    app.command("sweep")(sweep_cmd)


_register_sweep()


@app.command("reward")
def reward_cmd(
    encoders: Annotated[str, typer.Option(help="comma-separated encoder names")] = "clip,alpha,robotic,robotic-notriplet",
    task: Annotated[str, typer.Option(help="task slug or 'all'")] = "all",
    demos: Annotated[int, typer.Option(min=1, help="held-out demonstrations per task")] = 5,
    out: Annotated[Path, typer.Option(help="where reward_quality.md/.json and the plot go (the curated results/ "
                                           "folder only when asked)")] = Path("runs/reward"),
    data_dir: Annotated[Path, typer.Option(help="demonstration datasets")] = Path("data/demos"),
    cache_dir: Annotated[Path, typer.Option(help="encoded-feature cache")] = Path("cache"),
) -> None:
    """Reward quality: Spearman rho of text-frame similarity with time along held-out demos, per encoder and task."""
    from rclip_policy.encoders import (  # noqa: PLC0415
        CheckpointError,
        EncoderContractError,
        MissingWeightsError,
        WeightsUnavailableError,
    )
    from rclip_policy.encoders.names import resolve_any  # noqa: PLC0415
    from rclip_policy.encoders.registry import EncoderSpec  # noqa: PLC0415
    from rclip_policy.eval.reward_report import report_markdown, reward_report  # noqa: PLC0415

    try:
        tasks = expand_tasks(task)
        names = []
        for e in (e.strip() for e in encoders.split(",") if e.strip()):  # built-ins by canonical name; plug-ins
            target = resolve_any(e)
            names.append(target.name if isinstance(target, EncoderSpec) else e)
        report = reward_report(names, tasks, demos, data_dir=data_dir, cache_dir=cache_dir, out=out)
    except UnknownNameError as err:
        _fail(str(err))
    except ValueError as err:  # an encoder without text in its image space: nothing to score
        _fail(str(err))
    except (MissingWeightsError, WeightsUnavailableError, CheckpointError, EncoderContractError) as err:
        _fail(str(err), 1)
    console.print(report_markdown(report))
    console.print(f"written to {out}/reward_quality.md, reward_quality.json, reward_similarity.png")


# -------------------------------------------------------------------------------------------- tables, compare
def _load(paths: Sequence[Path]) -> list:
    from rclip_policy.eval.records import RecordError, load_records  # noqa: PLC0415

    try:
        return load_records(paths)
    except RecordError as err:
        _fail(str(err), 1)
    return []  # not reached: _fail raises


def table_inputs(run_dirs: Sequence[Path], out: Path | None) -> tuple[list[Path], Path]:
    """The record sources and the output folder of ``rclip-bench table``. Without ``--out`` the tables go to
    ``RUNS/tables`` (one run folder) and that folder's own bundle is not read back as input; with several
    sources or a bundle file ``--out`` is required. Never the curated ``results/`` unless asked."""
    from rclip_policy.eval.records import BUNDLE_NAME, RECORD_NAME  # noqa: PLC0415

    if out is not None:
        return list(run_dirs), out
    if len(run_dirs) != 1 or not run_dirs[0].is_dir():
        _fail("give --out: where should the tables go? (the default, RUNS/tables, needs exactly one run folder)")
    root = run_dirs[0]
    out = root / "tables"
    # the folder's entries minus the tables folder: the same records load_records would find in it
    inputs = [p for p in sorted(root.iterdir()) if p != out and (p.is_dir() or p.name in (RECORD_NAME, BUNDLE_NAME))]
    return inputs, out


@app.command("table")
def table_cmd(
    run_dirs: Annotated[Optional[list[Path]], typer.Argument(help="run folders, record files or records.jsonl bundles (default: runs)")] = None,
    out: Annotated[Optional[Path], typer.Option(help="where the tables go (default: RUNS/tables)")] = None,
) -> None:
    """Build the success-rate tables (Markdown, CSV, plots, records.jsonl bundle) from stored run records."""
    from rclip_policy.eval.tables import build_tables  # noqa: PLC0415

    sources = run_dirs or [Path("runs")]
    missing = [p for p in sources if not p.exists()]
    if missing:
        _fail(f"no run records at {', '.join(map(str, missing))}; run `rclip-bench kitchen` first", 1)
    inputs, out = table_inputs(sources, out)
    records = _load(inputs)
    if not records:
        _fail(f"no run records under {', '.join(map(str, sources))}; run `rclip-bench kitchen` first", 1)
    for kind, path in build_tables(records, out).items():
        console.print(f"{kind}: {path}", highlight=False)


@app.command("power")
def power_cmd(
    run_dirs: Annotated[list[Path], typer.Argument(help="run folders, record files or records.jsonl bundles")],
    out: Annotated[Optional[Path], typer.Option(help="where power.md goes (default: print only)")] = None,
    alpha: Annotated[float, typer.Option(min=1e-6, max=0.5, help="family-wise error rate (Bonferroni over the pairs)")] = 0.05,
    power: Annotated[float, typer.Option(min=0.5, max=0.999, help="power to resolve each pair's observed difference")] = 0.8,
    seeds: Annotated[str, typer.Option(help="seed counts per row to plan for, e.g. '5,10,20'")] = "5,10,20",
) -> None:
    """How many seeds x test episodes per task each pair of rows needs to resolve its observed difference
    family-wise (from the records' per-episode variances; the model is in rclip_policy.eval.power)."""
    from rclip_policy.eval.power import power_from_records, power_markdown, write_power_tables  # noqa: PLC0415
    from rclip_policy.pipeline.config import parse_seeds  # noqa: PLC0415

    try:
        counts = parse_seeds(seeds)
    except ValueError as err:
        raise typer.BadParameter(str(err), param_hint="--seeds") from None
    records = _load(run_dirs)
    if out is not None:
        try:
            paths = write_power_tables(records, out, alpha, power, counts)
        except ValueError as err:
            _fail(str(err), 1)
        typer.echo(paths["power_md"].read_text(encoding="utf-8"))
        return
    rows = power_from_records(records, alpha, power, counts)
    if not rows:
        _fail("no two rows share a (task, test seed): nothing to plan (records need details.test_seeds)", 1)
    typer.echo(power_markdown(rows, alpha, power))


@app.command("compare")
def compare_cmd(
    old: Annotated[Path, typer.Argument(help="the old records: run folder, record file or records.jsonl bundle")],
    new: Annotated[Path, typer.Argument(help="the new records (same protocol: same test seeds)")],
    seeds: Annotated[Optional[str], typer.Option(help="seeds to compare, '0,1' or '0-1' (default: those in both)")] = None,
    checkpoint: Annotated[str, typer.Option(help="best (selected on validation, as main.md) or final")] = "best",
) -> None:
    """Compare two sets of run records per encoder (e.g. two encoder builds); prints a Markdown table.

    Per task: success old -> new; then new - old of the aggregate with a 95% bootstrap CI over test episodes."""
    from rclip_policy.eval.compare import common_seeds, compare_record_sets, comparison_markdown  # noqa: PLC0415
    from rclip_policy.eval.tables import final_checkpoint_records, order_tasks  # noqa: PLC0415
    from rclip_policy.pipeline.config import parse_seeds  # noqa: PLC0415

    if checkpoint not in ("best", "final"):
        _fail(f"unknown checkpoint {checkpoint!r}; valid: best, final")
    try:
        chosen = parse_seeds(seeds) if seeds is not None else None
    except ValueError as err:
        raise typer.BadParameter(str(err), param_hint="--seeds") from None
    sets = [_load([p]) for p in (old, new)]
    if checkpoint == "final":
        sets = [final_checkpoint_records(s) for s in sets]
    chosen = list(chosen) if chosen is not None else common_seeds(*sets)
    tasks = order_tasks({r.task for r in sets[1]})
    rows = compare_record_sets(*sets, seeds=chosen, tasks=tasks)
    if not rows:
        _fail(f"no encoder has records on a common task and seed {chosen} in both {old} and {new}", 1)
    typer.echo(comparison_markdown(rows, tasks, checkpoint, chosen))


# ------------------------------------------------------------------------------------------------- evaluate
@app.command("evaluate")
def evaluate_cmd(
    runs: Annotated[list[str], typer.Argument(help="run folders (RUNS/records/<run_id>) or run ids under --out")],
    episodes: Annotated[int, typer.Option(min=1, help="test episodes per run and checkpoint")],
    first_episode: Annotated[int, typer.Option(min=0, help="K: test seeds 1_000_000 + K ... (K = the episodes a run "
                                                          "has extends them; 0 re-runs its own)")] = 0,
    checkpoint: Annotated[str, typer.Option(help="best, final or both")] = "both",
    out: Annotated[Path, typer.Option(help="the runs folder of run ids (RUNS/records/<run_id>)")] = Path("runs"),
    device: Annotated[Optional[str], typer.Option(help="torch device (default: the run's own); auto: cuda when present")] = None,
    eval_envs: Annotated[Optional[int], typer.Option(min=1, help="envs stepped in lock-step (default: the run's own)")] = None,
    threads: Annotated[int, typer.Option(min=1, help="torch threads while it lasts")] = 1,
) -> None:
    """Re-test finished runs' saved policies on more (or other) test episodes, without retraining.

    Writes RUN/eval-<K>-<N>-<checkpoint>.json beside each record; `rclip-bench table` merges them per test seed.
    Reruns skip finished evaluations."""
    from rclip_policy.pipeline.config import check_device  # noqa: PLC0415 - no torch yet

    if device is not None:
        try:
            check_device(device)
        except ValueError as err:
            raise typer.BadParameter(str(err), param_hint="--device") from None
    _evaluate(runs, episodes=episodes, first_episode=first_episode, checkpoint=checkpoint, out=out, device=device,
              eval_envs=eval_envs, threads=threads)


def _evaluate(runs: Sequence[str], **kw: Any) -> None:
    from rclip_policy.common.errors import CheckpointError, MissingWeightsError, WeightsUnavailableError  # noqa: PLC0415
    from rclip_policy.eval.records import RecordError  # noqa: PLC0415
    from rclip_policy.pipeline import evaluate_runs  # noqa: PLC0415

    try:
        results = evaluate_runs(runs, **kw)
    except (RecordError, CheckpointError, MissingWeightsError, WeightsUnavailableError) as err:  # before ValueError:
        _fail(str(err), 1)  # record and checkpoint errors are ValueErrors too, but not a typo of the user's
    except (ValueError, UnknownNameError) as err:
        _fail(str(err))
    except KeyboardInterrupt:
        console.print("interrupted: finished evaluations are kept; rerun the same command to resume")
        raise typer.Exit(130) from None
    rows = []
    for e in results:
        seeds = e.record.config["details"]["test_seeds"]
        again = f"{e.agree}/{e.overlap}" if e.overlap else "–"
        rows.append((e.run_id, e.checkpoint, f"{seeds[0]}-{seeds[-1]}", f"{100 * e.record.success:.1f}%",
                     "reused" if e.reused else "new", again))
    print_listing(listing(("run", "checkpoint", "test seeds", "success", "file", "same as before"), rows))
    console.print(f"`rclip-bench table {kw['out']}` rebuilds the tables with these episodes", highlight=False)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
