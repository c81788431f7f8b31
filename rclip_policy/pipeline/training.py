"""Training on cached features: the LIV head, then language-conditioned BC (no simulator; unit-testable on
synthetic features). ``evaluate(policy, head, step)`` is the caller's validation hook (a rollout in the kitchen)."""

from __future__ import annotations

import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from rclip_policy.baselines.bc import BCDataset, BCPolicy, BCResult, train_bc
from rclip_policy.baselines.heads import LIVHead, train_liv_head
from rclip_policy.rollouts.feature_cache import EpisodeFeatures
from rclip_policy.pipeline.specs import TrainingSpec

__all__ = ["TrainedPolicy", "train_policy", "training_episodes", "bc_dataset"]


@dataclass
class TrainedPolicy:
    """A trained BC policy with its LIV head.

    Attributes:
        result: ``train_bc``'s result (best and final weights, curves).
        head: the LIV head (None for the proprio policy).
        liv_history: LIV-head loss history.
        timings: ``liv``, ``bc`` (optimisation only) and ``val_eval`` seconds.
    """

    result: BCResult
    head: LIVHead | None
    liv_history: list[dict[str, float]]
    timings: dict[str, float]


def _seed_everything(seed: int) -> None:
    # train_bc / train_liv_head seed themselves; this covers anything else that draws from the global RNGs.
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def training_episodes(feats: Sequence[EpisodeFeatures], views: Sequence[EpisodeFeatures], spec: TrainingSpec
                      ) -> tuple[list[EpisodeFeatures], list[EpisodeFeatures]]:
    """(BC's episodes, the LIV head's) from the demos' features and their extra views' (``--augment``'s augmented
    frames and ``--demo-shift``'s randomised renders, ``Session.views``).

    BC takes every view as extra samples (``clean``: the unaugmented episodes too): its batches are drawn uniformly
    with replacement, so a sample is a uniform frame in a uniform view, the same distribution as drawing one of
    the K views per frame at each step, with ``train_bc`` unchanged and its input normalisation computed over the
    frames it trains on. The LIV head takes the same episodes (``liv``) or the unaugmented ones (``liv=0``).
    ``--augment``'s ``clean`` and ``liv`` keys choose alike for the renders (without ``--augment``: both 1)."""
    feats = list(feats)
    if not views:
        return feats, feats
    aug = spec.augment
    bc = (feats if aug.clean else []) + list(views)
    return bc, (bc if aug.liv else feats)


@torch.no_grad()
def bc_dataset(feats: Sequence[EpisodeFeatures], head: LIVHead | None, device: torch.device) -> BCDataset:
    """BC samples with the head applied exactly as at test time (``FeatureAgent``)."""
    rows = []
    for f in feats:
        if head is None:
            rows.append((None, None, f.proprio, f.actions))
            continue
        img = head.image(torch.as_tensor(f.image, device=device)).cpu().numpy()
        txt = head.text(torch.as_tensor(f.text, device=device)).cpu().numpy()
        rows.append((img, txt, f.proprio, f.actions))
    return BCDataset.from_episodes(rows)


def train_policy(feats: Sequence[EpisodeFeatures], spec: TrainingSpec, seed: int, device: str | torch.device = "cpu",
                 *, use_features: bool = True, evaluate: Callable[[BCPolicy, LIVHead | None, int], float] | None = None,
                 progress: bool = False, text_terms: bool = True,
                 views: Sequence[EpisodeFeatures] = ()) -> TrainedPolicy:
    """LIV head (when ``use_features``) + BC of ``spec`` (``KitchenRunConfig.specs().training``) on cached
    features, on ``device``; ``evaluate(policy, head, step)`` -> success rate.

    ``progress`` shows a bar for the LIV-head and the BC steps (with the loss). ``text_terms=False`` trains the
    head without LIV's image-text terms (text features outside the image space: one-hot, another model's).
    ``views``: the features of the demos' augmented views and randomised renders (``--augment``,
    ``--demo-shift``), trained on as
    :func:`training_episodes` says; none: exactly the training on ``feats`` alone.
    """
    _seed_everything(seed)
    device = torch.device(device)
    bc_feats, head_feats = training_episodes(feats, views, spec)
    head, history, t0 = None, [], time.perf_counter()
    if use_features:
        head, history = train_liv_head([f.image for f in head_feats], [f.text for f in head_feats],
                                       spec.head_config(seed), device, progress=progress, text_terms=text_terms)
    t_liv = time.perf_counter() - t0
    dataset = bc_dataset(bc_feats, head, device)
    val_time = [0.0]

    def _evaluate(policy: BCPolicy, step: int) -> float:
        t = time.perf_counter()
        score = evaluate(policy, head, step)
        val_time[0] += time.perf_counter() - t
        return score

    t0 = time.perf_counter()
    result = train_bc(dataset, spec.bc_config(seed), device, _evaluate if evaluate is not None else None,
                      progress=progress)
    t_bc = time.perf_counter() - t0 - val_time[0]
    return TrainedPolicy(result, head, history, {"liv": t_liv, "bc": t_bc, "val_eval": val_time[0]})
