"""The losses of stages 1 and 2: symmetric InfoNCE with several positives per image and caption, and the
view-consistency term between augmented views of one scene, and the distillation term that ties an augmented
view's feature to a frozen teacher's feature of the same view unaugmented (build v3).

Pure functions of features and the positives matrix (:func:`.captions.caption_positives`); the adapter's loss
(stage 3) is :func:`rclip_policy.pretrain.adapter_losses.robotic_clip_loss`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["multi_positive_contrastive_loss", "view_consistency_loss", "feature_distillation_loss"]


def multi_positive_contrastive_loss(
    image_features: torch.Tensor, text_features: torch.Tensor, positives: torch.Tensor, logit_scale: torch.Tensor | float
) -> torch.Tensor:
    """Symmetric InfoNCE with several positives: cross-entropy against the uniform distribution over positives.

    Args:
        image_features: (B, D); text_features: (U, D) (normalised here).
        positives: (B, U) bool, every image row with at least one positive; caption columns without a positive
            (a counterfactual no image in the batch satisfies) only act as negatives of the image->text term.
        logit_scale: multiplier of the cosine similarities (CLIP's exp(logit_scale)).

    With one positive per row and column (a permutation) this is exactly CLIP's loss.
    """
    img = F.normalize(image_features, dim=-1)
    txt = F.normalize(text_features, dim=-1)
    logits = logit_scale * img @ txt.T
    pos = positives.to(logits.dtype)
    if bool((pos.sum(1) == 0).any()):
        raise ValueError("every image needs at least one positive caption")
    i2t = -(F.log_softmax(logits, dim=1) * pos / pos.sum(1, keepdim=True)).sum(1).mean()
    cols = pos.sum(0) > 0
    lt = logits.T[cols]
    pt = pos.T[cols]
    t2i = -(F.log_softmax(lt, dim=1) * pt / pt.sum(1, keepdim=True)).sum(1).mean()
    return (i2t + t2i) / 2


def view_consistency_loss(image_features: torch.Tensor, views: int) -> torch.Tensor:
    """Mean cosine distance, ``1 - cos``, between the augmented views of each scene.

    ``image_features`` (N * views, D) holds each scene's ``views`` rows one after the other. No negatives: pushing
    different scenes apart would reward telling them apart by their randomised lighting and tints, which is what
    the term is to remove; the contrastive loss beside it keeps the features from collapsing. 0 for identical
    views, 1 for orthogonal ones."""
    if views < 2:
        raise ValueError(f"view consistency needs >= 2 views per scene, got {views}")
    n, d = image_features.shape
    if n % views:
        raise ValueError(f"{n} feature rows are not a whole number of {views}-view groups")
    f = F.normalize(image_features, dim=-1).reshape(n // views, views, d)
    cos = f @ f.transpose(1, 2)  # (N, V, V)
    off = ~torch.eye(views, dtype=torch.bool, device=f.device)
    return 1.0 - cos[:, off].mean()


def feature_distillation_loss(student_features: torch.Tensor, teacher_features: torch.Tensor) -> torch.Tensor:
    """Mean cosine distance, ``1 - cos``, between each row of ``student_features`` and the same row of
    ``teacher_features`` (both (N, D); the teacher's are taken as constants).

    Build v3 feeds the student an augmented view and the teacher (the frozen start weights) the same view
    unaugmented, so the student learns to give a moved or re-lit frame the feature the teacher gives the canonical
    frame: invariance, without losing the state detail the teacher's canonical features hold (continuing v2 with
    augmentation alone lost the stove knob's state within 100 steps). 0 for parallel rows, 1 for orthogonal ones,
    2 for opposite ones."""
    if student_features.shape != teacher_features.shape:
        raise ValueError(f"student {tuple(student_features.shape)} and teacher {tuple(teacher_features.shape)} "
                         "features differ in shape")
    s = F.normalize(student_features, dim=-1)
    t = F.normalize(teacher_features.detach(), dim=-1)
    return 1.0 - (s * t).sum(-1).mean()
