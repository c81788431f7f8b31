"""Build v5's pieces: the ResNet image tower (CLIP, Alpha-CLIP with its stem's alpha conv, Robotic-CLIP on it,
the shipped checkpoint format), the surface recolouring of the training renders (``SceneRecipe.texture``, the
plain views the teachers see, the data keys of earlier builds kept) and stage 1's ``text_init``.

RCLIP-Tiny(-RN) with random (seeded) weights; the renders are 32-64 px.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rclip_policy.encoders import build_encoder, load_encoder, save_encoder
from rclip_policy.encoders.alpha import AlphaModifiedResNet
from rclip_policy.encoders.clip import create_clip_model, is_resnet_config, is_supported_config
from rclip_policy.encoders.configs import get_model_config
from rclip_policy.pretrain.datasets import SceneSet
from rclip_policy.pretrain.objects import OBJECTS

from fakes import TINY, frames, randomize_alpha

TINY_RN = "random:RCLIP-Tiny-RN"


# ------------------------------------------------------------------------------------------------ the RN tower
def test_resnet_configs_are_supported_and_other_towers_refused():
    assert is_resnet_config(get_model_config("RCLIP-Mini-RN")) and is_supported_config(get_model_config("RN50"))
    assert not is_resnet_config(get_model_config("RCLIP-Mini")) and is_supported_config(get_model_config("RCLIP-Mini"))
    model, _ = create_clip_model("RCLIP-Tiny-RN")
    assert type(model.visual).__name__ == "ModifiedResNet"
    with pytest.raises(ValueError, match="ModifiedResNet"):
        create_clip_model("ViT-B-16-SigLIP")  # a timm tower: neither kind


def test_alpha_resnet_is_clip_until_its_alpha_conv_learns():
    clip, alpha = build_encoder("clip", weights=TINY_RN), build_encoder("alpha", weights=TINY_RN)
    assert isinstance(alpha.model.visual, AlphaModifiedResNet)
    w = alpha.model.visual.conv1_alpha.weight
    assert w.shape == (4, 1, 3, 3) and torch.count_nonzero(w) == 0  # width 8 // 2 filters, like conv1
    rgb, mask = frames(3)
    torch.testing.assert_close(alpha.encode_image(rgb, mask), clip.encode_image(rgb), atol=1e-6, rtol=0)
    randomize_alpha(alpha)
    assert not torch.allclose(alpha.encode_image(rgb, mask), alpha.encode_image(rgb))
    with pytest.raises(TypeError, match="expected an open_clip ModifiedResNet, got VisionTransformer"):
        AlphaModifiedResNet.adopt(build_encoder("clip", weights=TINY).model.visual)


def test_resnet_checkpoints_round_trip_in_the_shipped_format(tmp_path):
    alpha = build_encoder("alpha", weights=TINY_RN)
    randomize_alpha(alpha)
    path = save_encoder(alpha, tmp_path / "alpha-rn")
    back = load_encoder(path, kind="alpha")
    rgb, mask = frames(2)
    assert isinstance(back.model.visual, AlphaModifiedResNet) and back.backbone == "RCLIP-Tiny-RN"
    torch.testing.assert_close(back.encode_image(rgb, mask), alpha.encode_image(rgb, mask), atol=1e-6, rtol=0)
    robotic = build_encoder("robotic", weights=TINY_RN)  # the adapter stays a ViT, on the ResNet Alpha-CLIP
    assert robotic.encode_image(rgb, mask).shape == (2, 32)
    feats = robotic.encode_text_with_frames(["open the microwave"] * 2, rgb, mask, rgb, mask)
    assert feats.shape == (2, 32) and torch.isfinite(feats).all()


def test_stage1_text_init_takes_the_text_tower_and_refuses_another_shape():
    from rclip_policy.common.errors import CheckpointError  # noqa: PLC0415
    from rclip_policy.pretrain.build import _take_text_tower  # noqa: PLC0415

    student, source = build_encoder("clip", weights=TINY_RN, seed=1), build_encoder("clip", weights=TINY, seed=2)
    visual = {k: v.clone() for k, v in student.model.state_dict().items() if k.startswith("visual.")}
    _take_text_tower(student, source, TINY)
    texts = ["the microwave is open", "the light is off"]
    torch.testing.assert_close(student.encode_text(texts), source.encode_text(texts))
    assert all(torch.equal(v, student.model.state_dict()[k]) for k, v in visual.items())  # the image tower kept
    with pytest.raises(CheckpointError, match="text tower does not fit"):
        _take_text_tower(student, build_encoder("clip", weights="random:RCLIP-Mini"), "random:RCLIP-Mini")


# ------------------------------------------------------------------------------------- recoloured training views
def test_recoloured_renders_change_the_surfaces_and_keep_a_plain_twin():
    """texture 1 (beyond any build's limit, to see it clearly): the frame differs from its plain twin on the
    surfaces, while the task objects' pixels stay (nearly) as they were; texture 0 keeps no twin."""
    from rclip_policy.pretrain.scenes import KitchenSceneSampler, SceneRecipe  # noqa: PLC0415

    sampler = KitchenSceneSampler(SceneRecipe(image_size=48, camera_jitter=0.0, texture=1.0))
    try:
        rgb, bits, _ = sampler.sample(np.random.default_rng(3))
        diff = np.abs(rgb.astype(int) - sampler.plain.astype(int)).sum(-1)
        objects = bits > 0
        assert diff[~objects].mean() > 20 and diff[objects].mean() < 0.25 * diff[~objects].mean()
    finally:
        sampler.close()
    plain = KitchenSceneSampler(SceneRecipe(image_size=32, camera_jitter=0.0))
    try:
        plain.sample(np.random.default_rng(3))
        assert plain.plain is None
    finally:
        plain.close()


def test_the_data_keys_of_builds_without_recolouring_are_unchanged():
    from rclip_policy.pretrain.data import pretraining_data_folders  # noqa: PLC0415

    before = pretraining_data_folders("x")
    assert before == pretraining_data_folders("x", texture=0.0)
    v5 = pretraining_data_folders("x", texture=0.3)
    assert v5.scenes != before.scenes and v5.clips != before.clips
    assert (v5.heldout_scenes, v5.heldout_clips) == (before.heldout_scenes, before.heldout_clips)  # gates comparable


def test_v5_resolves_its_recolouring_and_a_wider_one_is_refused():
    from rclip_policy.pretrain.config import BuildConfig  # noqa: PLC0415
    from rclip_policy.pretrain.shift_ranges import check_build  # noqa: PLC0415

    assert check_build(BuildConfig(recipe="v5")).texture == 0.3
    assert check_build(BuildConfig(recipe="v4")).texture == 0.0
    with pytest.raises(ValueError, match="surface recolouring"):
        check_build(BuildConfig(recipe="v5", texture=0.5))


@pytest.mark.parametrize("kind", ["clip", "alpha"])
def test_the_teacher_sees_the_plain_views(kind):
    """A teacher equal to the student, no augmentation: the distillation term starts at 0 when the plain views are
    the frames themselves and above 0 when they differ, so the teacher reads ``rgb_plain``."""
    from rclip_policy.pretrain.stage1_clip import ClipStageConfig, train_clip_stage  # noqa: PLC0415
    from rclip_policy.pretrain.stage2_alpha import AlphaStageConfig, train_alpha_stage  # noqa: PLC0415

    torch.set_num_threads(1)
    train, config, extra = ((train_clip_stage, ClipStageConfig, {"train_text": False}) if kind == "clip" else
                            (train_alpha_stage, AlphaStageConfig, {"rest_scale": 1.0}))
    rng = np.random.default_rng(0)
    n = 8
    rgb = rng.integers(0, 255, (n, 64, 64, 3), dtype=np.uint8)
    bits, states = np.full((n, 64, 64), 0b1111111, np.uint8), rng.random((n, len(OBJECTS))) < 0.5

    def first_distill(plain: np.ndarray) -> float:
        enc, teacher = build_encoder(kind, weights=TINY), build_encoder(kind, weights=TINY)
        cfg = config(steps=1, batch_size=n, warmup=1, log_every=1, distill=1.0, teacher=TINY, **extra)
        return train(enc, SceneSet(rgb, bits, states, plain), cfg, progress=False, teacher=teacher)["history"][0]["distill"]

    assert first_distill(rgb.copy()) == pytest.approx(0.0, abs=1e-6)
    assert first_distill(255 - rgb) > 1e-3
