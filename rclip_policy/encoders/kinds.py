"""The encoder kinds (clip, alpha, robotic) -> their classes, and `make_encoder` around an open_clip CLIP model
(shared by the factory and checkpoints)."""

from __future__ import annotations

from typing import Any

from open_clip.model import CLIP

from .alpha import AlphaCLIPEncoder
from .base import FrozenEncoder
from .clip import CLIPEncoder
from .configs import AdapterConfig
from .errors import UnknownNameError
from .robotic import RoboticCLIP

__all__ = ["KINDS", "make_encoder"]

KINDS: dict[str, type[FrozenEncoder]] = {"clip": CLIPEncoder, "alpha": AlphaCLIPEncoder, "robotic": RoboticCLIP}


def make_encoder(
    kind: str, name: str, model: CLIP, backbone: str, model_cfg: dict[str, Any], *,
    seed: int = 0, adapter_cfg: AdapterConfig | None = None,
) -> FrozenEncoder:
    """The encoder class of ``kind`` around ``model`` (Alpha-CLIP adds a zero ``conv1_alpha``; Robotic-CLIP also
    a seeded adapter). Not yet frozen or moved: callers do that once the weights are in."""
    if kind not in KINDS:
        raise UnknownNameError(f"unknown encoder kind {kind!r}; valid kinds: {', '.join(KINDS)}")
    if kind == "robotic":
        return RoboticCLIP(name, model, backbone, model_cfg, adapter_cfg=adapter_cfg, seed=seed)
    return KINDS[kind](name, model, backbone, model_cfg)
