"""Reward quality per encoder and task: does text-frame similarity rise along held-out demonstrations?

This is LIV's reward check and the paper's similarity analysis on the benchmark's own tasks: for each encoder
(raw frozen features, i.e. the identity LIV head), each task and each held-out demonstration, the Spearman rank
correlation between time and ``cos(phi(o_t), psi(l))`` (``baselines.reward.reward_quality``). A good language
reward has rho near +1: its potential rises as the task progresses.

Held-out demonstrations are scripted-expert episodes from reset seeds ``HELDOUT_DEMO_SEED`` onwards, disjoint
from the training demos (0..), the test (1,000,000..) and validation (2,000,000..) resets and the encoder
pretraining clips (3,000,000..). Frame-dependent text (Robotic-CLIP) is encoded from (first, current) frame,
as in training and evaluation.

    report = reward_report(["clip", "alpha", "robotic"], ["open_microwave"], out="results")
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
import numpy as np

from rclip_policy.baselines.reward import reward_quality, similarity_curves
from rclip_policy.common.seeds import HELDOUT_DEMO_SEED_OFFSET
from rclip_policy.data.demos import DemoConfig, collect_demos, load_demos
from rclip_policy.rollouts.feature_cache import cached_features, dataset_identity

__all__ = ["HELDOUT_DEMO_SEED", "RewardReport", "reward_report", "report_markdown"]

HELDOUT_DEMO_SEED = HELDOUT_DEMO_SEED_OFFSET


@dataclass
class RewardReport:
    """Per (encoder, task): the Spearman rho of every held-out demo and the mean similarity curve.

    Attributes:
        rho: encoder -> task -> per-demo rho (NaN for a constant curve).
        curves: encoder -> task -> mean cos similarity on a 0..1 progress grid (``GRID`` points).
        demos: held-out demos per task; first_seed: their first reset seed.
    """

    rho: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    curves: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    demos: int = 0
    first_seed: int = HELDOUT_DEMO_SEED

    def mean_rho(self, encoder: str, task: str | None = None) -> float:
        """Mean rho over a task's demos, or over every demo of every task."""
        values = self.rho[encoder][task] if task else [r for v in self.rho[encoder].values() for r in v]
        return float(np.nanmean(values)) if values else float("nan")


GRID = 21


def _mean_curve(curves: Sequence[np.ndarray]) -> list[float]:
    """Average of curves of different lengths, each resampled to ``GRID`` points of normalised time."""
    grid = np.linspace(0.0, 1.0, GRID)
    return np.mean([np.interp(grid, np.linspace(0.0, 1.0, len(c)), c) for c in curves], axis=0).tolist()


def reward_report(encoders: Sequence[str], tasks: Sequence[str], demos: int = 5, *,
                  first_seed: int = HELDOUT_DEMO_SEED, image_size: int = 128, camera: str = "default",
                  data_dir: str | Path = "data/demos", cache_dir: str | Path = "cache", device: str = "cpu",
                  out: str | Path | None = None, progress: bool = True) -> RewardReport:
    """Collect (or reuse) ``demos`` held-out demos per task, encode them per encoder, score them.

    With ``out``, writes ``reward_quality.md``, ``reward_quality.json`` and ``reward_similarity.png`` there.
    """
    from rclip_policy.encoders import build_encoder, check_encoder  # noqa: PLC0415 - open_clip import only when needed
    from rclip_policy.encoders.contract import declared  # noqa: PLC0415

    report = RewardReport(demos=demos, first_seed=first_seed)
    built = {}
    for name in encoders:  # every encoder built and probed before minutes of demo collection
        built[name] = build_encoder(name, device=device, seed=0)
        check_encoder(built[name])
        if not declared(built[name]).text_in_image_space:
            raise ValueError(f"the reward report scores cos(image, instruction); encoder {name!r} has no text "
                             "tower in its image space (image-only encoders have no LIV reward of their own)")
    datasets = {t: collect_demos(DemoConfig(t, episodes=demos, image_size=image_size, camera=camera,
                                            first_seed=first_seed), data_dir, progress=progress) for t in tasks}
    for name, encoder in built.items():
        report.rho[name], report.curves[name] = {}, {}
        for task, ds in datasets.items():
            res = cached_features(encoder, lambda ds=ds: load_demos(ds), cache_dir, dataset_identity(ds),
                                  image_size=image_size, progress=progress, label=f"{name} {ds.name}")
            img = [f.image for f in res.features]
            txt = [f.text if len(f.text) > 1 else f.text[0] for f in res.features]
            report.rho[name][task] = [float(r) for r in reward_quality(img, txt)]
            report.curves[name][task] = _mean_curve(similarity_curves(img, txt))
    if out is not None:
        write_report(report, out)
    return report


def report_markdown(report: RewardReport) -> str:
    """Encoders x tasks table of mean Spearman rho (and the all-demo mean)."""
    tasks = list(next(iter(report.rho.values())).keys()) if report.rho else []
    head = ["encoder", *tasks, "mean"]
    lines = [f"Spearman rho between time and cos(image, instruction) along {report.demos} held-out expert demos "
             f"per task (reset seeds {report.first_seed}..); raw frozen features.\n",
             "| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for enc in report.rho:
        cells = [f"{report.mean_rho(enc, t):+.2f}" for t in tasks]
        lines.append("| " + " | ".join([enc, *cells, f"{report.mean_rho(enc):+.2f}"]) + " |")
    return "\n".join(lines) + "\n"


def _plot(report: RewardReport, path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    tasks = list(next(iter(report.curves.values())).keys())
    fig = Figure(figsize=(3.2 * len(tasks), 3.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(tasks), squeeze=False)[0]
    grid = np.linspace(0.0, 1.0, GRID)
    for ax, task in zip(axes, tasks):
        for enc, curves in report.curves.items():
            ax.plot(grid, curves[task], label=f"{enc} ({report.mean_rho(enc, task):+.2f})")
        ax.set_title(task, fontsize="small")
        ax.set_xlabel("progress t/T")
        ax.legend(fontsize="x-small")
    axes[0].set_ylabel("mean cos(image, instruction)")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path


def write_report(report: RewardReport, out: str | Path) -> dict[str, Path]:
    """``reward_quality.md`` / ``.json`` and ``reward_similarity.png`` under ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"md": out / "reward_quality.md", "json": out / "reward_quality.json", "plot": out / "reward_similarity.png"}
    paths["md"].write_text(report_markdown(report), encoding="utf-8")
    paths["json"].write_text(json.dumps(asdict(report), indent=1), encoding="utf-8")
    _plot(report, paths["plot"])
    return paths
