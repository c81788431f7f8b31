"""What ``rclip-bench kitchen`` prints at the end: the success tables of the best and the final checkpoint, and
where the records, demos, feature cache and videos are (and which records were reused rather than rerun)."""

from __future__ import annotations

from collections.abc import Collection, Sequence

from rclip_policy.data.demos import dataset_dir
from rclip_policy.eval.records import RunRecord
from rclip_policy.eval.stats import CellStats
from rclip_policy.common.rows import CEILING, FLOOR, row_label
from rclip_policy.eval.tables import Summary, final_checkpoint_records, format_cell, summarize
from rclip_policy.pipeline.identity import ResolvedRun

__all__ = ["print_summary", "summary_text", "describe_outputs"]



def _cell(c: CellStats | None) -> str:
    return format_cell(c, std=c is None or c.n_seeds > 1)  # one seed has no spread: no "± 0.0"


def _table(s: Summary) -> str:
    header = ["encoder", *s.tasks] + (["mean over tasks"] if len(s.tasks) > 1 else [])
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for e in s.encoders:
        cells = [_cell(s.cells.get((e, t))) for t in s.tasks]
        if len(s.tasks) > 1:
            a = s.aggregates[e]
            cells.append(f"{100 * a.mean:.1f} [{100 * a.mean_ci[0]:.1f}, {100 * a.mean_ci[1]:.1f}]")
        lines.append("| " + " | ".join([row_label(e), *cells]) + " |")
    return "\n".join(lines) + "\n"


def _legend(s: Summary) -> str:
    one_seed = all(c.n_seeds == 1 for c in s.cells.values())
    spread = "one seed, so no spread over seeds" if one_seed else "± std over seeds where a cell has several"
    return f"Test success (%): mean ({spread}) [95% bootstrap CI over episodes] n=test episodes"


def summary_text(records: Sequence[RunRecord], *, n_resamples: int = 9999) -> str:
    """Markdown: the best checkpoint's table, then the final checkpoint's (when the records have one)."""
    if not records:
        return "no records\n"
    best = summarize(records, n_resamples=n_resamples)
    steps = sorted({d["best_step"] for r in records if "best_step" in (d := r.config.get("details") or {})})
    at = "" if not steps else f", BC step {steps[0]}" if len(steps) == 1 else f", BC steps {steps[0]}-{steps[-1]}"
    text = f"**Best checkpoint** (highest validation success during BC{at}). {_legend(best)}\n\n" + _table(best)
    if any("final_outcomes" in (r.config.get("details") or {}) for r in records):
        final = summarize(final_checkpoint_records(records), n_resamples=n_resamples)
        note = " The expert has no checkpoints: the same outcomes." if CEILING in final.encoders else ""
        text += f"\n**Final checkpoint** (last BC step), same test episodes.{note}\n\n" + _table(final)
    return text


def print_summary(records: Sequence[RunRecord], *, echo: bool = True, n_resamples: int = 9999) -> str:
    """``summary_text`` of ``records``, printed (rendered Markdown) when ``echo``; returns the Markdown.

    Mean and std are over seeds, the CI is a bootstrap over episodes within seeds (``eval.tables.summarize``).
    """
    text = summary_text(records, n_resamples=n_resamples)
    if echo:
        from rich.console import Console  # noqa: PLC0415
        from rich.markdown import Markdown  # noqa: PLC0415

        Console().print(Markdown(text))
    return text


def describe_outputs(run: ResolvedRun, records: Sequence[RunRecord], reused: Collection[str] = ()) -> str:
    """Where the run's outputs are, one line each; ``reused``: run ids found finished before this call."""
    n_old = sum(r.run_id in reused for r in records)
    folders, records_dir = run.specs.folders, run.records_dir
    if records and n_old == len(records):
        lines = [f"records: all {n_old} reused from {records_dir}/ (finished earlier; nothing was rerun; "
                 f"delete a run's folder to redo it)"]
    else:
        lines = [f"records: {records_dir}/ ({len(records) - n_old} new" + (f", {n_old} reused)" if n_old else ")")]
    encoders = {r.encoder for r in records}
    if encoders - {CEILING}:
        demo_dirs = [d for t in run.tasks if (d := dataset_dir(run.specs.demos.config(t), folders.data_dir)).exists()]
        if demo_dirs:
            lines.append("demos: " + ", ".join(f"{d}/" for d in demo_dirs))
    if encoders - {CEILING, FLOOR}:
        lines.append(f"feature cache: {folders.cache_dir}/")
    videos = [v for r in records if (v := (r.config.get("details") or {}).get("video"))]
    if videos:
        lines.append("videos: " + ", ".join(videos))
    lines.append(f"tables: rclip-bench table {folders.out}")
    return "\n".join(lines) + "\n"
