"""Robotic-CLIP losses against values worked out by hand on 2x2 examples."""

from __future__ import annotations

import math

import pytest
import torch

from rclip_policy.pretrain.adapter_losses import robotic_clip_loss, triplet_loss, two_frame_contrastive_loss

# Case A (tau = 1):
#   p  = [[1, 0], [0, 1]],  v1 = [[1, 0], [0, 1]],  v2 = [[1, 0], [1, 0]]
#   F1 = v1 p^T = [[1, 0], [0, 1]],   F2 = v2 p^T = [[1, 0], [1, 0]]
#   log softmax([1, 0])_0 = 1 - log(e + 1) = 1 - 1.3132617 = -0.3132617
#   log softmax([1, 0])_1 = 0 - log(e + 1)               = -1.3132617
#   row terms: F1 row 0 -> -0.3132617, F1 row 1 ([0, 1], target 1) -> -0.3132617,
#              F2 row 0 -> -0.3132617, F2 row 1 ([1, 0], target 1) -> -1.3132617
#   L_con = -(1/2) * (-0.3132617 * 3 - 1.3132617) = -(1/2) * (-2.2530468) = 1.1265234
#   triplet (eps = 0.1): i=0: ||v2-p|| = 0, ||v1-p|| = 0 -> max(0 - 0 + 0.1, 0) = 0.1
#                        i=1: ||[1,-1]|| = sqrt(2) = 1.4142136, ||v1-p|| = 0 -> 1.5142136
#   L_tri = (0.1 + 1.5142136) / 2 = 0.8071068
#   L = 0.1 * 1.1265234 + 0.8071068 = 0.9197591
P = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
V1 = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
V2 = torch.tensor([[1.0, 0.0], [1.0, 0.0]])


def test_contrastive_case_a():
    assert two_frame_contrastive_loss(V1, V2, P, tau=1.0).item() == pytest.approx(1.1265234, abs=1e-6)


def test_triplet_case_a():
    assert triplet_loss(V1, V2, P, eps=0.1).item() == pytest.approx(0.8071068, abs=1e-6)


def test_total_case_a_and_ablation():
    terms = robotic_clip_loss(V1, V2, P, tau=1.0, eps=0.1, lam=0.1)
    assert terms.total.item() == pytest.approx(0.9197591, abs=1e-6)
    no_tri = robotic_clip_loss(V1, V2, P, tau=1.0, eps=0.1, lam=0.1, use_triplet=False)
    assert no_tri.total.item() == pytest.approx(0.11265234, abs=1e-6)
    assert no_tri.triplet.item() == pytest.approx(0.8071068, abs=1e-6)  # still reported


def test_contrastive_uses_cosine_and_temperature():
    # Case B: same directions as case A but scaled (cosines unchanged), tau = 0.5:
    #   F/tau rows: [2, 0] -> log softmax_0 = 2 - log(e^2 + 1) = 2 - 2.1269280 = -0.1269280
    #               log softmax_1 of [2, 0]     = 0 - 2.1269280 = -2.1269280
    #   rows: F1 r0 -0.1269280, F1 r1 -0.1269280, F2 r0 -0.1269280, F2 r1 -2.1269280 -> sum -2.5077120
    #   L_con = 2.5077120 / 2 = 1.2538560
    v1, v2, p = V1 * torch.tensor([[2.0], [3.0]]), V2 * 5.0, P * 0.5
    expected = (3 * (math.log(math.e**2 + 1) - 2) + math.log(math.e**2 + 1)) / 2
    assert expected == pytest.approx(1.2538560, abs=1e-6)
    assert two_frame_contrastive_loss(v1, v2, p, tau=0.5).item() == pytest.approx(1.2538560, abs=1e-6)


def test_triplet_satisfied_margin_is_zero():
    # Later frame at the text (distance 0), earlier frame at distance 1: 0 - 1 + 0.5 < 0 -> 0 for both rows.
    p = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    v2 = p.clone()
    v1 = torch.tensor([[1.0, 1.0], [1.0, 1.0]])  # ||v1 - p|| = 1 for both rows
    assert triplet_loss(v1, v2, p, eps=0.5).item() == 0.0
    # eps = 1.5: max(0 - 1 + 1.5, 0) = 0.5 per row -> mean 0.5
    assert triplet_loss(v1, v2, p, eps=1.5).item() == pytest.approx(0.5)


def test_losses_are_differentiable():
    p = P.clone().requires_grad_(True)
    robotic_clip_loss(V1, V2, p, tau=0.07).total.backward()
    assert p.grad is not None and torch.isfinite(p.grad).all()
