"""Object-centred crops of the training scenes (stage 1): tight views of one object, captioned with its state.

Without them the light switch and the stove knob (a few pixels of the kitchen view) were never learnt
(``results/encoders.md``, Gate 1).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from rclip_policy.pretrain.captions import Caption
from rclip_policy.pretrain.datasets import SceneSet, object_masks
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.scenes import state_caption

__all__ = ["object_crop", "crop_positives", "sample_object_crops"]


def object_crop(rgb: np.ndarray, mask: np.ndarray, rng: np.random.Generator, size: int,
                min_pixels: int = 8, min_side: int = 32) -> np.ndarray | None:
    """A square window around ``mask``'s box (3x its size, >= ``min_side`` px, centre jittered by +-1/8 of the
    window), resized to ``size`` (bicubic, antialiased) as (size, size, 3) uint8; None when the mask is nearly
    empty."""
    ys, xs = np.nonzero(mask)
    if len(ys) < min_pixels:
        return None
    side = int(min(rgb.shape[0], rgb.shape[1], max(min_side, 3 * max(np.ptp(ys), np.ptp(xs)) + 3)))
    cy = (ys.min() + ys.max()) / 2 + rng.uniform(-side / 8, side / 8)
    cx = (xs.min() + xs.max()) / 2 + rng.uniform(-side / 8, side / 8)
    y0 = int(np.clip(round(cy - side / 2), 0, rgb.shape[0] - side))
    x0 = int(np.clip(round(cx - side / 2), 0, rgb.shape[1] - side))
    x = torch.from_numpy(np.ascontiguousarray(rgb[y0:y0 + side, x0:x0 + side])).permute(2, 0, 1)[None].float()
    x = F.interpolate(x, size=(size, size), mode="bicubic", antialias=True, align_corners=False).clamp(0, 255)
    return x[0].permute(1, 2, 0).round().byte().numpy()


def crop_positives(captions: Sequence[Caption], objects: Sequence[int], states: np.ndarray) -> np.ndarray:
    """(n_crops, U) bool: a crop of object ``objects[j]`` (scene states ``states[j]``) satisfies caption i iff
    every clause of i is about that object and true of it (a crop shows nothing else for sure)."""
    pos = np.zeros((len(objects), len(captions)), bool)
    for i, c in enumerate(captions):
        for j, k in enumerate(objects):
            pos[j, i] = bool(c.clauses) and all(o == k and s is not None and bool(states[j, k]) == s
                                                for o, s in c.clauses)
    return pos


def sample_object_crops(
    scenes: SceneSet, n_crops: int, rng: np.random.Generator, size: int, weights: Sequence[float] | None = None,
    min_side: int = 32,
) -> tuple[list[np.ndarray], list[int], np.ndarray, list[Caption]]:
    """``n_crops`` object-centred views (``object_crop``) of random scenes, each of an object drawn with
    ``weights`` (``OBJECTS`` order; None = uniform) and captioned with its state sentence.

    Returns the (size, size, 3) views, their object indices, their scenes' state rows and their captions."""
    p = None if weights is None else np.asarray(weights, float) / np.sum(weights)
    views, objs, rows = [], [], []
    while len(views) < n_crops:
        j = int(rng.integers(len(scenes)))
        k = int(rng.integers(len(OBJECTS))) if p is None else int(rng.choice(len(OBJECTS), p=p))
        view = object_crop(scenes.rgb[j], object_masks(scenes.bits[j], k), rng, size, min_side=min_side)
        if view is not None:
            views.append(view), objs.append(k), rows.append(scenes.states[j])
    caps = [Caption(state_caption(k, bool(st[k])), ((k, bool(st[k])),)) for k, st in zip(objs, rows)]
    return views, objs, np.asarray(rows).reshape(-1, scenes.states.shape[1]), caps

