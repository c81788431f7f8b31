"""`rclip-bench kitchen` (options generated from ``KitchenRunConfig``) and `rclip-bench evaluate` (re-test saved
policies)."""

from __future__ import annotations

import inspect
import types
import typing
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from rclip_policy.cli.base import EXIT_FAILED, MULTI_TASK, _fail, app, check_weight_files, console, \
    expand_tasks, interrupted, listing, print_listing, show_markdown
from rclip_policy.envs.tasks import UnknownNameError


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
    return KitchenRunConfig(tasks=tuple(expand_tasks(task, multi=True)), multitask=task in ("all", MULTI_TASK), **kw)


# `kitchen --smoke`: the whole pipeline at a budget that shows it works in about a minute (not a result)
SMOKE = {"demos": 3, "episodes": 1, "val_episodes": 0, "steps": 300, "eval_every": 300, "liv_steps": 50,
         "out": Path("runs/smoke")}


def smoke_values(values: dict[str, Any]) -> dict[str, Any]:
    """``values`` with the ``SMOKE`` budget in place of every option left at its default (options given keep
    their value: ``--smoke --encoder clip --episodes 4``)."""
    from rclip_policy.pipeline.config import KitchenRunConfig, settings  # noqa: PLC0415 - no torch

    fields = settings(KitchenRunConfig)
    out = dict(values)
    for name, small in SMOKE.items():
        default = fields[name][0]
        if name not in out or out[name] == default or str(out[name]) == str(default):
            out[name] = small
    return out


def kitchen_cmd(task: str = "open_microwave", smoke: bool = False, **values: Any) -> None:
    """Run the benchmark: demos -> frozen encoder -> LIV head -> BC -> evaluation -> success tables.

    Prints the tables of the best and the final checkpoint and where the records, demos and feature cache are.
    Finished runs are reused: rerun the same command to resume. --smoke: the same pipeline at a tiny budget
    (3 demos, 300 BC steps, 1 test episode, records in runs/smoke), about a minute on 2 cores."""
    from rclip_policy.pipeline.config import check_settings  # noqa: PLC0415 - no torch yet

    from rclip_policy.common.errors import CheckpointError, MissingWeightsError  # noqa: PLC0415 - light

    try:
        cfg = kitchen_config(task, smoke_values(values) if smoke else values)
        check_settings(cfg)  # bounds, seeds, task names, folders: before the heavy imports
        check_weight_files(cfg.weights)  # (encoder names: looked up once, by resolve_run, also before torch)
    except (MissingWeightsError, CheckpointError) as err:  # before ValueError: the inputs, not a typo (exit 1)
        _fail(str(err), EXIT_FAILED)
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
            run = pipeline.resolve_run(cfg)  # once: encoder names (no torch yet), text source, head, device, run ids
        except ValueError as err:  # conflicting options (e.g. --text onehot with --text-encoder): the user's input
            _fail(str(err))
        reused = pipeline.finished_runs(run)
        if reused:
            console.print(f"reusing {len(reused)} finished run record(s) from {cfg.out / 'records'}/ "
                          "(same settings; delete a run's folder to redo it)")
        records = pipeline.run_kitchen(run)
    except UnknownNameError as err:
        _fail(str(err))
    except (MissingWeightsError, WeightsUnavailableError, CheckpointError, EncoderContractError) as err:
        _fail(str(err), 1)
    except KeyboardInterrupt:
        interrupted(f"finished runs are kept under {cfg.out}/records, and so is a policy whose "
                      "training had finished; rerun the same command to resume (without training it again)")
    show_markdown(pipeline.print_summary(records, echo=False))
    console.print(pipeline.describe_outputs(run, records, reused), highlight=False)


def _register_kitchen() -> None:
    from rclip_policy.pipeline.config import KitchenRunConfig  # noqa: PLC0415

    task = inspect.Parameter("task", inspect.Parameter.KEYWORD_ONLY, default="open_microwave", annotation=Annotated[
        str, typer.Option(help="task slug; 'each': one policy per task; 'multi': one multi-task policy over the "
                               "five tasks")])
    smoke = inspect.Parameter("smoke", inspect.Parameter.KEYWORD_ONLY, default=False, annotation=Annotated[
        bool, typer.Option("--smoke", help="a tiny budget that shows the pipeline works in about a minute: "
                                           + ", ".join(f"--{k.replace('_', '-')} {v}" for k, v in SMOKE.items())
                                           + " (options given keep their value)")])
    kitchen_cmd.__signature__ = inspect.Signature([task, smoke, *config_options(KitchenRunConfig, KITCHEN_DERIVED)])
    app.command("kitchen")(kitchen_cmd)


_register_kitchen()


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
    eval_workers: Annotated[Optional[int], typer.Option(min=0, help="processes that run the episodes (0: one per "
                                                                   "core; 1: this process); same outcomes")] = None,
    threads: Annotated[int, typer.Option(min=1, help="torch threads while it lasts")] = 1,
    shift: Annotated[Optional[str], typer.Option(help="test under a visual shift, e.g. camera=0.05,light=0.5 "
                                                      "(`rclip-bench shifts` lists them); own files, never merged "
                                                      "into the record")] = None,
) -> None:
    """Re-test finished runs' saved policies on more (or other) test episodes, without retraining.

    Writes RUN/eval-<K>-<N>-<checkpoint>.json beside each record; `rclip-bench table` merges them per test seed.
    With --shift: RUN/eval-<K>-<N>-<checkpoint>-<shift>.json, for `rclip-bench shift-table`.
    Reruns skip finished evaluations."""
    from rclip_policy.envs.shifts import ShiftSet  # noqa: PLC0415
    from rclip_policy.pipeline.config import check_device  # noqa: PLC0415 - no torch yet

    if shift is not None:
        try:
            shift = ShiftSet.parse(shift).label
        except (ValueError, UnknownNameError) as err:
            raise typer.BadParameter(str(err), param_hint="--shift") from None

    if device is not None:
        try:
            check_device(device)
        except ValueError as err:
            raise typer.BadParameter(str(err), param_hint="--device") from None
    _evaluate(runs, episodes=episodes, first_episode=first_episode, checkpoint=checkpoint, out=out, device=device,
              eval_envs=eval_envs, eval_workers=eval_workers, threads=threads, shift=shift)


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
        interrupted("finished evaluations are kept; rerun the same command to resume")
    rows = []
    for e in results:
        seeds = e.record.config["details"]["test_seeds"]
        again = f"{e.agree}/{e.overlap}" if e.overlap else "–"
        rows.append((e.run_id, e.checkpoint, f"{seeds[0]}-{seeds[-1]}", f"{100 * e.record.success:.1f}%",
                     "reused" if e.reused else "new", again))
    print_listing(listing(("run", "checkpoint", "test seeds", "success", "file", "same as before"), rows))
    if kw.get("shift"):
        console.print(f"shift {kw['shift']}: `rclip-bench shift-table {kw['out']}` tabulates the shifted "
                      "evaluations against the canonical ones", highlight=False)
        return
    console.print(f"`rclip-bench table {kw['out']}` rebuilds the tables with these episodes", highlight=False)


