"""Captions made from the true object states, and which images each caption is true of.

A :class:`Caption` keeps its (object, state) clauses, so the contrastive loss can be multi-positive
(:func:`caption_positives`: image j is a positive of caption i iff every clause of i holds in j). Whole-image
captions (:func:`scene_caption`) mix the zero-shot prompts' single-object sentences with 1-3-clause scene
captions; region captions (:func:`region_caption`) talk about one masked object; :func:`counterfactual` flips one
stated clause, so "the X is open" always meets "the X is closed" in a batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.scenes import _clause, state_caption

__all__ = ["Caption", "scene_caption", "region_caption", "counterfactual", "caption_positives", "unique_captions",
           "merge_caption_columns"]


@dataclass(frozen=True)
class Caption:
    """A caption and what makes it true.

    Attributes:
        text: the string.
        clauses: (object index, state) pairs that must all hold; state None = "the object is there".
        region: object index for a region caption (about the masked object), -1 for a whole-image caption.
    """

    text: str
    clauses: tuple[tuple[int, bool | None], ...]
    region: int = -1


def scene_caption(states: np.ndarray, rng: np.random.Generator, p_single: float = 0.5, max_clauses: int = 3,
                  object_weights: Sequence[float] | None = None) -> Caption:
    """A whole-image caption: with probability ``p_single`` one object's canonical state sentence
    (``state_caption``, the zero-shot prompt form), otherwise like ``scenes.caption_scene`` (1..max_clauses
    clauses in random order and phrasing, with its random prefix).

    ``object_weights`` (one per object, any positive scale) makes the caption talk about some objects more
    often than others; None draws them uniformly, with the exact random stream of the shipped build."""
    n = len(states)
    p = None if object_weights is None else np.asarray(object_weights, float) / np.sum(object_weights)
    if rng.random() < p_single:
        k = int(rng.integers(n)) if p is None else int(rng.choice(n, p=p))
        return Caption(state_caption(k, bool(states[k])), ((k, bool(states[k])),))
    m = int(rng.integers(1, max_clauses + 1))
    if p is None:
        picks = [int(i) for i in rng.permutation(n)[:m]]
    else:
        picks = [int(i) for i in rng.choice(n, min(m, int((p > 0).sum())), replace=False, p=p)]
    return _compose(picks, [bool(states[i]) for i in picks], rng)


def _compose(picks: list[int], values: list[bool], rng: np.random.Generator, prefix: str | None = None) -> Caption:
    clauses = [_clause(i, v, rng) for i, v in zip(picks, values)]
    body = clauses[0] if len(clauses) == 1 else ", ".join(clauses[:-1]) + " and " + clauses[-1]
    prefix = ["", "a kitchen where ", "a photo of a kitchen: "][int(rng.integers(3))] if prefix is None else prefix
    return Caption(prefix + body, tuple(zip(picks, values)))


def region_caption(k: int, on: bool, rng: np.random.Generator) -> Caption:
    """A caption about one masked object, in ``scenes.caption_object``'s forms: its name ("the X", "a photo of
    the X") or a state clause."""
    name = OBJECTS[k].name
    form = int(rng.integers(3))
    if form == 0:
        return Caption(f"the {name}", ((k, None),), k)
    if form == 1:
        return Caption(f"a photo of the {name}", ((k, None),), k)
    return Caption(_clause(k, on, rng), ((k, on),), k)


def counterfactual(caption: Caption, rng: np.random.Generator) -> Caption | None:
    """The caption with one stated clause's state flipped (None when it states no state)."""
    stated = [i for i, (_, s) in enumerate(caption.clauses) if s is not None]
    if not stated:
        return None
    flip = stated[int(rng.integers(len(stated)))]
    clauses = [(k, (not s) if i == flip else s) for i, (k, s) in enumerate(caption.clauses)]
    if caption.region >= 0:
        k, s = clauses[0]
        return Caption(_clause(k, bool(s), rng), ((k, s),), caption.region)
    if len(clauses) == 1 and caption.text == state_caption(*caption.clauses[0]):  # type: ignore[arg-type]
        return Caption(state_caption(clauses[0][0], bool(clauses[0][1])), tuple(clauses))
    prefix = next((p for p in ("a kitchen where ", "a photo of a kitchen: ") if caption.text.startswith(p)), "")
    return _compose([k for k, _ in clauses], [bool(s) for _, s in clauses], rng, prefix)


def caption_positives(captions: Sequence[Caption], states: np.ndarray, regions: np.ndarray) -> np.ndarray:
    """(B_images, U_captions) bool: image j satisfies caption i.

    A region caption (region k) is true of a region sample of object k whose states satisfy its clause; a
    whole-image caption is true of a whole-image sample (region -1) whose states satisfy every clause."""
    states = np.asarray(states, bool)
    regions = np.asarray(regions)
    pos = np.zeros((len(states), len(captions)), bool)
    for i, c in enumerate(captions):
        ok = regions == c.region
        for k, s in c.clauses:
            if s is not None:
                ok &= states[:, k] == s
        pos[:, i] = ok
    return pos


def unique_captions(captions: Sequence[Caption]) -> list[Caption]:
    """Captions with duplicate (text, region) pairs removed, first kept (equal pairs have equal clauses here).

    The same text can remain twice, once as a whole-image and once as a region caption ("the light is on");
    ``merge_caption_columns`` then joins their positives, so the loss sees each string once."""
    seen: dict[tuple[str, int], Caption] = {}
    for c in captions:
        seen.setdefault((c.text, c.region), c)
    return list(seen.values())


def merge_caption_columns(captions: Sequence[Caption], positives: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Unique texts (first-seen order) and their positives: an image is a positive of a text when it satisfies
    any caption with that text."""
    texts = list(dict.fromkeys(c.text for c in captions))
    col = {t: i for i, t in enumerate(texts)}
    merged = np.zeros((positives.shape[0], len(texts)), bool)
    for i, c in enumerate(captions):
        merged[:, col[c.text]] |= positives[:, i]
    return texts, merged
