"""``rclip-bench``: a thin typer shell over the package's functions (each command is importable and tested).

Commands: ``tasks`` (the task registry), ``demos`` (scripted demonstrations -> Minari datasets), ``encoders``
(registered encoders and their weights; ``encoders build`` trains the offline defaults), ``kitchen`` (the
benchmark: demos -> frozen encoder -> LIV -> BC -> evaluation -> records + table), ``table`` (rebuild tables
from stored run records).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from rclip_policy.envs.tasks import TASKS, UnknownNameError, get_task
from rclip_policy.pretrain.config import STAGES, BuildConfig  # light: the defaults of `encoders build`'s options

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__.splitlines()[0])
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


@app.command("tasks")
def tasks_cmd() -> None:
    """List the benchmark tasks with instruction, object, horizon and success rule."""
    table = Table("task", "instruction", "object (mask bodies)", "horizon", "success rule")
    for t in TASKS.values():
        table.add_row(t.slug, t.instruction, f"{t.object_name} ({', '.join(t.object_bodies)})", str(t.horizon), t.success_rule)
    console.print(table)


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

    table = Table("encoder", "aliases", "backbone", "weights", "available")
    for row in list_encoders():
        table.add_row(
            row["name"], ", ".join(row.get("aliases", ())), row["backbone"], row["weights"],
            "yes" if row["available"] else "[red]no[/]",
        )
    console.print(table)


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
    from rclip_policy.pretrain.loop import TrainingStateError  # noqa: PLC0415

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


def _parse_seeds(seeds: str) -> tuple[int, ...]:
    """'0,1,2' or '0-2' -> (0, 1, 2)."""
    try:
        if "-" in seeds:
            lo, hi = seeds.split("-")
            return tuple(range(int(lo), int(hi) + 1))
        return tuple(int(x) for x in seeds.split(",") if x.strip())
    except ValueError:
        raise typer.BadParameter(f"seeds must look like '0,1,2' or '0-2', got {seeds!r}") from None


def _parse_widths(widths: str) -> tuple[int, ...]:
    """'256,256' -> (256, 256)."""
    try:
        out = tuple(int(x) for x in widths.split(",") if x.strip())
    except ValueError:
        out = ()
    if not out or min(out) < 1:
        raise typer.BadParameter(f"layer widths must look like '256,256' (each >= 1), got {widths!r}")
    return out


@app.command("kitchen")
def kitchen_cmd(
    encoder: Annotated[str, typer.Option(help="encoder name (see `rclip-bench encoders`), or proprio / expert")] = "robotic",
    task: Annotated[str, typer.Option(help="task slug; 'all': one multi-task policy over the five tasks; 'each': one policy per task")] = "open_microwave",
    seeds: Annotated[str, typer.Option(help="policy seeds: '0,1,2' or '0-2'")] = "0",
    demos: Annotated[int, typer.Option(min=1, help="demonstrations per task")] = 25,
    episodes: Annotated[int, typer.Option(min=1, help="test episodes per task and checkpoint")] = 20,
    val_episodes: Annotated[int, typer.Option(min=1, help="validation episodes per periodic evaluation")] = 5,
    steps: Annotated[int, typer.Option(min=1, help="BC gradient steps (R3M: 20k)")] = 20_000,
    eval_every: Annotated[int, typer.Option(min=1, help="BC steps between validation evaluations")] = 10_000,
    liv_steps: Annotated[int, typer.Option(min=0, help="LIV head steps (0 with --head identity)")] = 500,
    head: Annotated[str, typer.Option(help="LIV head: mlp, linear or identity (raw encoder features)")] = "mlp",
    camera: Annotated[str, typer.Option(help="camera name")] = "default",
    image_size: Annotated[int, typer.Option(min=16, help="rendered frame size")] = 128,
    mount_shift: Annotated[float, typer.Option(min=0.0, help="reset shift of the robot's mount, +- metres")] = 0.04,
    bc_hidden: Annotated[str, typer.Option(help="BC MLP hidden widths, e.g. '1024,1024' (R3M / LIV: 256,256)")] = "256,256",
    weights: Annotated[Optional[str], typer.Option(help="weight source overriding the encoder's default")] = None,
    out: Annotated[Path, typer.Option(help="run records and tables go here")] = Path("runs"),
    data_dir: Annotated[Path, typer.Option(help="demonstration datasets")] = Path("data/demos"),
    cache_dir: Annotated[Path, typer.Option(help="encoded-feature cache")] = Path("cache"),
    video: Annotated[bool, typer.Option(help="save a rollout video of the first test episode")] = False,
    threads: Annotated[int, typer.Option(min=1, help="torch threads (1: run two sweeps side by side on 2 cores)")] = 1,
) -> None:
    """Run the benchmark: demos -> frozen encoder -> LIV head -> BC -> evaluation; prints the success table."""
    from rclip_policy.encoders import CheckpointError, MissingWeightsError, WeightsUnavailableError  # noqa: PLC0415
    from rclip_policy.pipeline import KitchenRunConfig, print_summary, run_kitchen, validate_config  # noqa: PLC0415

    try:
        tasks = tuple(expand_tasks(task))
        cfg = KitchenRunConfig(
            encoder=encoder, tasks=tasks, multitask=task == "all", seeds=_parse_seeds(seeds), demos=demos,
            episodes=episodes, val_episodes=val_episodes, steps=steps, eval_every=eval_every, liv_steps=liv_steps,
            head=head, camera=camera, image_size=image_size, mount_shift=mount_shift,
            bc_hidden=_parse_widths(bc_hidden), out=out, data_dir=data_dir,
            cache_dir=cache_dir, weights=weights, video=video, threads=threads,
        )
        try:
            validate_config(cfg)
        except ValueError as err:  # bad budgets or paths: the user's input, not a bug
            _fail(str(err))
        records = run_kitchen(cfg)
    except UnknownNameError as err:
        _fail(str(err))
    except (MissingWeightsError, WeightsUnavailableError, CheckpointError) as err:
        _fail(str(err), 1)
    except KeyboardInterrupt:
        console.print(f"interrupted: finished runs are kept under {out}/records; rerun the same command to resume")
        raise typer.Exit(130) from None
    print_summary(records)


@app.command("reward")
def reward_cmd(
    encoders: Annotated[str, typer.Option(help="comma-separated encoder names")] = "clip,alpha,robotic,robotic-notriplet",
    task: Annotated[str, typer.Option(help="task slug or 'all'")] = "all",
    demos: Annotated[int, typer.Option(min=1, help="held-out demonstrations per task")] = 5,
    out: Annotated[Path, typer.Option(help="where reward_quality.md/.json and the plot go")] = Path("results"),
    data_dir: Annotated[Path, typer.Option(help="demonstration datasets")] = Path("data/demos"),
    cache_dir: Annotated[Path, typer.Option(help="encoded-feature cache")] = Path("cache"),
) -> None:
    """Reward quality: Spearman rho of text-frame similarity with time along held-out demos, per encoder and task."""
    from rclip_policy.encoders import (  # noqa: PLC0415
        CheckpointError,
        MissingWeightsError,
        WeightsUnavailableError,
        resolve_encoder,
    )
    from rclip_policy.eval.reward_report import report_markdown, reward_report  # noqa: PLC0415

    try:
        tasks = expand_tasks(task)
        names = [resolve_encoder(e.strip()).name for e in encoders.split(",") if e.strip()]
        report = reward_report(names, tasks, demos, data_dir=data_dir, cache_dir=cache_dir, out=out)
    except UnknownNameError as err:
        _fail(str(err))
    except (MissingWeightsError, WeightsUnavailableError, CheckpointError) as err:
        _fail(str(err), 1)
    console.print(report_markdown(report))
    console.print(f"written to {out}/reward_quality.md, reward_quality.json, reward_similarity.png")


@app.command("table")
def table_cmd(
    run_dirs: Annotated[Optional[list[Path]], typer.Argument(help="run folders, record files or records.jsonl bundles (default: runs)")] = None,
    out: Annotated[Path, typer.Option(help="where the tables go")] = Path("results"),
) -> None:
    """Rebuild the success-rate tables (Markdown, CSV, bar plot, records.jsonl bundle) from stored run records."""
    from rclip_policy.eval.records import RecordError, load_records  # noqa: PLC0415
    from rclip_policy.eval.tables import build_tables  # noqa: PLC0415

    try:
        records = load_records(run_dirs or [Path("runs")])
    except RecordError as err:
        _fail(str(err), 1)
    if not records:
        _fail(f"no run records under {', '.join(map(str, run_dirs or ['runs']))}; run `rclip-bench kitchen` first", 1)
    for kind, path in build_tables(records, out).items():
        console.print(f"{kind}: {path}")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
