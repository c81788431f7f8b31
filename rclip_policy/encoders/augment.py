"""Image augmentation of encoder inputs, batched in torch: small 2-D moves and photometric changes.

Two users: the encoder build's training views (v3, ``rclip_policy.pretrain``: stages 1-3) and the policy's
demonstration views (``kitchen --augment``, :mod:`rclip_policy.data.views`: K augmented views per demo frame,
encoded once by the frozen encoder and cached beside its features).

Why: the v2 encoders moved their features further under a one-pixel camera move or a 2-pixel translation than a
whole task moves them (results/encoders.md, Gate 4), and a policy trained on the canonical frames only has never
seen a frame that differs from them. Augmenting the views, as DrQ's random shift does for RL encoders and CLIP's own
random crops do, teaches the towers (or the policy) that such changes do not change the scene.

* :class:`AugmentConfig`: the ranges (all 0 = no augmentation, the v2 build).
* :func:`draw_params`: one sample's transform per row, from a numpy generator (the build's per-step seeded rng, so a
  resumed build draws the same transforms).
* :func:`augment`: the transforms applied to a (B, C, H, W) float batch in [0, 1] (and its masks), on whatever
  device the batch is on: one ``affine_grid`` / ``grid_sample`` for the geometry (sub-pixel moves, edge pixels
  repeated at the border, as DrQ's replicate padding), per-sample brightness, contrast, saturation, channel gains
  and an optional Gaussian blur.

The build's geometric range is documented as its camera randomisation in ``rclip_policy.pretrain.shift_ranges``;
it stays far inside the held-out camera part (``camera=0.05``: a 5 cm, 5 degree move).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from .configs import MASK_MEAN, MASK_STD

__all__ = ["AugmentConfig", "AugmentParams", "draw_params", "augment", "augment_uint8", "augment_normalised", "augment_encoder_inputs", "tile_params"]

# ITU-R 601 luma weights: saturation changes blend towards this grey
_LUMA = (0.299, 0.587, 0.114)


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges of the training-view augmentation (each drawn uniformly per sample; 0 = off).

    Attributes:
        shift: largest translation, as a fraction of the image side (0.03125 = 4 px of the 128 px render), per axis.
        scale: largest zoom, relative (0.03 = 3% in or out).
        rotate_deg: largest in-plane rotation, degrees.
        brightness / contrast / saturation: multiplicative factors in [1 - x, 1 + x].
        channel_gain: per-channel colour gains in [1 - x, 1 + x] (a colour cast).
        blur_p: probability of a Gaussian blur; blur_sigma: its largest sigma, in pixels of the batch.
        p: share of the samples that are transformed; the others keep their canonical view (identity), so a
            distillation term can hold the canonical features where the teacher has them (build v3: without
            canonical views the stove knob's state was lost in the first 100 steps even with a teacher).
    """

    shift: float = 0.0
    scale: float = 0.0
    rotate_deg: float = 0.0
    brightness: float = 0.0
    contrast: float = 0.0
    saturation: float = 0.0
    channel_gain: float = 0.0
    blur_p: float = 0.0
    blur_sigma: float = 1.0
    p: float = 1.0

    @property
    def active(self) -> bool:
        return self.p > 0 and any((self.shift, self.scale, self.rotate_deg, self.brightness, self.contrast,
                                   self.saturation, self.channel_gain, self.blur_p))


@dataclass
class AugmentParams:
    """Per-sample transforms (numpy, length B): translation (B, 2) as a fraction of the side, zoom, rotation in
    radians, brightness, contrast, saturation, channel gains (B, 3) and blur sigma (0 = none)."""

    shift: np.ndarray
    scale: np.ndarray
    angle: np.ndarray
    brightness: np.ndarray
    contrast: np.ndarray
    saturation: np.ndarray
    gain: np.ndarray
    sigma: np.ndarray

    def __len__(self) -> int:
        return len(self.scale)


def draw_params(rng: np.random.Generator, n: int, cfg: AugmentConfig) -> AugmentParams:
    """``n`` samples' transforms. The draws are made in a fixed order whatever the ranges, so that changing one
    range does not change the others' draws."""
    u = lambda x, *shape: 1.0 + rng.uniform(-x, x, size=(n, *shape))  # noqa: E731
    shift = rng.uniform(-cfg.shift, cfg.shift, size=(n, 2))
    scale, angle = u(cfg.scale), np.deg2rad(rng.uniform(-cfg.rotate_deg, cfg.rotate_deg, size=n))
    brightness, contrast, saturation, gain = u(cfg.brightness), u(cfg.contrast), u(cfg.saturation), u(cfg.channel_gain, 3)
    blur = rng.random(n) < cfg.blur_p
    sigma = np.where(blur, rng.uniform(0.3, max(cfg.blur_sigma, 0.3), size=n), 0.0)
    out = AugmentParams(shift, scale, angle, brightness, contrast, saturation, gain, sigma)
    if cfg.p < 1.0:  # drawn last (and only then), so p = 1 draws exactly what it did before the option
        keep = rng.random(n) >= cfg.p
        out = _identity_where(out, keep)
    return out


def _identity_where(p: AugmentParams, keep: np.ndarray) -> AugmentParams:
    """``p`` with the rows ``keep`` set to the identity transform (no move, unit gains, no blur)."""
    ident = {"shift": 0.0, "scale": 1.0, "angle": 0.0, "brightness": 1.0, "contrast": 1.0, "saturation": 1.0,
             "gain": 1.0, "sigma": 0.0}
    out = {}
    for f, v in ident.items():
        a = getattr(p, f).copy()
        a[keep] = v
        out[f] = a
    return AugmentParams(**out)


def tile_params(p: AugmentParams, times: int) -> AugmentParams:
    """The transforms of a batch repeated ``times`` times (batch [a; b] of pairs: the same move for a_i and b_i)."""
    return AugmentParams(*(np.concatenate([getattr(p, f)] * times) for f in p.__dataclass_fields__))


def _theta(p: AugmentParams, device: torch.device) -> torch.Tensor:
    """(B, 2, 3) affine maps from output to input coordinates (``affine_grid``'s convention, in [-1, 1])."""
    cos, sin = np.cos(p.angle) / p.scale, np.sin(p.angle) / p.scale
    # a shift of s (fraction of the side) moves the content by s: the grid samples at x - 2 s
    tx, ty = -2.0 * p.shift[:, 0], -2.0 * p.shift[:, 1]
    theta = np.stack([np.stack([cos, -sin, tx], 1), np.stack([sin, cos, ty], 1)], 1)
    return torch.as_tensor(theta, dtype=torch.float32, device=device)


def _geometric(x: torch.Tensor, p: AugmentParams, mode: str) -> torch.Tensor:
    grid = F.affine_grid(_theta(p, x.device), list(x.shape), align_corners=False)
    return F.grid_sample(x, grid.to(x.dtype), mode=mode, padding_mode="border", align_corners=False)


def _blur(x: torch.Tensor, sigma: np.ndarray) -> torch.Tensor:
    """Separable Gaussian blur per sample (samples with sigma 0 unchanged); kernel radius ceil(2 sigma_max)."""
    if not np.any(sigma > 0):
        return x
    r = max(1, int(math.ceil(2 * float(sigma.max()))))
    t = torch.arange(-r, r + 1, device=x.device, dtype=x.dtype)
    s = torch.as_tensor(np.maximum(sigma, 1e-6), device=x.device, dtype=x.dtype)[:, None]
    k = torch.exp(-0.5 * (t[None] / s) ** 2)
    k = torch.where(torch.as_tensor(sigma > 0, device=x.device)[:, None], k / k.sum(1, keepdim=True),
                    (t == 0).to(x.dtype)[None].expand_as(k))
    b, c, h, w = x.shape
    y = x.reshape(1, b * c, h, w)
    kk = k.repeat_interleave(c, 0)
    y = F.conv2d(F.pad(y, (r, r, 0, 0), mode="replicate"), kk[:, None, None, :], groups=b * c)
    y = F.conv2d(F.pad(y, (0, 0, r, r), mode="replicate"), kk[:, None, :, None], groups=b * c)
    return y.reshape(b, c, h, w)


def _photometric(x: torch.Tensor, p: AugmentParams) -> torch.Tensor:
    col = lambda a: torch.as_tensor(a, dtype=x.dtype, device=x.device).reshape(len(a), -1, 1, 1)  # noqa: E731
    luma = torch.tensor(_LUMA, dtype=x.dtype, device=x.device).reshape(1, 3, 1, 1)
    x = x * col(p.brightness)
    mean = (x * luma).sum(1, keepdim=True).mean((2, 3), keepdim=True)
    x = (x - mean) * col(p.contrast) + mean
    grey = (x * luma).sum(1, keepdim=True)
    x = (x - grey) * col(p.saturation) + grey
    return (x * col(p.gain)).clamp(0.0, 1.0)


def augment(x: torch.Tensor, p: AugmentParams, masks: torch.Tensor | None = None, mask_mode: str = "nearest"
            ) -> tuple[torch.Tensor, torch.Tensor | None]:
    """``x`` (B, 3, H, W) in [0, 1] and optional ``masks`` (B, 1, H, W) moved by the same transforms (``nearest``
    keeps binary masks binary; ``bilinear`` for soft, resized ones); the photometric changes and the blur touch
    ``x`` only."""
    if len(p) != len(x):
        raise ValueError(f"{len(p)} transforms for a batch of {len(x)}")
    x = _blur(_photometric(_geometric(x, p, "bilinear"), p), p.sigma)
    return x, (None if masks is None else _geometric(masks, p, mask_mode))


def augment_normalised(pixels: torch.Tensor, p: AugmentParams, mean: torch.Tensor, std: torch.Tensor,
                       alpha: torch.Tensor | None = None, alpha_norm: tuple[float, float] = (MASK_MEAN, MASK_STD)
                       ) -> tuple[torch.Tensor, torch.Tensor | None]:
    """:func:`augment` on encoder inputs: ``pixels`` normalised with ``mean`` / ``std`` ((1, 3, 1, 1)), ``alpha``
    (Alpha-CLIP's mask channel) normalised with ``alpha_norm``; returned normalised the same way."""
    x = (pixels.float() * std + mean).clamp(0.0, 1.0)
    a = None if alpha is None else (alpha.float() * alpha_norm[1] + alpha_norm[0]).clamp(0.0, 1.0)
    y, a = augment(x, p, a, mask_mode="bilinear")
    return (y - mean) / std, (None if a is None else (a - alpha_norm[0]) / alpha_norm[1])


def augment_uint8(rgb: np.ndarray, masks: np.ndarray | None, p: AugmentParams
                  ) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`augment` on (B, H, W, 3) uint8 frames and (B, H, W) {0,1} masks, returned in the same formats."""
    x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2).float() / 255.0
    m = None if masks is None else torch.from_numpy(np.ascontiguousarray(masks)).float()[:, None]
    y, my = augment(x, p, m)
    out = (y * 255.0).round().clamp(0, 255).byte().permute(0, 2, 3, 1).numpy()
    return out, (None if my is None else my[:, 0].round().numpy().astype(masks.dtype))


def augment_encoder_inputs(encoder: Any, pixels: torch.Tensor, p: AugmentParams, alpha: torch.Tensor | None = None
                           ) -> tuple[torch.Tensor, torch.Tensor | None]:
    """:func:`augment_normalised` with ``encoder``'s own image normalisation (its ``image_mean`` / ``image_std``):
    what stages 1 and 2 apply to their preprocessed batches."""
    mean, std = (torch.tensor(v, device=pixels.device).view(1, 3, 1, 1) for v in (encoder.image_mean, encoder.image_std))
    return augment_normalised(pixels, p, mean, std, alpha)
