"""The encoder build's multi-positive contrastive loss: the CLIP loss for a permutation, a case by hand
(shared and duplicated captions), and its gradients.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from rclip_policy.pretrain.losses import multi_positive_contrastive_loss


# ------------------------------------------------------------------------------------------ multi-positive loss
def test_multi_positive_loss_equals_clip_loss_for_a_permutation():
    g = torch.Generator().manual_seed(0)
    img, txt = torch.randn(5, 8, generator=g), torch.randn(5, 8, generator=g)
    logits = 10.0 * F.normalize(img, dim=-1) @ F.normalize(txt, dim=-1).T
    target = torch.arange(5)
    clip = (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target)) / 2
    ours = multi_positive_contrastive_loss(img, txt, torch.eye(5, dtype=torch.bool), 10.0)
    torch.testing.assert_close(ours, clip)


def test_multi_positive_loss_by_hand():
    # 2 images, 2 captions: caption 0 is true of both images, caption 1 of none (a counterfactual).
    img = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    txt = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    pos = torch.tensor([[True, False], [True, False]])
    s = 2.0
    logits = s * img @ txt.T  # [[2, 0], [0, 2]]
    i2t = -(torch.log_softmax(logits, 1)[:, 0]).mean()
    t2i = -(torch.log_softmax(logits.T[0], 0)).mean()  # caption 0 only: uniform target over both images
    torch.testing.assert_close(multi_positive_contrastive_loss(img, txt, pos, s), (i2t + t2i) / 2)
    # a duplicated caption marked positive is not pushed away from its image (i2t target spread over both)
    dup = multi_positive_contrastive_loss(img, torch.cat([txt[:1], txt[:1]]), torch.ones(2, 2, dtype=torch.bool), s)
    p = torch.softmax(torch.tensor([2.0, 0.0]), 0)
    assert dup.item() == pytest.approx((np.log(2) - 0.5 * torch.log(p).sum().item()) / 2, abs=1e-6)
    with pytest.raises(ValueError, match="at least one positive"):
        multi_positive_contrastive_loss(img, txt, torch.tensor([[True, False], [False, False]]), s)


def test_loss_has_gradients():
    img = torch.randn(4, 6, requires_grad=True)
    txt = torch.randn(3, 6, requires_grad=True)
    pos = torch.tensor([[1, 0, 0], [1, 1, 0], [0, 0, 1], [0, 1, 1]], dtype=torch.bool)
    multi_positive_contrastive_loss(img, txt, pos, torch.tensor(5.0)).backward()
    assert img.grad.abs().sum() > 0 and txt.grad.abs().sum() > 0
