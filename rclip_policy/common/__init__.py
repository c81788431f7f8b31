"""Mechanisms shared by every stage of the data flow, each kept once: errors, atomic writes, hashing, seeds.

Nothing here imports torch, mujoco or open_clip, so any module (and the CLI's argument checks) can use it cheaply.
"""

from rclip_policy.common.errors import (
    CheckpointError,
    EncoderContractError,
    MissingWeightsError,
    UnknownNameError,
    WeightsUnavailableError,
)
from rclip_policy.common.hashing import config_hash, file_sha256, stable_json
from rclip_policy.common.io import atomic_path, atomic_write_bytes, atomic_write_json, atomic_write_text
from rclip_policy.common.seeds import (
    CLIP_SEED_OFFSET,
    DEMO_SEED_OFFSET,
    EVAL_SEED_OFFSET,
    HELDOUT_CLIP_SEED_OFFSET,
    HELDOUT_DEMO_SEED_OFFSET,
    VAL_SEED_OFFSET,
    eval_seeds,
    val_seeds,
)

__all__ = [
    "UnknownNameError",
    "MissingWeightsError",
    "WeightsUnavailableError",
    "CheckpointError",
    "EncoderContractError",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "config_hash",
    "stable_json",
    "file_sha256",
    "DEMO_SEED_OFFSET",
    "EVAL_SEED_OFFSET",
    "VAL_SEED_OFFSET",
    "CLIP_SEED_OFFSET",
    "HELDOUT_CLIP_SEED_OFFSET",
    "HELDOUT_DEMO_SEED_OFFSET",
    "eval_seeds",
    "val_seeds",
]
