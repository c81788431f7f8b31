"""`rclip-bench tasks` and `rclip-bench demos`: the task registry and scripted demonstrations."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from rclip_policy.cli.base import _fail, app, console, expand_tasks, interrupted, listing, print_listing, warn
from rclip_policy.envs.scenes import DEFAULT_SCENE, check_scene, scene_names
from rclip_policy.envs.tasks import TASKS, UnknownNameError
from rclip_policy.experts.versions import DEFAULT_EXPERT, expert_names


@app.command("tasks")
def tasks_cmd() -> None:
    """List the benchmark tasks with instruction, object, horizon and success rule."""
    rows = [(t.slug, t.instruction, f"{t.object_name} ({', '.join(t.object_bodies)})", str(t.horizon), t.success_rule)
            for t in TASKS.values()]
    print_listing(listing(("task", "instruction", "object (mask bodies)", "horizon", "success rule"), rows))


@app.command("demos")
def demos_cmd(
    task: Annotated[str, typer.Option(help="task slug or 'each' (every task)")] = "each",
    demos: Annotated[int, typer.Option(min=1, help="demonstrations (successful episodes) per task")] = 50,
    noise: Annotated[float, typer.Option(min=0.0, help="expert action-noise std")] = 0.1,
    image_size: Annotated[int, typer.Option(min=16, help="frame size (pixels)")] = 128,
    camera: Annotated[str, typer.Option(help="camera name")] = "default",
    out: Annotated[Path, typer.Option(help="folder of the Minari datasets")] = Path("data/demos"),
    first_seed: Annotated[int, typer.Option(help="reset seed of the first attempt")] = 0,
    keep_failures: Annotated[bool, typer.Option(help="also keep unsuccessful episodes")] = False,
    mount_shift: Annotated[float, typer.Option(min=0.0, help="reset shift of the robot's mount, +- metres")] = 0.04,
    expert: Annotated[str, typer.Option(help=f"scripted expert version: {', '.join(expert_names())} (v1: the "
                                             "original, of every table before issue 30)")] = DEFAULT_EXPERT,
    scene: Annotated[str, typer.Option(help=f"scene version the frames are rendered in: {', '.join(scene_names())} "
                                            "(docs/rendering.md)")] = DEFAULT_SCENE,
    episodes: Annotated[Optional[int], typer.Option(min=1, hidden=True, help="deprecated: --demos")] = None,
) -> None:
    """Collect scripted-expert demonstrations as local Minari datasets (resumable: rerun after Ctrl-C)."""
    if episodes is not None:  # --episodes is test episodes in kitchen, plan and evaluate
        warn("`demos --episodes N` is spelled `--demos N` (as in kitchen); --episodes means test episodes elsewhere")
        demos = episodes
    from rclip_policy.data.demos import DatasetError, DemoConfig, collect_demos  # noqa: PLC0415
    from rclip_policy.envs.render import camera_names  # noqa: PLC0415

    try:
        check_scene(scene)
    except (UnknownNameError, ValueError) as err:  # a typo, or the scene's decimation library is missing
        _fail(str(err))
    try:
        slugs = expand_tasks(task)
        if camera not in camera_names():
            raise UnknownNameError(f"unknown camera {camera!r}; valid cameras: {', '.join(camera_names())}")
        for slug in slugs:
            cfg = DemoConfig(slug, demos, noise, image_size, camera, first_seed, keep_failures,
                             mount_shift=mount_shift, expert=expert, scene=scene)
            console.print(f"{slug}: {collect_demos(cfg, out)}")
    except UnknownNameError as err:
        _fail(str(err))
    except DatasetError as err:
        _fail(str(err), 1)
    except KeyboardInterrupt:
        interrupted("finished episodes are kept; rerun the same command to resume")

