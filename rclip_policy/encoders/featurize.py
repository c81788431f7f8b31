"""The one frame-to-feature rule, shared by every consumer of frozen features.

    features of a step = image features of its frame (+ the task object's mask, for encoders that use masks)
                       + instruction features: of the instruction alone, or, for frame-dependent text
                         (Robotic-CLIP), of (the episode's FIRST frame, the CURRENT frame)

:class:`StepFeaturizer` applies it online to a batch of episode slots (one per env); :func:`encode_episode`
applies it offline to a whole recorded episode (in batches of frames). The gymnasium observation wrappers
(``envs.features``), the demo feature cache (``rollouts.feature_cache``), the evaluation agent (``rollouts.rollout``) and
the LIV reward (``baselines.reward``) all go through these two, so training and evaluation see the same features.

Frame-dependent encoders may offer ``first_frame_state`` / ``encode_text_from_state`` (Robotic-CLIP: the first
frame's adapter output, computed once per episode); otherwise the first frames themselves are kept and
``encode_text_with_frames`` is called.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from .contract import declared, has_text

__all__ = ["TEXT_INSTRUCTION", "TEXT_FIRST_CURRENT", "text_mode", "StepFeaturizer", "encode_episode"]

TEXT_INSTRUCTION = "instruction"  # text features from the instruction alone: (1, D') per episode
TEXT_FIRST_CURRENT = "frames:first,current"  # frame-dependent text from (first frame, frame t): (T+1, D')


def text_mode(encoder: Any) -> str:
    """How the encoder's text features are computed (part of cache keys and of the stored layout)."""
    return TEXT_FIRST_CURRENT if getattr(encoder, "text_depends_on_frames", False) else TEXT_INSTRUCTION


def _cached_state(encoder: Any) -> bool:
    return callable(getattr(encoder, "first_frame_state", None)) and \
        callable(getattr(encoder, "encode_text_from_state", None))


class StepFeaturizer:
    """Image and instruction features of the current frames of ``n_slots`` episodes (one per env).

    Args:
        encoder: a contract-following encoder.
        n_slots: how many episodes run side by side (vector envs, batched evaluation).
        include_text: compute instruction features (False: image features only).

    Call :meth:`start` when episodes begin (with their first frames), then :meth:`features` every step.
    Masks may be None for encoders that need none (``needs_mask`` of :func:`~.contract.declared`).
    """

    def __init__(self, encoder: Any, n_slots: int = 1, include_text: bool = True) -> None:
        if include_text and not has_text(encoder):
            raise ValueError(f"encoder {getattr(encoder, 'name', encoder)!r} has no text tower; pair it with a "
                             "text source (rclip_policy.encoders.with_text_source) or set include_text=False")
        self.encoder, self.n_slots, self.include_text = encoder, int(n_slots), include_text
        self.frame_text = include_text and text_mode(encoder) == TEXT_FIRST_CURRENT
        self.cached_state = self.frame_text and _cached_state(encoder)
        self.needs_mask = declared(encoder).needs_mask
        self.instructions: list[str] = [""] * self.n_slots
        self._text_cache: dict[str, torch.Tensor] = {}
        self._state: torch.Tensor | None = None  # (n_slots, ...) first-frame state (cached_state encoders)
        self._first: list[tuple[np.ndarray, np.ndarray | None] | None] = [None] * self.n_slots

    def _mask(self, mask: Any) -> Any:
        return mask if self.needs_mask else None

    def start(self, slots: Sequence[int], instructions: Sequence[str], rgb: np.ndarray, mask: Any) -> None:
        """New episodes in ``slots`` (rows of ``rgb`` / ``mask`` in the same order) with their first frames."""
        slots, mask = list(slots), self._mask(mask)
        for s, text in zip(slots, instructions):
            self.instructions[s] = text
        if not self.include_text:
            return
        if self.cached_state:
            state = torch.as_tensor(self.encoder.first_frame_state(rgb, mask))
            if self._state is None:
                self._state = torch.zeros((self.n_slots, *state.shape[1:]), dtype=state.dtype, device=state.device)
            self._state[slots] = state
        elif self.frame_text:
            for row, s in enumerate(slots):
                self._first[s] = (np.array(rgb[row]), None if mask is None else np.array(mask[row]))
        else:
            missing = sorted({t for t in instructions if t not in self._text_cache})
            if missing:
                for t, f in zip(missing, torch.as_tensor(self.encoder.encode_text(missing))):
                    self._text_cache[t] = f

    def image(self, rgb: np.ndarray, mask: Any) -> torch.Tensor:
        """(B, D) image features of the frames (float32)."""
        return torch.as_tensor(self.encoder.encode_image(rgb, mask if self.encoder.uses_mask else None)).float()

    def text(self, slots: Sequence[int], rgb: np.ndarray, mask: Any) -> torch.Tensor:
        """(B, D') instruction features of ``slots`` whose current frames are ``rgb`` / ``mask``."""
        slots, mask = list(slots), self._mask(mask)
        texts = [self.instructions[s] for s in slots]
        if self.cached_state:
            out = self.encoder.encode_text_from_state(texts, self._state[slots], rgb, mask)
        elif self.frame_text:
            first = [self._first[s] for s in slots]
            if any(f is None for f in first):
                raise RuntimeError("StepFeaturizer.text called for a slot that was never started")
            rgb_a = np.stack([f[0] for f in first])
            mask_a = None if mask is None else np.stack([f[1] for f in first])
            out = self.encoder.encode_text_with_frames(texts, rgb_a, mask_a, rgb, mask)
        else:
            return torch.stack([self._text_cache[t] for t in texts]).float()
        return torch.as_tensor(out).float()

    def features(self, slots: Sequence[int], rgb: np.ndarray, mask: Any) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(image (B, D), text (B, D') or None) for the current frames of ``slots``."""
        image = self.image(rgb, mask)
        return image, (self.text(slots, rgb, mask).to(image.device) if self.include_text else None)


def encode_episode(encoder: Any, instruction: str, rgb: np.ndarray, mask: np.ndarray | None,
                   batch_size: int = 64, text_cache: dict[str, np.ndarray] | None = None,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Features of a recorded episode: (image (T+1, D), text (T+1, D') frame-dependent or (1, D') otherwise).

    One episode slot, started from the episode's first frame, whose frames are encoded ``batch_size`` at a time
    (slot 0 repeated per row), so row t is exactly what an online consumer computes at step t. ``text_cache``
    (instruction -> (1, D')) shares frame-free text across episodes. Encoders without text give (1, 0) text.
    """
    include_text = has_text(encoder)
    frame_text = include_text and text_mode(encoder) == TEXT_FIRST_CURRENT
    cached = not frame_text and text_cache is not None and instruction in text_cache
    feat = StepFeaturizer(encoder, n_slots=1, include_text=include_text and not cached)
    feat.start([0], [instruction], rgb[:1], None if mask is None else mask[:1])
    images, texts = [], []
    for lo in range(0, len(rgb), batch_size):
        frames, masks = rgb[lo:lo + batch_size], None if mask is None else mask[lo:lo + batch_size]
        images.append(feat.image(frames, masks).cpu().numpy())
        if frame_text:
            texts.append(feat.text([0] * len(frames), frames, masks).cpu().numpy())
    if include_text and not frame_text:
        if not cached:
            row = feat.text([0], rgb[:1], None if mask is None else mask[:1]).cpu().numpy()
            if text_cache is not None:
                text_cache[instruction] = row
        texts = [text_cache[instruction] if cached else row]
    text = np.concatenate(texts).astype(np.float32) if texts else np.zeros((1, 0), np.float32)
    return np.concatenate(images).astype(np.float32), text
