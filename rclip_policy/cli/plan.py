"""`rclip-bench plan`: language-conditioned planning with the LIV reward (MPPI over the simulator), one row per
(encoder, head), plus the oracle-reward ceiling and the warm-start floor (``rclip_policy.planning``).

``--workers 1`` (the default) plans in this process, one unit after another, and never imports Ray;
``--workers N`` / ``--address`` runs each (row, task, planner seed) as a Ray task (``planning.parallel``), with
the same records."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from rclip_policy.cli.base import ADDRESS, CPUS_PER_RUN, GPUS_PER_RUN, RETRIES, _fail, app, console, expand_tasks, \
    fail_units, interrupted, listing, print_listing, run_units_cli
from rclip_policy.envs.tasks import UnknownNameError

__all__ = ["plan_configs", "plan_cmd"]


def _names(text: str, what: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError(f"no {what} in {text!r}")
    return names


def plan_configs(encoder: str | None, heads: str, reward: str, task: str, **kw: Any) -> list[Any]:
    """One ``planning.identity.ResolvedPlan`` per (encoder, head) (one for ``--reward oracle`` / ``none``): every row
    checked and resolved once, before any work (``resolve_plans``: all rows' values and names before torch, so a
    typo is refused in about a second); the layers below only read them.

    ``UnknownNameError`` / ``ValueError`` saying what is wrong."""
    from rclip_policy.pipeline.config import parse_seeds  # noqa: PLC0415 - no torch
    from rclip_policy.planning.config import PlanConfig, check_plan_config  # noqa: PLC0415
    from rclip_policy.planning.identity import resolve_plans  # noqa: PLC0415

    base = PlanConfig(tasks=tuple(expand_tasks(task)), reward=reward, seeds=parse_seeds(kw.pop("seeds")), **kw)
    if reward != "liv":
        cfgs = [base]
    elif encoder is None:
        check_plan_config(base)  # a bad value is named first, as with an encoder
        raise ValueError("--reward liv needs --encoder NAME[,NAME..] (see `rclip-bench encoders`)")
    else:
        cfgs = [replace(base, encoder=e, head=h) for e in _names(encoder, "encoders") for h in _names(heads, "heads")]
    return resolve_plans(cfgs)


def _summary(records: list[Any]) -> None:
    rows = []
    for r in records:
        secs = r.config["details"]["episode_seconds"]
        rows.append((r.encoder, r.task, str(r.seed), f"{sum(r.outcomes)}/{len(r.outcomes)}",
                     f"{sum(secs) / max(len(secs), 1):.0f}"))
    print_listing(listing(("row", "task", "seed", "successes", "s / episode"), rows, names=(0, 1)))


@app.command("plan")
def plan_cmd(
    encoder: Annotated[Optional[str], typer.Option(help="encoder(s), comma-separated (`rclip-bench encoders`); "
                                                     "not needed for --reward oracle / none")] = None,
    task: Annotated[str, typer.Option(help="task slug, or 'each' for every task")] = "open_microwave",
    seeds: Annotated[str, typer.Option(help="planner seeds: '0,1,2' or '0-2' (one record per task and seed)")] = "0",
    episodes: Annotated[int, typer.Option(help="planned test episodes per task and seed")] = 3,
    samples: Annotated[int, typer.Option(help="sampled action sequences per MPPI iteration (LIV: 128)")] = 16,
    horizon: Annotated[int, typer.Option(help="planning horizon in steps (VIP: 12; LIV: 50)")] = 12,
    iterations: Annotated[int, typer.Option(help="MPPI iterations per executed step")] = 1,
    episode_length: Annotated[int, typer.Option(help="executed steps per episode (LIV / VIP: 50)")] = 50,
    head: Annotated[str, typer.Option(help="identity (raw features: 'pre-trained'), liv (LIV head fine-tuned on "
                                           "the task's demos), or both: 'identity,liv'")] = "identity",
    reward: Annotated[str, typer.Option(help="liv (the protocol), oracle (joint distance: the ceiling) or none "
                                             "(warm start only: the floor)")] = "liv",
    temperature: Annotated[float, typer.Option(help="MPPI temperature kappa (trajopt: 5)")] = 5.0,
    noise_std: Annotated[float, typer.Option(help="std of the action perturbations before smoothing "
                                                 "(trajopt: 1)")] = 1.0,
    warm_start: Annotated[str, typer.Option(help="approach (the expert's first phase, in front of the object) or "
                                                 "reach (up to the contact position, before the grasp / push)")
                          ] = "approach",
    demos: Annotated[int, typer.Option(help="demos per task for --head liv")] = 25,
    liv_steps: Annotated[int, typer.Option(help="LIV-head optimiser steps for --head liv")] = 500,
    device: Annotated[str, typer.Option(help="torch device of the encoder and head")] = "cpu",
    out: Annotated[Path, typer.Option(help="records in OUT/records/<run_id>/record.json")] = Path("runs"),
    data_dir: Annotated[Path, typer.Option(help="demonstration datasets (for --head liv)")] = Path("data/demos"),
    cache_dir: Annotated[Path, typer.Option(help="encoded demo features (for --head liv)")] = Path("cache"),
    threads: Annotated[int, typer.Option(help="torch threads of each unit (and OpenMP / llvmpipe threads of "
                                              "each Ray worker)")] = 1,
    workers: Annotated[int, typer.Option(help="units side by side: 1 plans here, one unit after another; N > 1 "
                                              "runs each (row, task, seed) as a task on a local N-CPU Ray instance")
                       ] = 1,
    address: ADDRESS = None,
    cpus_per_run: CPUS_PER_RUN = 1.0,
    gpus_per_run: GPUS_PER_RUN = 0.0,
    retries: RETRIES = 1,
    progress: Annotated[bool, typer.Option(help="progress bars")] = True,
) -> None:
    """Plan with the LIV reward (MPPI over the ground-truth simulator, from a warm start) and record the
    successes; `rclip-bench table OUT` builds the planning table. Finished runs are reused: rerun to resume.

    With --workers N (or --address) each (row, task, planner seed) unit is a Ray task: the same records and run
    ids; a failing unit is retried (--retries), then reported while the others go on (exit 1); Ctrl-C keeps what
    finished. --cpus-per-run, --gpus-per-run and --retries apply to Ray runs only."""
    try:
        plans = plan_configs(encoder, head, reward, task, seeds=seeds, episodes=episodes, samples=samples,
                            horizon=horizon, iterations=iterations, episode_length=episode_length,
                            temperature=temperature, noise_std=noise_std, warm_start_kind=warm_start, demos=demos,
                            liv_steps=liv_steps,
                            device=device, out=out, data_dir=data_dir, cache_dir=cache_dir, threads=threads)
        options = _ray_options(workers, address, cpus_per_run, gpus_per_run, retries, progress)
    except (UnknownNameError, ValueError) as err:
        _fail(str(err))
    if options is None:
        _run(plans, progress)
    else:
        _run_on_ray(plans, options)
    console.print(f"`rclip-bench table {out}` builds the planning table", highlight=False)


def _ray_options(workers: int, address: str | None, cpus_per_run: float, gpus_per_run: float, retries: int,
                 progress: bool) -> Any:
    """The Ray options (checked), or None for the in-process path (one worker, no cluster)."""
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}: 1 plans in this process, one unit after another; "
                         "N > 1 runs N units side by side on a local Ray instance")
    if workers == 1 and address is None:
        return None
    from rclip_policy.pipeline.ray_units import SweepOptions  # noqa: PLC0415 - no Ray, no torch

    options = SweepOptions(workers=workers, address=address, cpus_per_run=cpus_per_run, gpus_per_run=gpus_per_run,
                           retries=retries, progress=progress)
    options.check()
    return options


def _weight_errors() -> tuple[type[Exception], ...]:
    from rclip_policy.common import errors  # noqa: PLC0415

    return (errors.MissingWeightsError, errors.WeightsUnavailableError, errors.CheckpointError,
            errors.EncoderContractError)


def _run(plans: list[Any], progress: bool) -> None:
    from rclip_policy.planning.run import plan_kitchen  # noqa: PLC0415

    records = []
    try:
        for plan in plans:
            records += plan_kitchen(plan, progress=progress)  # resolved once, by plan_configs
    except _weight_errors() as err:
        _fail(str(err), 1)
    except (UnknownNameError, ValueError) as err:
        _fail(str(err))
    except KeyboardInterrupt:
        interrupted("finished runs are kept; rerun the same command to resume")
    _summary(records)


def _run_on_ray(plans: list[Any], options: Any) -> None:
    from rclip_policy.planning import parallel  # noqa: PLC0415 - torch

    try:
        units = parallel.plan_units(plans)  # names and local checkpoints checked, finished units found: before Ray
    except _weight_errors() as err:
        _fail(str(err), 1)
    result = run_units_cli(units, lambda on_done: parallel.run_plan_units(units, options, on_done),
                           log_units=not options.progress)
    _summary(parallel.unit_records(units, result.records))
    if result.failures:
        fail_units(result.failures, len(units), plans[0].specs.folders.out / "plan-failures.log")
