"""Staleness of the build's outputs: each stage's tag (the inputs and settings its checkpoint is made from), and
whether a checkpoint on disk was built from a given tag (its JSON's ``provenance.build_tag``).

A stage whose checkpoint is up to date is skipped, so a finished build reruns in seconds; the same tag guards
the stage's resumable training state (:mod:`.loop`). Tags must not change for the shipped build's defaults, or
the shipped checkpoints would look stale (``tests/test_build.py`` compares them with the shipped JSONs).
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from rclip_policy.common.hashing import file_sha256
from rclip_policy.encoders.checkpoint import checkpoint_paths
from rclip_policy.encoders.weights import weights_fingerprint
from rclip_policy.encoders.augment import AugmentConfig
from rclip_policy.pretrain.config import SHIPPED_NAMES, BuildConfig
from rclip_policy.pretrain.data import PretrainData

__all__ = ["LATER_OPTIONS", "cfg_tag", "tag_json", "stage_config", "stage_tag", "up_to_date"]

# Options added after a shipped build: left out of a stage's tag while at their default, so that adding an option
# does not make checkpoints built before it look stale (their tags were written without it).
LATER_OPTIONS = {"object_weights": None, "crop_share": 0.0, "crop_weights": None, "crop_min_side": 32,
                 "augment": asdict(AugmentConfig()), "views": 1, "consistency": 0.0, "init": None,
                 "train_text": True, "distill": 0.0, "teacher": None, "text_init": None}


def cfg_tag(stage_cfg: Any) -> dict[str, Any]:
    """``asdict(stage_cfg)`` minus the later options that keep their default (see ``LATER_OPTIONS``)."""
    return {k: v for k, v in asdict(stage_cfg).items() if not (k in LATER_OPTIONS and v == LATER_OPTIONS[k])}


def tag_json(tag: dict[str, Any]) -> str:
    """The form in which tags are compared (sorted keys; tuples and lists alike)."""
    return json.dumps(tag, sort_keys=True, default=str)


def stage_config(name: str, cfg: BuildConfig) -> Any:
    """The settings of output ``name`` ("clip", "alpha", "robotic", "robotic-notriplet") of a resolved config."""
    if name == "robotic-notriplet":
        return replace(cfg.stage_configs["robotic"], use_triplet=False)
    return cfg.stage_configs[name]


def _with_teacher(tag: dict[str, Any], scfg: Any) -> dict[str, Any]:
    """``tag`` plus the distillation teacher's weights fingerprint, when the stage has a teacher."""
    if getattr(scfg, "teacher", None):
        tag["teacher_fingerprint"] = weights_fingerprint(scfg.teacher)
    return tag


def stage_tag(name: str, cfg: BuildConfig, data: PretrainData) -> dict[str, Any]:
    """What output ``name`` is built from: its data, its base checkpoint in ``cfg.out`` (which must exist) and
    its settings. ``cfg`` must be resolved."""
    scfg = stage_config(name, cfg)
    if name == "clip":
        init = getattr(scfg, "init", None) or ""
        backbone = init.removeprefix("random:") if init.startswith("random:") else "RCLIP-Mini"
        tag = {"stage": "clip", "data": data.scenes.name, "backbone": backbone, "cfg": cfg_tag(scfg)}
        if init and not init.startswith("random:"):  # a continuation: the starting weights' content, not only their name
            tag["init_fingerprint"] = weights_fingerprint(scfg.init)
        if getattr(scfg, "text_init", None):
            tag["text_init_fingerprint"] = weights_fingerprint(scfg.text_init)
        return _with_teacher(tag, scfg)
    if name == "alpha":
        base = checkpoint_paths(cfg.out / SHIPPED_NAMES["clip"])[0]
        return _with_teacher({"stage": "alpha", "data": data.scenes.name, "base_sha256": file_sha256(base),
                              "cfg": cfg_tag(scfg)}, scfg)
    base = checkpoint_paths(cfg.out / SHIPPED_NAMES["alpha"])[0]
    return {"stage": name, "data": data.clips.name, "exclude": list(cfg.exclude), "base_sha256": file_sha256(base),
            "cfg": cfg_tag(scfg)}


def up_to_date(path: Path, tag: dict[str, Any]) -> bool:
    """Whether the checkpoint at ``path`` exists, is intact and was built from ``tag``."""
    st, js = checkpoint_paths(path)
    if not (st.is_file() and js.is_file()):
        return False
    try:
        config = json.loads(js.read_text())
    except ValueError:
        return False
    prov = config.get("provenance") or {}
    return tag_json(prov.get("build_tag", {})) == tag_json(tag) and config.get("sha256") == file_sha256(st)
