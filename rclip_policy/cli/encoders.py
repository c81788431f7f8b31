"""`rclip-bench encoders` (the registry, plug-ins included) and `rclip-bench encoders build` (the offline
default checkpoints)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from rclip_policy.cli.base import _fail, console, encoders_app, interrupted, listing, print_listing
from rclip_policy.envs.tasks import UnknownNameError, get_task
from rclip_policy.pretrain.config import STAGES, BuildConfig  # light: the defaults of `encoders build`'s options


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
    out: Annotated[Optional[Path], typer.Option(help="where the checkpoints go (default: WORK/weights; WORK/smoke-weights for --smoke). The shipped weights are rebuilt only when named: --out rclip_policy/weights")] = BuildConfig.out,
    smoke: Annotated[bool, typer.Option(help="a few steps per stage on a few renders (for tests and CI)")] = BuildConfig.smoke,
    work: Annotated[Path, typer.Option(help="training states (resume from here) and a non-shipped build's gate results")] = BuildConfig.work,
    data_root: Annotated[Path, typer.Option(help="rendered pretraining data (content-keyed cache)")] = BuildConfig.data_root,
    seed: Annotated[int, typer.Option(help="model-initialisation, batch and caption seed of every stage")] = BuildConfig.seed,
    device: Annotated[str, typer.Option(help="torch device of the training")] = BuildConfig.device,
    threads: Annotated[int, typer.Option(min=1, help="torch CPU threads")] = BuildConfig.threads,
    render_workers: Annotated[int, typer.Option(min=1, help="processes rendering the pretraining data")] = BuildConfig.render_workers,
    camera_jitter: Annotated[float, typer.Option(help="camera jitter of the training renders (0 = the fixed benchmark camera, as shipped)")] = BuildConfig.camera_jitter,
    texture: Annotated[Optional[float], typer.Option(help="largest surface recolouring of the training renders (material swaps and colour blends, the texture shift's change; default: the recipe's, 0.3 for v5, 0 before; at most 0.3)")] = BuildConfig.texture,
    scene: Annotated[str, typer.Option(help="scene version the pretraining data is drawn in (v1: every build so far; light-arm: a rendered step at ~0.6x; fast: ~0.4x) and the invariance gate renders in")] = BuildConfig.scene,
    exclude: Annotated[Optional[list[str]], typer.Option(help="leave this task's action clips out (zero-shot check; repeatable)")] = None,
    substitution: Annotated[str, typer.Option(help="Robotic-CLIP prompt substitution: replace (the paper, shipped) or add (experiment)")] = BuildConfig.substitution,
    gates: Annotated[bool, typer.Option(help="measure the quality gates afterwards")] = BuildConfig.gates,
    results: Annotated[Optional[Path], typer.Option(help="folder of encoders_gates.json and the plot (default: results/ for the shipped build, else --work)")] = BuildConfig.results,
    restart: Annotated[bool, typer.Option(help="start stages over instead of resuming (needed after changing a stage's settings or inputs)")] = BuildConfig.restart,
    recipe: Annotated[str, typer.Option(help="per-stage settings: v5 (a ResNet image tower from scratch, recoloured training surfaces), v4 (the shipped build: v3 with the adapter's text consistency), v3 (v2 continued with augmented views, distilled from v2) or v2 (the build of the tables made before 2026-12-21, from scratch); see results/encoders.md")] = BuildConfig.recipe,
    progress: Annotated[bool, typer.Option(help="progress bars")] = True,
) -> None:
    """Render the pretraining data and train CLIP-mini -> Alpha-CLIP-mini -> Robotic-CLIP-mini (resumable)."""
    import json  # noqa: PLC0415
    import logging  # noqa: PLC0415

    from rclip_policy.encoders import CheckpointError, MissingWeightsError  # noqa: PLC0415
    from rclip_policy.pretrain.build import build_encoders  # noqa: PLC0415
    from rclip_policy.pretrain.gates import gates_markdown  # noqa: PLC0415
    from rclip_policy.pretrain.loop import TrainingStateError  # noqa: PLC0415

    if out is None and not smoke and not exclude:  # BuildConfig's None is the shipped weights: only when named
        out = work / "weights"
    cfg = BuildConfig(stage=stage, out=out, work=work, data_root=data_root, smoke=smoke, seed=seed, device=device,
                      threads=threads, render_workers=render_workers, camera_jitter=camera_jitter, texture=texture, scene=scene,
                      exclude=tuple(exclude or ()), substitution=substitution, gates=gates, results=results,
                      restart=restart, recipe=recipe)
    from rclip_policy.pretrain.shift_ranges import check_build  # noqa: PLC0415

    try:
        check_build(cfg)  # bad options, and a recipe that would randomise into the held-out shifts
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
        interrupted("rendered shards and stage checkpoints are kept; rerun the same command to resume")
    gate_figures = result.pop("gates")
    console.print_json(json.dumps(result, default=str))
    if gate_figures:
        console.print(gates_markdown(gate_figures))


# ------------------------------------------------------------------------------------------------- kitchen
# KitchenRunConfig fields the CLI sets another way: `--task` gives both the tasks and whether one policy is
