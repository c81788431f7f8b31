"""Robotic-CLIP's training losses, as pure functions of feature batches.

With v1, v2 the image features of frames t1 < t2 and p the frame-conditioned text features of the same B videos:

* two-frame contrastive loss, on cosine similarities F1[i,j] = cos(v1_i, p_j), F2[i,j] = cos(v2_i, p_j)::

      L_con = -(1/B) sum_i [ log softmax_j(F1[i,:]/tau)_i + log softmax_j(F2[i,:]/tau)_i ]

* triplet loss with margin eps (the later frame must sit closer to its text than the earlier one)::

      L_tri = (1/B) sum_i max(||v2_i - p_i|| - ||v1_i - p_i|| + eps, 0)

  on the features as given (the encoder passes L2-normalised ones, so distances lie in [0, 2]);

* total ``L = lam * L_con + L_tri`` (lam = 0.1 in the paper); ``use_triplet=False`` drops L_tri (the ablation);

* (ours, build v4) a consistency term on augmented pairs, ``L_cons = (1/B) sum_i ||p_i - sg(p~_i)||^2`` with p~ the
  text features of the same pair unaugmented (stop-gradient): the contrastive and triplet terms only ask the text of
  a pair to pick its action among a batch's few, so nothing stops a moved or re-lit pair from moving its text far
  while still picking right; the policy reads that text as an input and meets such moves at test time.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

__all__ = ["LossTerms", "two_frame_contrastive_loss", "triplet_loss", "robotic_clip_loss", "text_consistency_loss"]


class LossTerms(NamedTuple):
    total: torch.Tensor
    contrastive: torch.Tensor
    triplet: torch.Tensor


def two_frame_contrastive_loss(v1: torch.Tensor, v2: torch.Tensor, p: torch.Tensor, tau: float) -> torch.Tensor:
    """L_con: both frames' image-to-text cross-entropy over the batch (matching index = positive)."""
    p = F.normalize(p, dim=-1)
    target = torch.arange(p.shape[0], device=p.device)
    f1 = F.normalize(v1, dim=-1) @ p.T
    f2 = F.normalize(v2, dim=-1) @ p.T
    # cross_entropy(mean) = -(1/B) sum_i log softmax(row_i)_i, one term per frame.
    return F.cross_entropy(f1 / tau, target) + F.cross_entropy(f2 / tau, target)


def triplet_loss(v1: torch.Tensor, v2: torch.Tensor, p: torch.Tensor, eps: float) -> torch.Tensor:
    """L_tri: hinge on how much closer to its text the later frame is than the earlier one."""
    d2 = torch.linalg.vector_norm(v2 - p, dim=-1)
    d1 = torch.linalg.vector_norm(v1 - p, dim=-1)
    return torch.clamp(d2 - d1 + eps, min=0).mean()


def robotic_clip_loss(
    v1: torch.Tensor, v2: torch.Tensor, p: torch.Tensor, *, tau: float = 0.07, eps: float = 0.1,
    lam: float = 0.1, use_triplet: bool = True,
) -> LossTerms:
    """L = lam * L_con + L_tri (L_tri left out when ``use_triplet`` is False; it is still reported)."""
    con = two_frame_contrastive_loss(v1, v2, p, tau)
    tri = triplet_loss(v1, v2, p, eps)
    total = lam * con + (tri if use_triplet else torch.zeros_like(tri))
    return LossTerms(total, con, tri)


def text_consistency_loss(p: torch.Tensor, p_clean: torch.Tensor) -> torch.Tensor:
    """L_cons: mean squared distance of each pair's text features to its unaugmented pair's, which get no
    gradient (the clean text is the target, the augmented pair moves towards it)."""
    return (p - p_clean.detach()).pow(2).sum(dim=-1).mean()
