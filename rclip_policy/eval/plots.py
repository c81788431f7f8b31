"""The result plots, drawn from the tables' statistics (matplotlib's Agg canvas, no pyplot global state).

* ``plot_success_bars``: success per task and aggregate, one bar per encoder, titled with the checkpoint; the
  error bars are the 95% bootstrap intervals the tables report (episodes within seeds per task; runs within
  tasks for the aggregate), not the std over seeds (which is 0 with one seed).
* ``plot_curves``: mean validation success against the BC step, one line per encoder.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from rclip_policy.eval.records import RunRecord
    from rclip_policy.eval.tables import Summary

__all__ = ["bar_values", "success_bars_figure", "plot_success_bars", "plot_curves"]


def _figure(width: float, height: float):  # noqa: ANN202 - matplotlib types
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415 - matplotlib only when plotting
    from matplotlib.figure import Figure  # noqa: PLC0415

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)  # Agg without pyplot: no global backend switch
    return fig


def bar_values(s: Summary, encoder: str) -> tuple[list[float], list[float], list[float]]:
    """Means and the (below, above) lengths of the CI bars of ``encoder``, per task then the aggregate (%)."""
    means, below, above = [], [], []
    for t in s.tasks:
        c = s.cells.get((encoder, t))
        means.append(np.nan if c is None else 100 * c.mean)
        below.append(0.0 if c is None else 100 * (c.mean - c.ci_low))
        above.append(0.0 if c is None else 100 * (c.ci_high - c.mean))
    a = s.aggregates[encoder]
    means.append(100 * a.mean)
    below.append(100 * (a.mean - a.mean_ci[0]))
    above.append(100 * (a.mean_ci[1] - a.mean))
    return means, below, above


def success_bars_figure(s: Summary, checkpoint: str, label: Callable[[str], str] = str):  # noqa: ANN201
    """The bar plot of ``s`` (a matplotlib Figure); ``checkpoint`` (e.g. "best checkpoint") is in the title;
    ``label`` names a row in the legend."""
    cols = [*s.tasks, "aggregate"]
    fig = _figure(max(6.0, 1.6 * len(cols)), 4)
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(s.encoders))
    x = np.arange(len(cols))
    for i, e in enumerate(s.encoders):
        means, below, above = bar_values(s, e)
        ax.bar(x + (i - (len(s.encoders) - 1) / 2) * width, means, width, yerr=[below, above], capsize=2,
               label=label(e))
    ax.set_xticks(x, [c.replace("_", "\n") for c in cols], fontsize="small")
    ax.set_ylabel("test success rate (%)")
    ax.set_title(f"Test success, {checkpoint}\nerror bars: {100 * s.confidence:g}% bootstrap CI", fontsize="medium")
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.0, 1.0))  # outside: bars reach 100%
    return fig


def plot_success_bars(s: Summary, path: Path, checkpoint: str, label: Callable[[str], str] = str) -> Path:
    """``success_bars_figure`` saved as a PNG at ``path``."""
    success_bars_figure(s, checkpoint, label).savefig(path, dpi=120, bbox_inches="tight")
    return path


def plot_curves(records: Sequence[RunRecord], path: Path, label: Callable[[str], str] = str) -> Path | None:
    """Mean (over records) validation success against BC step, one line per encoder; None without curves."""
    curves: dict[str, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        for step, success in r.eval_curve:
            curves[r.row][int(step)].append(float(success))
    if not curves:
        return None
    fig = _figure(6, 4)
    ax = fig.add_subplot()
    for enc in sorted(curves):
        steps = sorted(curves[enc])
        ax.plot(steps, [100 * float(np.mean(curves[enc][k])) for k in steps], marker="o", label=label(enc))
    ax.set_xlabel("BC step")
    ax.set_ylabel("validation success (%)")
    ax.set_ylim(-2, 102)
    ax.set_title("Validation success during BC training (mean over runs)", fontsize="medium")
    ax.legend(fontsize="small")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path
