"""Model configurations: the open_clip backbones we register, preprocessing constants and the adapter config.

open_clip keeps its architectures as JSON files in a registry (``open_clip.factory._MODEL_CONFIGS``); we add ours
the same way, with ``open_clip.add_model_config`` on the folder ``model_configs/`` beside this file:

* ``RCLIP-Tiny``: for unit tests only (image 32, patch 8, width 32, 2 layers; text width 32, 2 layers, context 16).
* ``RCLIP-Mini``: the shipped offline backbone. A standard open_clip ViT (image 96, patch 12, width 192, 4 layers,
  3 heads of 64: 8x8 = 64 patch tokens) with the standard CLIP BPE tokenizer and a text tower of width 128, 4 layers,
  2 heads, context 32 (the benchmark's instructions are a few words long), embed dim 256. Sized by measurement:
  batched (64) image encoding at ~450-650 frames/s on 2 CPU cores at 64 px / patch 8 (the token count, which sets
  the cost, is the same at 96 px / patch 12; the 6-layer variant was at ~300, too close to the 300 frames/s floor).
  96 px rather than 64 px because the light switch and the stove knob cover only a few pixels of the kitchen view;
  text width 128 rather than 256 halves the 49408-row token embedding, which dominates the shipped file size.

* ``RCLIP-Mini-RN``: build v5's image tower, an open_clip ModifiedResNet (CLIP's RN family: 3-conv stem, one
  bottleneck block per stage, width 32, attention pooling; 5.4 M visual parameters) with RCLIP-Mini's text tower. Its
  convolutions are translation-equivariant: trained by the same recipe it moves 2.5x less than the ViT under a
  3 mm camera move and 5x less under a 2-pixel roll (experiments/conv-tower/).
* ``RCLIP-Tiny-RN``: its test-sized twin (image 32, width 8; RCLIP-Tiny's text tower).

ViT-B-16 / ViT-B-32 (and their ``-quickgelu`` twins for OpenAI weights) come with open_clip itself.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import open_clip
from open_clip.constants import OPENAI_DATASET_MEAN, OPENAI_DATASET_STD

__all__ = [
    "MODEL_CONFIG_DIR",
    "OUR_BACKBONES",
    "CLIP_MEAN",
    "CLIP_STD",
    "MASK_MEAN",
    "MASK_STD",
    "AdapterConfig",
    "SUBSTITUTIONS",
    "PAPER_ADAPTER",
    "default_adapter_config",
    "register_model_configs",
    "config_registry",
    "register_config",
    "get_model_config",
    "list_backbones",
]

MODEL_CONFIG_DIR = Path(__file__).parent / "model_configs"
OUR_BACKBONES = ("RCLIP-Tiny", "RCLIP-Mini", "RCLIP-Mini-RN", "RCLIP-Tiny-RN")

CLIP_MEAN: tuple[float, float, float] = tuple(OPENAI_DATASET_MEAN)  # type: ignore[assignment]
CLIP_STD: tuple[float, float, float] = tuple(OPENAI_DATASET_STD)  # type: ignore[assignment]
# Alpha-CLIP's mask transform: ToTensor (0..1) -> Resize -> Normalize(0.5, 0.26).
MASK_MEAN = 0.5
MASK_STD = 0.26

_registered = False


def register_model_configs() -> None:
    """Add ``model_configs/`` to open_clip's config registry (idempotent)."""
    global _registered
    if _registered and all(name in open_clip.list_models() for name in OUR_BACKBONES):
        return
    open_clip.add_model_config(MODEL_CONFIG_DIR)
    _registered = True


def config_registry() -> dict[str, dict[str, Any]]:
    """open_clip's live config registry (looked up each time: ``add_model_config`` rebinds the module global)."""
    import open_clip.factory

    register_model_configs()
    return open_clip.factory._MODEL_CONFIGS


def register_config(name: str, cfg: dict[str, Any]) -> None:
    """Register one config dict under ``name`` in open_clip's registry (for configs read off files)."""
    config_registry()[name] = cfg


def get_model_config(backbone: str) -> dict[str, Any]:
    """A deep copy of an open_clip model config (ours or a built-in); unknown names list the valid ones."""
    from .errors import UnknownNameError

    register_model_configs()
    cfg = open_clip.get_model_config(backbone.replace("/", "-"))
    if cfg is None:
        raise UnknownNameError(f"unknown backbone {backbone!r}; valid backbones: {', '.join(list_backbones())}")
    return cfg


def list_backbones() -> list[str]:
    """Every architecture open_clip knows, ours included (ViT ones are the ones our encoders support)."""
    register_model_configs()
    return open_clip.list_models()


# How Robotic-CLIP's adapter output enters the prompt (see AdapterConfig.substitution).
SUBSTITUTIONS = ("replace", "add")


@dataclass(frozen=True)
class AdapterConfig:
    """The Robotic-CLIP adapter: a ViT over RGBA frames whose output lives in the text-token embedding space.

    Attributes:
        image_size: input resolution of the adapter (frames are resized to it).
        patch_size: patch size of the 4-channel patch projection.
        width: transformer width.
        layers: transformer depth (the paper uses 12; the mini default is much smaller to train on a CPU).
        heads: attention heads (``width`` must be divisible by it).
        mlp_ratio: MLP hidden size / width.
        substitution: how the adapter output ``e_a`` enters the prompt's action tokens (mask ``m``):
            ``"replace"`` (the paper, shipped): ``e' = e (1 - m) + e_a m``; ``"add"`` (experiment, keeps the verb):
            ``e' = e + e_a m``. Saved in the checkpoint JSON with the other fields and honoured on load.
    The output size is not a field: it is always the text tower's width (token-embedding dimension).
    """

    image_size: int = 64
    patch_size: int = 8
    width: int = 128
    layers: int = 4
    heads: int = 4
    mlp_ratio: float = 4.0
    substitution: str = "replace"

    def __post_init__(self) -> None:
        if self.substitution not in SUBSTITUTIONS:
            raise ValueError(f"substitution must be one of {', '.join(SUBSTITUTIONS)}, got {self.substitution!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# What the paper describes (a 12-layer ViT); width and resolution are our choice (ViT-B/16-like).
PAPER_ADAPTER = AdapterConfig(image_size=224, patch_size=16, width=768, layers=12, heads=12)
# Default adapter per backbone (others get AdapterConfig()): tests' tiny backbone gets a tiny adapter.
BACKBONE_ADAPTERS = {"RCLIP-Tiny": AdapterConfig(image_size=32, patch_size=8, width=32, layers=2, heads=2)}


def default_adapter_config(backbone: str) -> AdapterConfig:
    return BACKBONE_ADAPTERS.get(backbone, AdapterConfig())
