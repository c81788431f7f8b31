"""Build v3's view augmentation (``encoders.augment``) and view-consistency loss, on hand-made images and features."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from rclip_policy.encoders.augment import (
    AugmentConfig,
    augment,
    augment_normalised,
    augment_uint8,
    draw_params,
    tile_params,
)
from rclip_policy.pretrain.losses import feature_distillation_loss, view_consistency_loss
from rclip_policy.pretrain.presets import V3_AUGMENT


def _identity(n: int):
    return draw_params(np.random.default_rng(0), n, AugmentConfig())


def test_no_ranges_is_the_identity_on_frames_and_masks() -> None:
    rgb = (np.random.default_rng(1).random((3, 20, 20, 3)) * 255).astype(np.uint8)
    mask = (np.random.default_rng(2).random((3, 20, 20)) > 0.5).astype(np.uint8)
    out, m = augment_uint8(rgb, mask, _identity(3))
    assert np.array_equal(out, rgb) and np.array_equal(m, mask) and m.dtype == mask.dtype
    assert not AugmentConfig().active and V3_AUGMENT.active


def test_a_shift_moves_the_content_by_whole_pixels() -> None:
    img = torch.zeros(1, 3, 32, 32)
    img[..., 10, 10] = 1.0
    p = _identity(1)
    p.shift[:] = [[1 / 32, 2 / 32]]  # x by +1 px, y by +2 px (fractions of the side)
    out, _ = augment(img, p)
    assert torch.nonzero(out[0, 0] > 0.5).tolist() == [[12, 11]]


def test_masks_move_with_the_image_and_stay_binary() -> None:
    rgb = np.zeros((8, 64, 64, 3), np.uint8)
    rgb[:, 20:40, 24:44] = 255
    mask = (rgb[..., 0] > 0).astype(np.uint8)
    p = draw_params(np.random.default_rng(3), 8, replace(V3_AUGMENT, brightness=0, contrast=0, saturation=0,
                                                          channel_gain=0, blur_p=0))
    out, m = augment_uint8(rgb, mask, p)
    assert set(np.unique(m)) <= {0, 1}
    bright = out[..., 0] > 127
    iou = (bright & (m > 0)).sum((1, 2)) / (bright | (m > 0)).sum((1, 2))
    assert iou.min() > 0.9
    assert not np.array_equal(out, rgb)  # it did move them


def test_photometric_factors_by_hand() -> None:
    grey = torch.full((1, 3, 4, 4), 0.5)
    p = _identity(1)
    p.brightness[:] = 1.2
    assert torch.allclose(augment(grey, p)[0], torch.full_like(grey, 0.6))
    colour = torch.tensor([0.2, 0.4, 0.6]).reshape(1, 3, 1, 1).expand(1, 3, 2, 2).clone()
    p = _identity(1)
    p.saturation[:] = 0.0  # every channel becomes the luma: 0.299 * 0.2 + 0.587 * 0.4 + 0.114 * 0.6 = 0.363
    assert torch.allclose(augment(colour, p)[0], torch.full_like(colour, 0.363), atol=1e-6)
    p = _identity(1)
    p.gain[:] = [[2.0, 1.0, 0.5]]
    assert torch.allclose(augment(colour, p)[0][0, :, 0, 0], torch.tensor([0.4, 0.4, 0.3]))


def test_blur_keeps_a_flat_image_and_spreads_a_point() -> None:
    flat = torch.full((2, 3, 9, 9), 0.25)
    p = _identity(2)
    p.sigma[:] = [0.0, 1.0]
    assert torch.allclose(augment(flat, p)[0], flat)
    point = torch.zeros(2, 3, 9, 9)
    point[..., 4, 4] = 1.0
    out = augment(point, p)[0]
    assert torch.equal(out[0], point[0])  # sigma 0: untouched
    assert out[1, 0, 4, 4] < 0.5 and abs(float(out[1, 0].sum()) - 1.0) < 1e-5  # spread, mass kept


def test_draws_are_seeded_and_one_range_does_not_change_the_others() -> None:
    a = draw_params(np.random.default_rng(5), 4, V3_AUGMENT)
    b = draw_params(np.random.default_rng(5), 4, V3_AUGMENT)
    c = draw_params(np.random.default_rng(5), 4, replace(V3_AUGMENT, brightness=0.0))
    assert np.array_equal(a.shift, b.shift) and np.array_equal(a.gain, b.gain)
    assert np.array_equal(a.shift, c.shift) and np.array_equal(a.contrast, c.contrast)
    assert np.all(c.brightness == 1.0) and not np.all(a.brightness == 1.0)
    assert np.abs(a.shift).max() <= V3_AUGMENT.shift
    t = tile_params(a, 2)
    assert len(t) == 8 and np.array_equal(t.shift[:4], t.shift[4:])


def test_a_share_p_of_the_views_is_augmented_and_the_rest_left_canonical() -> None:
    full = draw_params(np.random.default_rng(3), 200, replace(V3_AUGMENT, p=1.0))
    half = draw_params(np.random.default_rng(3), 200, V3_AUGMENT)
    kept = (half.scale == 1.0) & (half.sigma == 0.0) & np.all(half.shift == 0.0, 1) & np.all(half.gain == 1.0, 1)
    assert 0.35 < kept.mean() < 0.65  # p = 0.5
    assert np.all(half.brightness[kept] == 1.0) and np.all(half.angle[kept] == 0.0)
    # the transformed rows are the p = 1 draws themselves: p is drawn last
    assert np.array_equal(half.shift[~kept], full.shift[~kept]) and np.array_equal(half.gain[~kept], full.gain[~kept])
    x = torch.rand(200, 3, 16, 16)
    y, _ = augment(x, half)
    idx = torch.as_tensor(np.flatnonzero(kept))
    assert torch.allclose(y[idx], x[idx], atol=1e-5)
    assert not replace(V3_AUGMENT, p=0.0).active and V3_AUGMENT.active


def test_normalised_inputs_round_trip_and_alpha_moves_with_the_image() -> None:
    mean = torch.tensor([0.48, 0.46, 0.41]).view(1, 3, 1, 1)
    std = torch.tensor([0.27, 0.26, 0.28]).view(1, 3, 1, 1)
    x = torch.rand(2, 3, 16, 16)
    alpha01 = torch.zeros(2, 1, 16, 16)
    alpha01[..., 4:8, 4:8] = 1.0
    px, al = (x - mean) / std, (alpha01 - 0.5) / 0.26
    y, a = augment_normalised(px, _identity(2), mean, std, al)
    assert torch.allclose(y, px, atol=1e-5) and torch.allclose(a, al, atol=1e-5)
    p = _identity(2)
    p.shift[:] = 2 / 16
    _, a = augment_normalised(px, p, mean, std, al)
    assert torch.allclose(a * 0.26 + 0.5, torch.roll(alpha01, (2, 2), (2, 3)), atol=1e-5)


def test_view_consistency_by_hand() -> None:
    f = torch.randn(5, 8)
    assert float(view_consistency_loss(f.repeat_interleave(2, 0), 2)) == pytest.approx(0.0, abs=1e-6)
    assert float(view_consistency_loss(torch.tensor([[1.0, 0.0], [0.0, 3.0]]), 2)) == pytest.approx(1.0)
    # three views e1, e1, e2: the six ordered pairs' cosines are 1, 0, 1, 0, 0, 0 -> 1 - 1/3
    three = torch.tensor([[1.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    assert float(view_consistency_loss(three, 3)) == pytest.approx(2 / 3)
    with pytest.raises(ValueError, match="views"):
        view_consistency_loss(f, 1)
    with pytest.raises(ValueError, match="whole number"):
        view_consistency_loss(f, 2)


def test_feature_distillation_by_hand() -> None:
    s = torch.tensor([[1.0, 0.0], [0.0, 2.0], [3.0, 0.0], [1.0, 1.0]])
    # rows: parallel (0), orthogonal (1), opposite (2), 45 degrees (1 - 1/sqrt 2) -> mean (4 - 1/sqrt 2) / 4
    t = torch.tensor([[5.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    assert float(feature_distillation_loss(s, t)) == pytest.approx((4 - 2 ** -0.5) / 4)
    assert float(feature_distillation_loss(s, 2 * s)) == pytest.approx(0.0, abs=1e-6)
    student = s.clone().requires_grad_(True)
    teacher = t.clone().requires_grad_(True)
    feature_distillation_loss(student, teacher).backward()
    assert student.grad is not None and teacher.grad is None  # the teacher's features are constants
    with pytest.raises(ValueError, match="differ in shape"):
        feature_distillation_loss(s, t[:3])


def test_pair_stream_moves_both_frames_alike_and_keeps_the_pairs() -> None:
    from rclip_policy.pretrain.datasets import ClipSet
    from rclip_policy.pretrain.stage3_robotic import ClipPairStream

    rng = np.random.default_rng(0)
    frame = (rng.random((1, 1, 32, 32, 3)) * 255).astype(np.uint8)
    rgb = np.repeat(np.repeat(frame, 4, 1), 2, 0)  # 2 clips x 4 identical frames
    mask = np.zeros((2, 4, 32, 32), np.uint8)
    mask[..., 8:16, 8:16] = 1
    clips = ClipSet(rgb=rgb, mask=mask, action=np.array([0, 1]))
    plain = ClipPairStream(clips, 3).batch(1)
    aug = ClipPairStream(clips, 3, augment=V3_AUGMENT).batch(1)
    assert list(aug.instructions) == list(plain.instructions)
    assert np.array_equal(aug.rgb_t1, aug.rgb_t2) and np.array_equal(aug.mask_t1, aug.mask_t2)
    assert not np.array_equal(aug.rgb_t1, plain.rgb_t1)


def test_pair_stream_keeps_the_clean_pairs_for_the_consistency_term() -> None:
    from rclip_policy.pretrain.datasets import ClipSet
    from rclip_policy.pretrain.stage3_robotic import ClipPairStream

    rng = np.random.default_rng(0)
    rgb = (rng.random((2, 4, 32, 32, 3)) * 255).astype(np.uint8)
    mask = np.zeros((2, 4, 32, 32), np.uint8)
    mask[..., 8:16, 8:16] = 1
    clips = ClipSet(rgb=rgb, mask=mask, action=np.array([0, 1]))
    plain = ClipPairStream(clips, 3).batch(2)
    aug = ClipPairStream(clips, 3, augment=replace(V3_AUGMENT, p=1.0), keep_clean=True).batch(2)
    assert ClipPairStream(clips, 3, augment=V3_AUGMENT).batch(2).clean is None  # only when asked
    for f in ("rgb_t1", "mask_t1", "rgb_t2", "mask_t2"):  # the clean pairs are the unaugmented stream's
        assert np.array_equal(getattr(aug.clean, f), getattr(plain, f))
    assert list(aug.clean.instructions) == list(plain.instructions) == list(aug.instructions)
    assert not np.array_equal(aug.rgb_t1, plain.rgb_t1)


def test_text_consistency_by_hand() -> None:
    from rclip_policy.pretrain.adapter_losses import text_consistency_loss

    p = torch.tensor([[1.0, 0.0], [0.0, 1.0]], requires_grad=True)
    clean = torch.tensor([[0.0, 1.0], [0.0, 1.0]], requires_grad=True)
    loss = text_consistency_loss(p, clean)  # squared distances 2 and 0 -> mean 1
    assert float(loss) == pytest.approx(1.0)
    loss.backward()
    assert torch.allclose(p.grad, torch.tensor([[1.0, -1.0], [0.0, 0.0]])) and clean.grad is None
