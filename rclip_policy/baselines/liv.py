"""The LIV objective (Ma et al. 2023, arXiv 2306.00958) as pure functions over embeddings.

Everything here takes already-computed embeddings (torch tensors, last dim = feature dim) and returns scalar
losses, so the same code scores frozen features, trainable heads (``heads.py``) and hand-made test tensors.

Definitions (as in penn-pal-lab/LIV ``liv/trainer.py``, re-derived, not copied):

* similarity ``S(a, b) = cos(a, b) / (1 - gamma)``;
* VIP value loss for goal embeddings ``G`` with the constant self-supervised reward ``r = -1``::

      L_vip = (1 - gamma) * mean(-S(o_0, G))
              + log(eps + mean(exp(-(r + gamma * S(o_t+1, G) - S(o_t, G)))))

  optionally plus ONE more log-mean-exp term taken over the concatenation of ``num_negatives`` batch shuffles of
  the pairs ``(o_t, o_t+1)``; the goals are *not* shuffled, so each shuffled pair is scored against another
  sample's goal;
* image-text term: symmetric cross-entropy over cosine logits (temperature 1) between ``phi(goal frame)`` and
  ``psi(instruction)``; matching pairs are on the diagonal;
* total ``clip_w * L_clip + vision_w * L_vip(phi(g)) + lang_w * L_vip(psi(l))``. In both VIP terms the states
  ``o_0, o_t, o_t+1`` are image embeddings; only the goal differs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import torch
import torch.nn.functional as F

__all__ = [
    "LIVLossConfig",
    "liv_similarity",
    "vip_loss",
    "clip_loss",
    "liv_loss",
    "draw_permutations",
]


@dataclass
class LIVLossConfig:
    """Weights and constants of the LIV objective.

    Attributes:
        gamma: discount of the implicit value function; similarities are scaled by ``1 / (1 - gamma)``.
        clip_w: weight of the image-text InfoNCE term.
        vision_w: weight of the VIP term whose goal is the goal frame ``phi(g)``.
        lang_w: weight of the VIP term whose goal is the instruction ``psi(l)``. LIV's fine-tuning config used
            (clip, vision, lang) = (1, 1, 0) and pre-training (1, 1, 1) with 3 negatives; our default is the
            pre-training weighting without negatives, so the language goal shapes the representation.
        num_negatives: number of batch shuffles of (o_t, o_t+1) for the extra negatives term (0 = no term).
        reward: the constant self-supervised reward of every transition (LIV: -1).
        eps: added inside the log of the log-mean-exp terms (LIV: 1e-8).
    """

    gamma: float = 0.98
    clip_w: float = 1.0
    vision_w: float = 1.0
    lang_w: float = 1.0
    num_negatives: int = 0
    reward: float = -1.0
    eps: float = 1e-8

    # What run ids hash (``common.hashing.identity_fields``); later fields only when set away from their default.
    IDENTITY: ClassVar[tuple[str, ...]] = ("gamma", "clip_w", "vision_w", "lang_w", "num_negatives", "reward", "eps")


def liv_similarity(a: torch.Tensor, b: torch.Tensor, gamma: float = 0.98) -> torch.Tensor:
    """``cos(a, b) / (1 - gamma)`` along the last dim (broadcasting); inputs need not be normalised."""
    return F.cosine_similarity(a, b, dim=-1) / (1.0 - gamma)


def draw_permutations(n: int, count: int, generator: torch.Generator | None) -> list[torch.Tensor]:
    """``count`` random permutations of ``range(n)`` from a CPU ``generator`` (reproducible given its seed)."""
    return [torch.randperm(n, generator=generator) for _ in range(count)]


def _log_mean_exp_td(
    s_t: torch.Tensor, s_t1: torch.Tensor, gamma: float, reward: float, eps: float
) -> torch.Tensor:
    # log(eps + mean(exp(-(r + gamma * V(s') - V(s))))): the soft-max of negative TD errors, VIP's second term.
    # Evaluated as logaddexp(log eps, logsumexp(x) - log n): the same value, but exp never overflows (with
    # S in [-50, 50], -TD reaches 100 and exp(100) is inf in float32).
    x = -(reward + gamma * s_t1 - s_t)
    log_mean = torch.logsumexp(x, dim=0) - math.log(x.shape[0])
    return torch.logaddexp(torch.full_like(log_mean, math.log(eps)), log_mean)


def vip_loss(
    e0: torch.Tensor,
    et: torch.Tensor,
    et1: torch.Tensor,
    goal: torch.Tensor,
    gamma: float = 0.98,
    reward: float = -1.0,
    num_negatives: int = 0,
    generator: torch.Generator | None = None,
    perms: Sequence[torch.Tensor] | None = None,
    eps: float = 1e-8,
) -> torch.Tensor:
    """VIP value loss of states ``(o_0, o_t, o_t+1)`` towards per-sample goals.

    Args:
        e0, et, et1: (B, D) embeddings of the first frame, o_t and o_t+1.
        goal: (B, D) goal embeddings (goal frame or instruction), one per sample; never shuffled.
        gamma: discount; similarities are ``S = cos / (1 - gamma)``.
        reward: the constant per-transition reward (LIV: -1).
        num_negatives: batch shuffles of (o_t, o_t+1) for the extra log-mean-exp term; ignored when
            ``perms`` is given.
        generator: CPU generator the shuffles are drawn from (for determinism).
        perms: explicit shuffles (each a permutation of ``range(B)``); overrides ``num_negatives``.
        eps: added inside the logs.

    Returns:
        scalar loss tensor.
    """
    v0 = liv_similarity(e0, goal, gamma)
    loss = (1.0 - gamma) * torch.mean(-v0)
    loss = loss + _log_mean_exp_td(liv_similarity(et, goal, gamma), liv_similarity(et1, goal, gamma), gamma,
                                   reward, eps)
    if perms is None and num_negatives > 0:
        perms = draw_permutations(et.shape[0], num_negatives, generator)
    if perms:
        # one term over the concatenation of all shuffles (not one term per shuffle), as LIV does
        idx = torch.cat([p.to(et.device) for p in perms])
        goal_rep = goal.repeat(len(perms), 1)
        s_neg = liv_similarity(et[idx], goal_rep, gamma)
        s_neg_next = liv_similarity(et1[idx], goal_rep, gamma)
        loss = loss + _log_mean_exp_td(s_neg, s_neg_next, gamma, reward, eps)
    return loss


def clip_loss(img: torch.Tensor, txt: torch.Tensor) -> torch.Tensor:
    """Symmetric InfoNCE over cosine logits, temperature 1: (CE(image->text) + CE(text->image)) / 2.

    Args:
        img: (B, D) image embeddings (the goal frames); normalised here.
        txt: (B, D) text embeddings; sample i's text matches sample i's image.
    """
    logits = F.normalize(img, dim=-1) @ F.normalize(txt, dim=-1).T
    target = torch.arange(img.shape[0], device=img.device)
    return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target))


def liv_loss(
    e0: torch.Tensor,
    et: torch.Tensor,
    et1: torch.Tensor,
    eg: torch.Tensor,
    el: torch.Tensor,
    cfg: LIVLossConfig | None = None,
    generator: torch.Generator | None = None,
    clip_index: torch.Tensor | None = None,
    text_terms: bool = True,
) -> dict[str, torch.Tensor]:
    """The full LIV objective on one batch (``text_terms=False``: its image-only VIP term alone).

    Args:
        e0, et, et1, eg: (B, D) image embeddings of o_0, o_t, o_t+1 and the goal frame.
        el: (B, D) instruction embeddings.
        cfg: weights and constants (defaults: ``LIVLossConfig()``).
        generator: CPU generator for the negative shuffles (both VIP terms draw from it, vision first).
        clip_index: optional indices of the samples the InfoNCE term uses (e.g. one per distinct
            instruction, so that duplicates of the same text are not treated as negatives of each other).
        text_terms: False drops the two terms that compare images with text (InfoNCE and the language-goal
            VIP term): for text features that do not live in the image space (one-hot codes, another model's
            text tower), whose similarity to an image means nothing. ``el`` is then unused.

    Returns:
        dict with the unweighted terms ``clip``, ``vip_vision``, ``vip_lang`` and the weighted ``total``.
    """
    cfg = cfg or LIVLossConfig()
    vip_kw = dict(gamma=cfg.gamma, reward=cfg.reward, num_negatives=cfg.num_negatives, generator=generator,
                  eps=cfg.eps)
    if not text_terms:
        terms = {"vip_vision": vip_loss(e0, et, et1, eg, **vip_kw)}
        terms["total"] = cfg.vision_w * terms["vip_vision"]
        return terms
    g_img, g_txt = (eg, el) if clip_index is None else (eg[clip_index], el[clip_index])
    terms = {
        "clip": clip_loss(g_img, g_txt),
        "vip_vision": vip_loss(e0, et, et1, eg, **vip_kw),
        "vip_lang": vip_loss(e0, et, et1, el, **vip_kw),
    }
    terms["total"] = (cfg.clip_w * terms["clip"] + cfg.vision_w * terms["vip_vision"]
                      + cfg.lang_w * terms["vip_lang"])
    return terms
