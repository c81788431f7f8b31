"""What each built checkpoint records about how it was made (its JSON's ``provenance``), and the build's timing.

A checkpoint's provenance holds its stage settings, data recipe, git commit (:func:`rclip_policy.common.provenance
.git_state`, leaving the shipped weights folder out: a build into it rewrites those files itself), environment,
training metrics and its ``build_tag`` (:mod:`.tags`). ``<work>/timing.json`` adds up the wall time per stage over
resumed runs.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from rclip_policy.common.io import atomic_write_json, atomic_write_text
from rclip_policy.common.provenance import git_state
from rclip_policy.encoders.checkpoint import checkpoint_paths
from rclip_policy.encoders.weights import WEIGHTS_DIR
from rclip_policy.pretrain.config import BuildConfig
from rclip_policy.pretrain.data import SIZES, PretrainData

__all__ = ["data_recipe", "environment", "code_version", "code_at_start", "stage_provenance", "update_json", "mtime",
           "read_timing", "add_timing"]

REPO_ROOT = Path(__file__).resolve().parents[2]


def data_recipe(data: PretrainData, size: str) -> dict[str, Any]:
    """The size and, per dataset, its folder, recipe and shard count (from its manifest)."""
    out: dict[str, Any] = {"size": size, "sizes": asdict(SIZES[size])}
    for key, folder in asdict(data).items():
        folder = Path(folder)
        manifest = json.loads((folder / "manifest.json").read_text())
        out[key] = {"folder": folder.name, "recipe": manifest.get("recipe"), "num_shards": manifest.get("num_shards")}
    return out


def environment(threads: int | None) -> dict[str, Any]:
    import open_clip

    return {"torch": torch.__version__, "open_clip": open_clip.__version__, "python": platform.python_version(),
            "threads": threads or torch.get_num_threads(), "cpus": os.cpu_count(),
            "machine": platform.machine(), "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}


def code_version(root: Path = REPO_ROOT, weights: Path = WEIGHTS_DIR) -> dict[str, Any]:
    """``{"commit", "dirty"}`` of this checkout, changes to the shipped weights folder not counted."""
    return git_state(root, exclude=[weights])


_CODE_AT_START: dict[str, Any] | None = None


def code_at_start() -> dict[str, Any]:
    """``code_version()`` as it was at this process's first call (``build_encoders`` calls it before anything
    trains): the code a long build runs is the code it imported, not what the checkout holds when a stage ends."""
    global _CODE_AT_START
    if _CODE_AT_START is None:
        _CODE_AT_START = code_version()
    return _CODE_AT_START


def stage_provenance(cfg: BuildConfig, stage: str, stage_cfg: Any, recipe: dict[str, Any], tag: dict[str, Any],
                     metrics: dict[str, Any], seconds: float, base: str | None) -> dict[str, Any]:
    code, now = code_at_start(), code_version()
    changed = {} if now == code else {"code_at_save": now}  # the checkout moved on while the stage trained
    return {
        "built_by": f"rclip-bench encoders build --stage {stage}" + (" --smoke" if cfg.smoke else ""),
        "stage": stage, "base": base, "seed": cfg.seed, "recipe": "smoke" if cfg.smoke else cfg.recipe,
        "stage_config": asdict(stage_cfg),
        "data": recipe, **code, **changed, "environment": environment(cfg.threads),
        "train_seconds": round(seconds, 1), "train_metrics": {k: v for k, v in metrics.items() if k != "history"},
        "loss_history_tail": metrics.get("history", [])[-5:], "build_tag": tag,
    }


def update_json(path: Path, **provenance: Any) -> None:
    """Add fields to a checkpoint's provenance (the JSON only; the safetensors and its sha256 are untouched)."""
    _, js = checkpoint_paths(path)
    config = json.loads(js.read_text())
    config.setdefault("provenance", {}).update(provenance)
    atomic_write_json(js, config, indent=2)


def mtime(checkpoint: Path) -> int | None:
    """Modification time (ns) of a checkpoint's safetensors file, None when there is none."""
    st = checkpoint_paths(checkpoint)[0]
    return st.stat().st_mtime_ns if st.is_file() else None


def read_timing(work: Path) -> dict[str, float]:
    path = work / "timing.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def add_timing(work: Path, key: str, seconds: float) -> float:
    """Add ``seconds`` to ``timing.json``'s ``key``; returns the new total."""
    t = read_timing(work)
    t[key] = round(t.get(key, 0.0) + seconds, 1)
    atomic_write_text(work / "timing.json", json.dumps(t, indent=1))
    return t[key]
