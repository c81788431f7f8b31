"""What each visual shift does, to look at: the first frame of one task under every shift next to the canonical
frame (``rclip-bench shifts --picture results/kitchen-shifts/shifts.png``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.envs.shifts import SHIFTS, ShiftSet, as_shift_set

__all__ = ["default_shift_sets", "shift_frames", "shift_picture"]


def default_shift_sets() -> list[ShiftSet]:
    """One set per registered shift at its default magnitude."""
    return [ShiftSet((cls(cls.default),)) for cls in SHIFTS.values()]


def shift_frames(task: str, shifts: Sequence[ShiftSet | str], image_size: int = 128,
                 seed: int = 1_000_000) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Label -> (first RGB frame, its task mask) after ``reset(seed=seed)``: ``canonical`` first, then each
    shift, all from one env (so each reset also shows that nothing leaks from the previous shift)."""
    env = KitchenPixelEnv(task, image_size=image_size)
    try:
        out = {}
        for shift in [None, *shifts]:
            env.shift = as_shift_set(shift)
            obs, _ = env.reset(seed=seed)
            out["canonical" if shift is None else env.shift.label] = (obs["pixels"], obs["mask"])
        return out
    finally:
        env.close()


def shift_picture(path: str | Path, task: str = "open_microwave", shifts: Sequence[ShiftSet | str] | None = None,
                  image_size: int = 128, seed: int = 1_000_000) -> Path:
    """One frame per shift next to the canonical frame (top row) and the task's mask outline; writes a png."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    frames = shift_frames(task, default_shift_sets() if shifts is None else shifts, image_size, seed)
    fig, axes = plt.subplots(1, len(frames), figsize=(2.2 * len(frames), 2.5), squeeze=False)
    for ax, (label, (rgb, mask)) in zip(axes[0], frames.items()):
        ax.imshow(rgb)
        if mask.any():
            ax.contour(mask, levels=[0.5], colors="yellow", linewidths=0.6)
        ax.set_title(label, fontsize=8)
        ax.axis("off")
    fig.suptitle(f"{task}, test seed {seed}: shifts at their default magnitudes (yellow: task mask)", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
