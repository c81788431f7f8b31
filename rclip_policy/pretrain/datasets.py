"""The rendered pretraining data as arrays: static scenes (:class:`SceneSet`) and action clips (:class:`ClipSet`).

Both load the content-keyed shards of :mod:`.cache` (``SceneSet.load(folder)``); masks of single objects come out
of a scene's bit field with :func:`object_masks`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from rclip_policy.pretrain.cache import load_shards
from rclip_policy.pretrain.clips import ACTIONS

__all__ = ["SceneSet", "ClipSet", "object_masks", "min_mask_pixels"]


@dataclass
class SceneSet:
    """Static scenes: rgb (N,H,W,3) uint8, bits (N,H,W) uint8 (bit k = OBJECTS[k]), states (N, n_objects) bool;
    rgb_plain (N,H,W,3) uint8 or None: the same views with the surfaces not recoloured (``SceneRecipe.texture``)."""

    rgb: np.ndarray
    bits: np.ndarray
    states: np.ndarray
    rgb_plain: np.ndarray | None = None

    @classmethod
    def load(cls, folder: str | Path) -> "SceneSet":
        d = load_shards(Path(folder))
        return cls(d["rgb"], d["bits"], d["states"].astype(bool), d.get("rgb_plain"))

    def __len__(self) -> int:
        return len(self.rgb)

    def subset(self, idx: np.ndarray) -> "SceneSet":
        plain = None if self.rgb_plain is None else self.rgb_plain[idx]
        return SceneSet(self.rgb[idx], self.bits[idx], self.states[idx], plain)


@dataclass
class ClipSet:
    """Action clips: rgb (N,T,H,W,3) uint8, mask (N,T,H,W) {0,1} (the acted-on object), action (N,) into ACTIONS."""

    rgb: np.ndarray
    mask: np.ndarray
    action: np.ndarray
    seed: np.ndarray | None = None

    @classmethod
    def load(cls, folder: str | Path, exclude: Sequence[str] = ()) -> "ClipSet":
        d = load_shards(Path(folder))
        out = cls(d["rgb"], d["mask"], d["action"].astype(np.int64), d.get("seed"))
        if exclude:
            out = out.select(~out.of_tasks(exclude))
        return out

    def of_tasks(self, slugs: Sequence[str]) -> np.ndarray:
        """(N,) bool: the clips whose action belongs to one of the task slugs."""
        return np.isin(self.action, [i for i, a in enumerate(ACTIONS) if a.task.slug in set(slugs)])

    def select(self, keep: np.ndarray) -> "ClipSet":
        """The clips where ``keep`` (bool mask or indices) holds."""
        return ClipSet(self.rgb[keep], self.mask[keep], self.action[keep], None if self.seed is None else self.seed[keep])

    def __len__(self) -> int:
        return len(self.rgb)


def object_masks(bits: np.ndarray, k: int) -> np.ndarray:
    """(…,H,W) bit field -> {0,1} uint8 mask of OBJECTS[k]."""
    return ((bits >> k) & 1).astype(np.uint8)


def min_mask_pixels(image_size: int, at_128: int = 8) -> int:
    """The "nearly empty" threshold: ``at_128`` pixels of a 128x128 frame, scaled by area."""
    return max(1, round(at_128 * (image_size / 128) ** 2))
