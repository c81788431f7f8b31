"""`rclip-bench encoders gates`: the invariance gate (the fourth quality gate) on any encoder, plug-ins included."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from rclip_policy.cli.base import _fail, console, encoders_app
from rclip_policy.common.errors import UnknownNameError
from rclip_policy.envs.scenes import DEFAULT_SCENE

DEFAULT_ENCODERS = ("clip", "alpha", "robotic", "robotic-notriplet")


def _tasks(text: str) -> tuple[str, ...]:
    from rclip_policy.envs.tasks import task_names  # noqa: PLC0415

    return tuple(task_names()) if text == "all" else tuple(t.strip() for t in text.split(",") if t.strip())


def _runs(names: list[str], weights: str | None, device: str = "cpu") -> dict[str, Any]:
    """key -> each encoder resolved once (``encoder_source.ResolvedEncoder``); the key is the encoder's label, with
    the shipped build's version (``clip@v2``) when its weights are a known build (``encoders.versions``), else with
    ``(weights)`` if given."""
    from rclip_policy.encoders.versions import build_in, split_version  # noqa: PLC0415
    from rclip_policy.encoders.weights import WEIGHTS_DIR, parse_weights  # noqa: PLC0415
    from rclip_policy.common.rows import KITCHEN_BASELINES  # noqa: PLC0415
    from rclip_policy.pipeline.encoder_source import EncoderChoice, resolve_encoder_choice  # noqa: PLC0415

    if weights is not None and len(names) != 1:
        raise ValueError("--weights applies to one --encoder")
    out = {}
    for name in names:
        run = resolve_encoder_choice(EncoderChoice(name, weights=weights, device=device))
        label, version = run.label, None
        if label in KITCHEN_BASELINES:
            raise ValueError(f"{name!r} has no image features; give frozen encoders")
        spec = run.image.weights
        try:
            part = parse_weights(spec)[0] if spec else None
        except UnknownNameError:  # a plug-in's own weight string
            part = None
        if part is not None and part.scheme == "shipped":
            base, version = split_version(part.target)
            version = version or build_in(base, WEIGHTS_DIR)
        out[f"{label}@{version}" if version else label + (f" ({weights})" if weights else "")] = run
    return out


def _build(runs: dict[str, Any]) -> dict[str, Any]:
    """key -> the encoder built as a policy run builds it (checked before any rendering)."""
    from rclip_policy.pipeline.encoder_source import build_run_encoder, check_local_weights  # noqa: PLC0415

    for run in runs.values():
        check_local_weights(run)
    return {key: build_run_encoder(run) for key, run in runs.items()}


def write_gates_json(path: Path, results: dict[str, dict[str, Any]]) -> Path:
    """Merge ``results`` into the ``invariance`` entry of a gates JSON (``encoders_gates.json``'s format)."""
    from rclip_policy.common.io import atomic_write_text  # noqa: PLC0415
    from rclip_policy.common.provenance import git_commit, machine_facts  # noqa: PLC0415

    made = {"commit": git_commit(Path(__file__).resolve().parents[2]), "cpu": machine_facts()["cpu"]}
    prev = json.loads(path.read_text()) if path.is_file() else {}
    prev.setdefault("invariance", {}).update({k: v | {"made": made} for k, v in results.items()})
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(prev, indent=1, default=str))
    return path


@encoders_app.command("gates")
def encoders_gates_cmd(
    encoder: Annotated[Optional[list[str]], typer.Option(help="encoder name, plug-in or timm:<model> (repeatable; "
                                                              "default: clip, alpha, robotic, robotic-notriplet)")] = None,
    weights: Annotated[Optional[str], typer.Option(help="weight source of the one --encoder (e.g. shipped:clip-mini@v2, file:PATH)")] = None,
    tasks: Annotated[str, typer.Option(help="comma-separated task slugs, or 'all'")] = "all",
    seeds: Annotated[int, typer.Option(min=2, help="expert episodes per task (test seeds 1_000_000 + 0..N-1)")] = 3,
    frames: Annotated[int, typer.Option(min=3, help="kept states per episode, evenly spaced")] = 10,
    image_size: Annotated[int, typer.Option(min=16, help="rendered frame size in pixels (the benchmark's: 128)")] = 128,
    heldout: Annotated[bool, typer.Option(help="also the held-out part of each shift family "
                                                "(rclip_policy/pretrain/shift_ranges.py)")] = True,
    scene: Annotated[str, typer.Option(help="scene version of the canonical and shifted renders (the scene the "
                                            "encoders are used in)")] = DEFAULT_SCENE,
    compare_scene: Annotated[Optional[list[str]], typer.Option(help="also render the same states in this other scene "
                                                                    "version (e.g. light-arm; repeatable): reported "
                                                                    "beside the gate's views, not part of its "
                                                                    "verdict")] = None,
    json_out: Annotated[Optional[Path], typer.Option("--json", help="merge the results into this gates JSON "
                                                                    "(its 'invariance' entry), e.g. "
                                                                    "results/encoders_gates.json")] = None,
    threads: Annotated[int, typer.Option(min=1, help="torch CPU threads")] = 1,
    device: Annotated[str, typer.Option(help="torch device of the encoders (cpu, cuda, cuda:N)")] = "cpu",
) -> None:
    """The invariance gate: on expert states of the tasks, how far camera=0.003 / 0.01, light=0.3, texture=0.15 and
    a 2-pixel roll move each encoder's image features and BC input, against the between-episode reference. Met
    when every view's displacement ratio is <= the reference's and its nearest-frame match is >= 0.6."""
    import torch  # noqa: PLC0415

    from rclip_policy.common.errors import MissingWeightsError  # noqa: PLC0415
    from rclip_policy.pipeline.encoder_source import encoder_identity  # noqa: PLC0415
    from rclip_policy.common.seeds import eval_seeds  # noqa: PLC0415
    from rclip_policy.pretrain import invariance as inv  # noqa: PLC0415
    from rclip_policy.pretrain.shift_ranges import heldout_views  # noqa: PLC0415

    names = list(encoder or DEFAULT_ENCODERS)
    try:
        cfg = inv.gate_views_config(heldout=heldout, tasks=_tasks(tasks), seeds=tuple(eval_seeds(seeds)),
                                    frames=frames, image_size=image_size, scene=scene,
                                    scenes=tuple(compare_scene or ()))
        torch.set_num_threads(threads)
        runs = _runs(names, weights, device)
        built = _build(runs)
    except (ValueError, UnknownNameError, MissingWeightsError) as err:
        _fail(str(err.args[0]) if err.args else str(err))
    results = inv.measure_invariance(built, cfg, heldout=heldout_views() if heldout else (),
                                     log=lambda m: console.print(m, highlight=False))
    for key, run in runs.items():
        results[key] |= {"encoder": run.choice.encoder, **encoder_identity(run)}
    typer.echo(inv.invariance_markdown(results))  # plain: a piped rich console would wrap the table's rows
    if json_out is not None:
        console.print(f"wrote {write_gates_json(json_out, results)}", highlight=False)
