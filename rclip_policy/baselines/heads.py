"""LIV representation learning over FROZEN encoder features: a small trainable head per modality.

LIV fine-tunes the whole CLIP network (Adam lr 1e-5, batch 64). Here the encoders stay frozen (the benchmark
compares frozen encoders), so we precompute features once and train only a light head on top:

* ``identity``: the raw encoder features (the no-training baseline; ``train_liv_head`` is a no-op);
* ``linear``: ``y = x + W x``, ``W`` initialised at zero, so training starts from the raw features;
* ``mlp``: ``y = x + W2 relu(W1 x + b1) + b2`` with ``W2, b2`` zero-initialised (again identity at start).

Outputs are L2-normalised by default, like the encoders' own features (the LIV loss is cosine-based, so this
only matters for consumers such as BC). Because a fresh head is far smaller than a ViT and starts from the
identity, we use lr 1e-4 (10x LIV's whole-network rate) so a few thousand steps move it measurably.

Samples follow LIV's ``LIVBuffer`` for whole-demo datasets: o_0 = first frame, g = last frame, o_t uniform in
[0, T-1], o_t+1 = o_t's successor; the InfoNCE image is the goal frame. With per-step (frame-dependent) text
features the instruction embedding of a sample is the one computed at the goal frame (index T).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from rclip_policy.baselines._io import load_module, save_module
import torch.nn.functional as F
from torch import nn

from rclip_policy.baselines.liv import LIVLossConfig, liv_loss

__all__ = ["HEAD_KINDS", "LIVHeadConfig", "ResidualProjection", "LIVHead", "train_liv_head", "save_head",
           "load_head"]

HEAD_KINDS = ("identity", "linear", "mlp")


@dataclass
class LIVHeadConfig:
    """Configuration of LIV head training.

    Attributes:
        kind: ``identity`` | ``linear`` | ``mlp`` (see the module docstring).
        steps: optimiser steps.
        batch_size: samples per step (LIV fine-tuning: 64).
        lr: Adam learning rate; 1e-4 for a head (LIV used 1e-5 over the whole network).
        weight_decay: Adam weight decay (LIV: 1e-3). Decays the residual towards the identity.
        hidden: hidden width of the ``mlp`` head.
        normalize: L2-normalise head outputs.
        loss: the LIV objective's weights and constants.
        dedupe_clip: compute the InfoNCE term over one sample per distinct instruction only, so identical
            instructions in a batch are not pushed apart as negatives (with a single task the term vanishes).
        seed: seeds head initialisation, sampling and negative shuffles.
        log_every: history records the losses every this many steps (and at the last step).
    """

    kind: str = "mlp"
    steps: int = 2000
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 1e-3
    hidden: int = 512
    normalize: bool = True
    loss: LIVLossConfig = field(default_factory=LIVLossConfig)
    dedupe_clip: bool = True
    seed: int = 0
    log_every: int = 50

    # What run ids hash (``common.hashing.identity_fields``): these always, the seed never, later fields only
    # when set away from their default.
    IDENTITY: ClassVar[tuple[str, ...]] = ("kind", "steps", "batch_size", "lr", "weight_decay", "hidden", "normalize",
                                           "loss", "dedupe_clip", "log_every")
    NOT_IDENTITY: ClassVar[tuple[str, ...]] = ("seed",)


class ResidualProjection(nn.Module):
    """``x + f(x)`` with ``f`` zero at initialisation (``linear``: one matrix; ``mlp``: one hidden layer)."""

    def __init__(self, dim: int, kind: str, hidden: int) -> None:
        super().__init__()
        if kind == "linear":
            self.f = nn.Linear(dim, dim, bias=False)
            last = self.f
        elif kind == "mlp":
            last = nn.Linear(hidden, dim)
            self.f = nn.Sequential(nn.Linear(dim, hidden), nn.ReLU(), last)
        else:
            raise ValueError(f"unknown residual kind {kind!r}; expected 'linear' or 'mlp'")
        nn.init.zeros_(last.weight)
        if last.bias is not None:
            nn.init.zeros_(last.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.f(x)


class LIVHead(nn.Module):
    """Image and text heads over frozen features; ``image(x)`` maps (B, D) -> (B, D), ``text(x)`` (B, D') -> (B, D')
    (``text_dim`` D' = D unless the text comes from another source than the image encoder)."""

    def __init__(self, kind: str, dim: int, hidden: int = 512, normalize: bool = True,
                 text_dim: int | None = None) -> None:
        super().__init__()
        if kind not in HEAD_KINDS:
            raise ValueError(f"unknown head kind {kind!r}; expected one of {', '.join(HEAD_KINDS)}")
        self.kind, self.dim, self.hidden, self.normalize = kind, dim, hidden, normalize
        self.text_dim = dim if text_dim is None else int(text_dim)
        if kind == "identity":
            self.img_proj: nn.Module = nn.Identity()
            self.txt_proj: nn.Module = nn.Identity()
        else:
            self.img_proj = ResidualProjection(dim, kind, hidden)
            self.txt_proj = ResidualProjection(self.text_dim, kind, hidden)

    def _out(self, y: torch.Tensor) -> torch.Tensor:
        return F.normalize(y, dim=-1) if self.normalize else y

    def image(self, x: torch.Tensor) -> torch.Tensor:
        """Project (B, D) image features."""
        return self._out(self.img_proj(x))

    def text(self, x: torch.Tensor) -> torch.Tensor:
        """Project (B, D) text features."""
        return self._out(self.txt_proj(x))

    def spec(self) -> dict:
        """Constructor arguments, to rebuild the head before ``load_state_dict``."""
        spec = {"kind": self.kind, "dim": self.dim, "hidden": self.hidden, "normalize": self.normalize}
        return spec | ({"text_dim": self.text_dim} if self.text_dim != self.dim else {})


class _FeatureBank:
    """All episodes' features flattened into device tensors, with vectorised LIV sampling."""

    def __init__(self, img_feats: Sequence[np.ndarray], text_feats: np.ndarray | Sequence[np.ndarray],
                 device: torch.device) -> None:
        lengths = np.array([len(f) - 1 for f in img_feats])  # T per episode
        if len(img_feats) == 0 or np.any(lengths < 1):
            raise ValueError("every episode needs at least 2 frames (T >= 1)")
        self.starts = np.concatenate([[0], np.cumsum(lengths + 1)[:-1]])
        self.lengths = lengths
        self.img = torch.as_tensor(np.concatenate(img_feats), dtype=torch.float32, device=device)
        goal_text = self._goal_text(text_feats, lengths)
        self.text = torch.as_tensor(goal_text, dtype=torch.float32, device=device)
        # instruction ids for InfoNCE de-duplication: identical goal-text rows are the same instruction
        self.text_ids = np.unique(goal_text, axis=0, return_inverse=True)[1].reshape(-1)

    @staticmethod
    def _goal_text(text_feats: np.ndarray | Sequence[np.ndarray], lengths: np.ndarray) -> np.ndarray:
        if isinstance(text_feats, np.ndarray) and text_feats.ndim == 2:
            if len(text_feats) != len(lengths):
                raise ValueError(f"text_feats has {len(text_feats)} rows for {len(lengths)} episodes")
            return text_feats
        if len(text_feats) != len(lengths):
            raise ValueError(f"text_feats has {len(text_feats)} entries for {len(lengths)} episodes")
        rows = []
        for tf, t in zip(text_feats, lengths):
            tf = np.asarray(tf)
            rows.append(tf.reshape(-1) if tf.ndim == 1 else tf[t if len(tf) == t + 1 else -1])
        return np.stack(rows)

    def sample(self, batch: int, rng: np.random.Generator) -> tuple[torch.Tensor, ...]:
        ep = rng.integers(0, len(self.lengths), size=batch)
        t = (rng.random(batch) * self.lengths[ep]).astype(np.int64)  # uniform in [0, T-1]
        base = self.starts[ep]
        idx = torch.as_tensor(np.stack([base, base + t, base + t + 1, base + self.lengths[ep]]),
                              device=self.img.device)
        e0, et, et1, eg = (self.img[i] for i in idx)
        return e0, et, et1, eg, self.text[torch.as_tensor(ep, device=self.img.device)], ep


def _first_per_id(ids: np.ndarray) -> np.ndarray:
    return np.sort(np.unique(ids, return_index=True)[1])


def train_liv_head(
    img_feats: Sequence[np.ndarray],
    text_feats: np.ndarray | Sequence[np.ndarray],
    cfg: LIVHeadConfig,
    device: torch.device | str,
    text_terms: bool = True,
    progress: bool = False,
) -> tuple[LIVHead, list[dict[str, float]]]:
    """Train a LIV head on frozen features (``text_terms=False``: image-only VIP; the text head stays the
    identity, see :func:`~rclip_policy.baselines.liv.liv_loss`).

    Args:
        img_feats: per-episode (T+1, D) image features.
        text_feats: (N_ep, D) instruction features, or per episode a (T+1, D) array of frame-dependent text
            features (the goal-frame row is used) or a (D,) vector.
        cfg: training configuration.
        device: where to train.
        progress: show a bar over the steps with the loss.

    Returns:
        (head in eval mode, history): history holds ``{"step", "clip", "vip_vision", "vip_lang", "total"}``
        every ``cfg.log_every`` steps; empty for the identity head (nothing to train).
    """
    device = torch.device(device)
    bank = _FeatureBank(img_feats, text_feats, device)
    with torch.random.fork_rng(devices=[]):  # seeded init without touching the caller's global RNG
        torch.manual_seed(cfg.seed)
        head = LIVHead(cfg.kind, bank.img.shape[1], cfg.hidden, cfg.normalize, text_dim=bank.text.shape[1]).to(device)
    history: list[dict[str, float]] = []
    if cfg.kind == "identity" or cfg.steps <= 0:
        return head.eval(), history
    opt = torch.optim.Adam(head.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    head.train()
    bar = tqdm(range(1, cfg.steps + 1), desc="LIV head", unit="step", disable=not progress, leave=False,
               mininterval=0.5)
    for step in bar:
        e0, et, et1, eg, el, ep = bank.sample(cfg.batch_size, rng)
        clip_index = None
        if cfg.dedupe_clip:
            clip_index = torch.as_tensor(_first_per_id(bank.text_ids[ep]), device=device)
        terms = liv_loss(head.image(e0), head.image(et), head.image(et1), head.image(eg), head.text(el),
                         cfg.loss, generator=gen, clip_index=clip_index, text_terms=text_terms)
        opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        opt.step()
        if step % cfg.log_every == 0 or step == cfg.steps:
            history.append({"step": step, **{k: float(v.detach()) for k, v in terms.items()}})
            bar.set_postfix(loss=f"{history[-1]['total']:.4f}", refresh=False)
    bar.close()
    return head.eval(), history


def save_head(path: str | Path, head: LIVHead) -> Path:
    """Save the head's spec and weights (``torch.save``; loadable with ``weights_only=True``)."""
    return save_module(path, head)


def load_head(path: str | Path, device: torch.device | str) -> LIVHead:
    """Rebuild a head saved by ``save_head`` on ``device``, in eval mode."""
    return load_module(path, LIVHead, device)

