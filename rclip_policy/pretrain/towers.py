"""What stages 1 and 2 do with the encoder's towers: preprocess every frame once, encode captions fast, cache the
features of a frozen text tower, freeze a distillation teacher.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch

from rclip_policy.encoders.base import FrozenEncoder
from rclip_policy.encoders.robotic import text_features_from_embeddings

__all__ = ["preprocess_all", "teacher_pixels", "encode_text_fast", "encode_captions", "TextCache", "frozen_teacher"]


def preprocess_all(encoder: FrozenEncoder, rgb: np.ndarray, chunk: int = 256) -> torch.Tensor:
    """All frames resized + normalised once (fp16 in memory, float32 per batch)."""
    out = [encoder.preprocess_rgb(rgb[i:i + chunk]).to(torch.float16) for i in range(0, len(rgb), chunk)]
    return torch.cat(out)


def teacher_pixels(encoder: FrozenEncoder, scenes: Any, pixels: torch.Tensor, distill: float) -> torch.Tensor:
    """What a stage's distillation teacher sees: the scenes' unrecoloured twins (``SceneSet.rgb_plain``, build v5),
    preprocessed once, when there are any and the stage distils; else ``pixels`` itself (the same object)."""
    if distill and getattr(scenes, "rgb_plain", None) is not None:
        return preprocess_all(encoder, scenes.rgb_plain)
    return pixels


def encode_text_fast(model: Any, tokens: torch.Tensor) -> torch.Tensor:
    """``CLIP.encode_text`` (unnormalised) on the tokens up to the batch's last end-of-text token.

    The text tower is causal and pools at the end-of-text token (CLIP's highest token id, so ``argmax``), so
    the padding after it cannot change the result: cutting it gives the same features at a fraction of the cost
    for our short captions. The tower itself is Robotic-CLIP's text path (``text_features_from_embeddings``)."""
    tokens = tokens[:, :int(tokens.argmax(dim=-1).max()) + 1]
    return text_features_from_embeddings(model, model.token_embedding(tokens), tokens)


def encode_captions(encoder: FrozenEncoder, texts: Sequence[str]) -> torch.Tensor:
    """Unnormalised text features of ``texts`` through ``encoder``'s (trainable) text tower."""
    return encode_text_fast(encoder.model, encoder.tokenize(list(texts)))


class TextCache:
    """Features of a frozen text tower, by string (encoded on first use)."""

    def __init__(self, encoder: FrozenEncoder) -> None:
        self.encoder = encoder
        self.features: dict[str, torch.Tensor] = {}

    def __call__(self, texts: Sequence[str]) -> torch.Tensor:
        missing = [t for t in dict.fromkeys(texts) if t not in self.features]
        if missing:
            with torch.no_grad():
                f = encode_captions(self.encoder, missing).float()
            self.features.update(zip(missing, f))
        return torch.stack([self.features[t] for t in texts])


def frozen_teacher(teacher: FrozenEncoder | None, distill: float, stage: str) -> FrozenEncoder | None:
    """``teacher`` in eval mode with no gradients (None stays None); ValueError when a stage's ``distill`` weight
    is set without one (``stage`` names the config in the message)."""
    if distill and teacher is None:
        raise ValueError(f"{stage}.distill needs a teacher encoder ({stage}.teacher)")
    if teacher is not None:
        teacher.model.eval().requires_grad_(False)
    return teacher
