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

__all__ = ["TrainedPolicy", "train_policy", "bc_dataset"]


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
                 progress: bool = False, text_terms: bool = True) -> TrainedPolicy:
    """LIV head (when ``use_features``) + BC of ``spec`` (``KitchenRunConfig.specs().training``) on cached
    features, on ``device``; ``evaluate(policy, head, step)`` -> success rate.

    ``progress`` shows a bar for the LIV-head and the BC steps (with the loss). ``text_terms=False`` trains the
    head without LIV's image-text terms (text features outside the image space: one-hot, another model's).
    """
    _seed_everything(seed)
    device = torch.device(device)
    head, history, t0 = None, [], time.perf_counter()
    if use_features:
        head, history = train_liv_head([f.image for f in feats], [f.text for f in feats], spec.head_config(seed),
                                       device, progress=progress, text_terms=text_terms)
    t_liv = time.perf_counter() - t0
    dataset = bc_dataset(feats, head, device)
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
