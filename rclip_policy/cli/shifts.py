"""`rclip-bench shifts` (list the evaluation-time visual shifts, picture them) and `rclip-bench shift-table`
(tabulate shifted evaluations)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from rclip_policy.cli.base import EXIT_FAILED, _fail, app, console, default_out, listing, print_listing, show_markdown, \
    warn
from rclip_policy.envs.tasks import UnknownNameError, get_task


def _num(x: float | None) -> str:
    return "–" if x is None else f"{x:g}"


@app.command("shifts")
def shifts_cmd(
    picture: Annotated[Optional[Path], typer.Option(help="write a png of one frame per shift next to the canonical "
                                                         "frame (e.g. results/kitchen-shifts/shifts.png)")] = None,
    task: Annotated[str, typer.Option(help="task of the picture")] = "open_microwave",
    size: Annotated[int, typer.Option(min=16, help="frame size of the picture in pixels")] = 128,
    seed: Annotated[int, typer.Option(help="reset seed of the picture")] = 1_000_000,
    table: Annotated[Optional[list[Path]], typer.Option(hidden=True, help="deprecated: `rclip-bench shift-table`")
                     ] = None,
    out: Annotated[Optional[Path], typer.Option(hidden=True, help="deprecated: `rclip-bench shift-table --out`")
                   ] = None,
    checkpoint: Annotated[str, typer.Option(hidden=True)] = "best",
    resamples: Annotated[int, typer.Option(min=99, hidden=True)] = 9999,
) -> None:
    """List the visual shifts of `rclip-bench evaluate --shift` / `kitchen --eval-shift`: their parameters and
    default magnitudes, whether the encoders' pretraining randomised them; --picture shows them.
    `rclip-bench shift-table` tabulates shifted evaluations."""
    from rclip_policy.envs.shifts import SHIFTS  # noqa: PLC0415

    if table:
        warn("`rclip-bench shifts --table` is now `rclip-bench shift-table RUNS --out DIR`")
        shift_table_cmd(table, out=out, checkpoint=checkpoint, resamples=resamples)
        return
    from rclip_policy.pretrain.shift_ranges import family_ranges  # noqa: PLC0415

    held = family_ranges()
    rows = [(name, c.unit, _num(c.default), _num(c.maximum), c.pretraining,
             held[name].heldout + (f" ({', '.join(held[name].heldout_views)})" if held[name].heldout_views else ""))
            for name, c in SHIFTS.items()]
    print_listing(listing(("shift", "magnitude", "default", "max", "pretraining randomisation",
                           "held-out part (no pretraining sees it)"), rows))
    console.print("compose them: --shift camera=0.05,light=0.5 (a bare name takes its default)", highlight=False)
    if picture is not None:
        from rclip_policy.rollouts.shift_views import shift_picture  # noqa: PLC0415

        try:
            get_task(task)
        except UnknownNameError as err:
            _fail(str(err))
        console.print(f"wrote {shift_picture(picture, task, image_size=size, seed=seed)}", highlight=False)


@app.command("shift-table")
def shift_table_cmd(
    sources: Annotated[list[Path], typer.Argument(help="run folders / runs folders, or a table folder (its "
                                                       "records.jsonl + shifted.jsonl)")],
    out: Annotated[Optional[Path], typer.Option(help="where shifts.md / .csv (success, drops), robustness.md / .csv "
                                                     "(the drops of encoders compared) and their inputs go "
                                                     "(default: RUNS/shift-tables for one run folder; a curated "
                                                     "results/ folder only when named)")] = None,
    checkpoint: Annotated[str, typer.Option(help="best or final checkpoint")] = "best",
    resamples: Annotated[int, typer.Option(min=99, help="bootstrap resamples")] = 9999,
) -> None:
    """Tabulate shifted evaluations (`evaluate --shift`, `kitchen --eval-shift`) against the canonical ones:
    success per encoder x shift, the paired drop, and which encoder is measurably more robust."""
    from rclip_policy.eval.records import RecordError  # noqa: PLC0415
    from rclip_policy.eval.shift_tables import build_shift_tables  # noqa: PLC0415

    out = out if out is not None else default_out(sources, "shift-tables")
    try:
        paths = build_shift_tables(sources, out, checkpoint=checkpoint, n_resamples=resamples)
    except RecordError as err:
        _fail(str(err), EXIT_FAILED)
    except ValueError as err:
        _fail(str(err))
    for key in ("md", "robustness_md"):
        show_markdown(paths[key].read_text())
    console.print(f"wrote {', '.join(str(p) for p in paths.values())}", highlight=False)
