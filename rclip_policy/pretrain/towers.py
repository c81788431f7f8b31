"""What stages 1 and 2 do with the encoder's towers: preprocess every frame once, encode captions fast, cache the
features of a frozen text tower.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch
from open_clip.transformer import text_global_pool

from rclip_policy.encoders.base import FrozenEncoder

__all__ = ["preprocess_all", "encode_text_fast", "encode_captions", "TextCache"]


def preprocess_all(encoder: FrozenEncoder, rgb: np.ndarray, chunk: int = 256) -> torch.Tensor:
    """All frames resized + normalised once (fp16 in memory, float32 per batch)."""
    out = [encoder.preprocess_rgb(rgb[i:i + chunk]).to(torch.float16) for i in range(0, len(rgb), chunk)]
    return torch.cat(out)


# Open: this is ``encoders.robotic.text_features_from_embeddings`` on a cut sequence. That function adds the whole
# positional embedding and attention mask, so it cannot run on the cut tokens; once it slices both to the input's
# length (identical for full-length inputs), this becomes ``text_features_from_embeddings(model,
# model.token_embedding(tokens), tokens)`` on the cut tokens, bit for bit the same as below.
def encode_text_fast(model: Any, tokens: torch.Tensor) -> torch.Tensor:
    """``CLIP.encode_text`` (unnormalised) on the tokens up to the batch's last end-of-text token.

    The text tower is causal and pools at the end-of-text token (CLIP's highest token id, so ``argmax``), so
    the padding after it cannot change the result: cutting it gives the same features at a fraction of the cost
    for our short captions."""
    length = int(tokens.argmax(dim=-1).max()) + 1
    tokens = tokens[:, :length]
    cast = model.transformer.get_cast_dtype()
    x = model.token_embedding(tokens).to(cast) + model.positional_embedding[:length].to(cast)
    mask = model.attn_mask[:length, :length] if model.attn_mask is not None else None
    x = model.transformer(x, attn_mask=mask)
    x = model.ln_final(x)
    x = text_global_pool(x, tokens, model.text_pool_type, eos_token_id=getattr(model, "text_eos_id", None))
    if model.text_projection is not None:
        x = model.text_projection(x) if isinstance(model.text_projection, torch.nn.Linear) else x @ model.text_projection
    return x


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
