"""The shipped encoders' base class: an open_clip CLIP with its preprocessing, implementing the encoder contract.

The contract itself (what the benchmark calls) is :mod:`.contract`; plug-in encoders need not subclass this.
A :class:`FrozenEncoder` wraps an open_clip ``CLIP`` model (``self.model``) together with its preprocessing (resize,
CLIP mean/std normalisation, the CLIP BPE tokenizer), so callers hand it raw frames and strings::

    enc = build_encoder("alpha", device="cpu")
    v = enc.encode_image(rgb_uint8_BHW3, mask_BHW)      # (B, D) float32, L2-normalised, on enc.device
    t = enc.encode_text(["open microwave"])              # (B, D)

Encoders are frozen: built in ``eval()`` mode with ``requires_grad_(False)``, and every ``encode_*`` runs under
``torch.inference_mode``. Device and dtype are set when building (``build_encoder(..., device=, dtype=)``) and
never read from global state. Subclasses override :meth:`_image_features` (Alpha-CLIP: uses the mask) and
:meth:`encode_text_with_frames` (Robotic-CLIP: action-token substitution).
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from open_clip.tokenizer import SimpleTokenizer
from torch import nn

from rclip_policy.common.hashing import config_hash

from .configs import CLIP_MEAN, CLIP_STD, MASK_MEAN, MASK_STD
from .digest import state_digest

if TYPE_CHECKING:
    from open_clip.model import CLIP

__all__ = ["FrozenEncoder", "get_tokenizer", "state_digest"]


@lru_cache(maxsize=8)
def get_tokenizer(context_length: int) -> SimpleTokenizer:
    """open_clip's CLIP BPE tokenizer for a context length (cached: reading the BPE merges takes ~0.3 s)."""
    return SimpleTokenizer(context_length=context_length)


def _as_tensor(x: Any, device: torch.device) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(device)
    return torch.from_numpy(np.ascontiguousarray(x)).to(device)


class FrozenEncoder(nn.Module):
    """A frozen vision-language encoder with its preprocessing.

    Attributes:
        name: the registry name it was built under (``clip``, ``alpha``, ``robotic``, ``random``, ...).
        kind: the model family, ``"clip"``, ``"alpha"`` or ``"robotic"`` (what a checkpoint records).
        embed_dim: output feature size D of ``encode_image`` / ``encode_text`` (``text_dim`` == ``embed_dim``).
        image_size: the model's input resolution (frames of any size are resized to it).
        uses_mask: whether ``encode_image`` looks at the mask (Alpha-CLIP and Robotic-CLIP).
        has_text: always True (a CLIP text tower).
        text_depends_on_frames: whether text features depend on frames (Robotic-CLIP).
        fingerprint: stable id of the weights and preprocessing (the encoder contract's).
        backbone: the open_clip model config name (``RCLIP-Mini``, ``ViT-B-16``, ...).
        model_cfg: the open_clip model config dict the model was built from (saved in checkpoints).
        weights: the weight source it was built from (``shipped:clip-mini``, ``random``, ...).
        provenance: free-form metadata loaded from (or to be saved into) a checkpoint.
    """

    kind: str = "clip"
    uses_mask: bool = False
    has_text: bool = True
    text_depends_on_frames: bool = False
    normalized: bool = True  # encode_image / encode_text return unit vectors
    text_in_image_space: bool = True  # CLIP-family towers: text and image features share one space

    def __init__(self, name: str, model: "CLIP", backbone: str, model_cfg: dict[str, Any]) -> None:
        super().__init__()
        self.name = name
        self.model = model
        self.backbone = backbone
        self.model_cfg = model_cfg
        self.weights = "random"
        self.provenance: dict[str, Any] = {}
        self.embed_dim = int(model.visual.output_dim)
        self.image_size = int(model.visual.image_size[0])
        self.context_length = int(model.context_length)
        pp = getattr(model.visual, "preprocess_cfg", {}) or {}
        self.image_mean = tuple(float(m) for m in pp.get("mean", CLIP_MEAN))
        self.image_std = tuple(float(s) for s in pp.get("std", CLIP_STD))
        # Non-persistent: follow .to(device, dtype) but stay out of checkpoints (the JSON records them).
        self.register_buffer("_mean", torch.tensor(self.image_mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(self.image_std).view(1, 3, 1, 1), persistent=False)

    # ----------------------------------------------------------------------------------------- housekeeping
    def freeze(self) -> "FrozenEncoder":
        """eval() + requires_grad_(False) on everything (done by the builders)."""
        self.eval()
        self.requires_grad_(False)
        return self

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    @property
    def dtype(self) -> torch.dtype:
        return next(self.model.parameters()).dtype

    @property
    def text_dim(self) -> int:
        """Text features live in the image features' space (CLIP's joint embedding)."""
        return self.embed_dim

    @property
    def fingerprint(self) -> str:
        """Stable id of weights + preprocessing (+ the adapter's config): what the feature cache keys on."""
        parts = {"kind": self.kind, "state": state_digest(self), "preprocess": self.preprocess_config(),
                 "adapter": getattr(getattr(self, "adapter_cfg", None), "to_dict", dict)()}
        return config_hash(parts, length=16, algorithm="sha1", compact=False)

    @property
    def tokenizer(self) -> SimpleTokenizer:
        return get_tokenizer(self.context_length)

    def preprocess_config(self) -> dict[str, Any]:
        """What a checkpoint records about preprocessing."""
        return {
            "image_size": self.image_size,
            "resize": "bicubic, antialiased, straight to image_size x image_size (no crop)",
            "mean": list(self.image_mean),
            "std": list(self.image_std),
            "mask_mean": MASK_MEAN,
            "mask_std": MASK_STD,
            "tokenizer": "open_clip SimpleTokenizer (CLIP BPE, lower-cased)",
            "context_length": self.context_length,
        }

    # ---------------------------------------------------------------------------------------- preprocessing
    def preprocess_rgb(self, rgb: Any, size: int | None = None) -> torch.Tensor:
        """(B,H,W,3) uint8 (numpy or tensor) -> (B,3,S,S) normalised, in the model's dtype, on its device."""
        size = size or self.image_size
        x = _as_tensor(rgb, self.device)
        if x.ndim == 3:
            x = x.unsqueeze(0)
        if x.ndim != 4 or x.shape[-1] != 3:
            raise ValueError(f"rgb must be (B,H,W,3), got shape {tuple(x.shape)}")
        # uint8 0..255 expected; other dtypes are read on the same 0..255 scale.
        x = x.permute(0, 3, 1, 2).float() / 255.0
        if x.shape[-2:] != (size, size):
            # Like CLIP's PIL bicubic resize: antialiased; clamp the bicubic overshoot back into [0, 1].
            x = F.interpolate(x, size=(size, size), mode="bicubic", antialias=True, align_corners=False)
            x = x.clamp_(0.0, 1.0)
        x = (x - self._mean.float()) / self._std.float()
        return x.to(self.dtype)

    def preprocess_mask(self, mask: Any, batch: int, size: int | None = None) -> torch.Tensor:
        """(B,H,W) {0,1} mask or None -> (B,1,S,S) Alpha-CLIP input: 0..1, resized, Normalize(0.5, 0.26).

        None means "no region": the whole-image (all-ones) mask, as Alpha-CLIP does.
        """
        size = size or self.image_size
        if mask is None:
            m = torch.ones(batch, 1, size, size, device=self.device)
        else:
            m = _as_tensor(mask, self.device)
            if m.ndim == 2:
                m = m.unsqueeze(0)
            if m.ndim != 3 or m.shape[0] != batch:
                raise ValueError(f"mask must be (B,H,W) with B={batch}, got shape {tuple(m.shape)}")
            # Official: binary mask -> uint8 0/255 -> ToTensor (0..1); for a {0,1} mask that is just m.
            m = (m > 0).float().unsqueeze(1)
            if m.shape[-2:] != (size, size):
                m = F.interpolate(m, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
        m = (m - MASK_MEAN) / MASK_STD
        return m.to(self.dtype)

    def tokenize(self, texts: Sequence[str]) -> torch.Tensor:
        """Strings -> (B, context_length) token ids on the model's device."""
        if isinstance(texts, str):
            texts = [texts]
        return self.tokenizer(list(texts)).to(self.device)

    # ------------------------------------------------------------------------------------------- encoding
    def _image_features(self, pixels: torch.Tensor, alpha: torch.Tensor | None) -> torch.Tensor:
        """Unnormalised image features; plain CLIP ignores the mask."""
        return self.model.encode_image(pixels)

    def encode_image(self, rgb: Any, mask: Any = None) -> torch.Tensor:
        """(B,H,W,3) uint8 frames (+ optional (B,H,W) masks) -> (B, D) float32, L2-normalised, on self.device."""
        with torch.inference_mode():
            pixels = self.preprocess_rgb(rgb)
            alpha = self.preprocess_mask(mask, pixels.shape[0]) if self.uses_mask else None
            return F.normalize(self._image_features(pixels, alpha).float(), dim=-1)

    def encode_text(self, texts: Sequence[str]) -> torch.Tensor:
        """Strings -> (B, D) float32, L2-normalised."""
        with torch.inference_mode():
            return F.normalize(self.model.encode_text(self.tokenize(texts)).float(), dim=-1)

    def encode_text_with_frames(
        self, texts: Sequence[str], rgb_a: Any, mask_a: Any, rgb_b: Any, mask_b: Any
    ) -> torch.Tensor:
        """Text features conditioned on two frames; only Robotic-CLIP uses them, the others ignore them."""
        return self.encode_text(texts)

    def extra_repr(self) -> str:
        return f"name={self.name!r}, backbone={self.backbone!r}, embed_dim={self.embed_dim}, weights={self.weights!r}"

