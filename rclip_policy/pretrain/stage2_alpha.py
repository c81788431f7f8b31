"""Stage 2: Alpha-CLIP tuning of the stage-1 model (:func:`train_alpha_stage`).

``conv1_alpha`` is trained from zero at ``lr``, the rest of the visual tower at ``lr * rest_scale``
(:func:`rclip_policy.encoders.alpha_finetune_param_groups`); the text tower and logit scale stay frozen (as in
Alpha-CLIP; text features are therefore cached by string, :class:`.towers.TextCache`). Samples mix region samples
(one object's mask from ``bits``, a caption about that object) with whole-image samples (all-ones mask, a scene
caption), as Alpha-CLIP mixes region and whole-image data; objects with nearly empty masks are skipped. Build v3
augments image and alpha channel by the same move (:mod:`.augment`) and can show each drawn scene ``views`` times
with stage 1's view-consistency term, and tie each augmented view's feature to a frozen teacher's feature of the
same view and mask unaugmented (``distill``; build v3's teacher is v2's alpha-mini). Batch
``s`` is drawn from ``default_rng([seed, 2, s])``; the loop is :func:`.loop.train_stage`'s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rclip_policy.encoders import alpha_finetune_param_groups
from rclip_policy.encoders.alpha import AlphaCLIPEncoder
from rclip_policy.encoders.augment import AugmentConfig, augment_encoder_inputs, draw_params
from rclip_policy.pretrain.captions import (
    caption_positives,
    counterfactual,
    merge_caption_columns,
    region_caption,
    scene_caption,
    unique_captions,
)
from rclip_policy.pretrain.datasets import SceneSet, min_mask_pixels, object_masks
from rclip_policy.pretrain.losses import (
    feature_distillation_loss,
    multi_positive_contrastive_loss,
    view_consistency_loss,
)
from rclip_policy.pretrain.loop import train_stage
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.towers import TextCache, frozen_teacher, preprocess_all, teacher_pixels

__all__ = ["AlphaStageConfig", "sample_regions", "train_alpha_stage"]


@dataclass
class AlphaStageConfig:
    """Stage-2 (Alpha-CLIP tuning) settings.

    Attributes:
        steps / batch_size / warmup: as in stage 1.
        lr: learning rate of ``conv1_alpha`` (zero-initialised); rest_scale: the rest of the visual tower gets
            ``lr * rest_scale`` (the official recipe's structure, 4e-5 and 0.01x there for a pretrained ViT and
            a far longer schedule; ours are larger for a few thousand steps).
        p_whole: share of whole-image samples (all-ones mask, scene caption); the rest are region samples.
        p_single: single-object state captions among the whole-image captions (as in stage 1).
        min_pixels_at_128: objects with fewer mask pixels (scaled from a 128x128 frame) are not used as regions.
        counterfactuals: add the one-clause-flipped twin of every stated caption.
        augment / views / consistency: as :class:`.stage1_clip.ClipStageConfig`'s (the alpha channel moves with
            the image; a scene's views share its region and mask).
        distill / teacher: as :class:`.stage1_clip.ClipStageConfig`'s; ``teacher`` names an Alpha-CLIP-kind
            encoder (e.g. ``shipped:alpha-mini@v2``), which sees the unaugmented image and mask.
    """

    steps: int = 600
    batch_size: int = 128
    lr: float = 5e-4
    rest_scale: float = 0.1
    weight_decay: float = 0.05
    warmup: int = 50
    p_whole: float = 0.3
    p_single: float = 0.5
    min_pixels_at_128: int = 8
    counterfactuals: bool = True
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    views: int = 1
    consistency: float = 0.0
    distill: float = 0.0
    teacher: str | None = None
    seed: int = 0
    ckpt_every: int = 100
    log_every: int = 10


def sample_regions(states: np.ndarray, pixel_counts: np.ndarray, rng: np.random.Generator, p_whole: float,
                   min_pixels: int) -> np.ndarray:
    """Per image: an object index whose mask has >= min_pixels pixels, or -1 (whole image)."""
    out = np.full(len(states), -1)
    for j in range(len(states)):
        ok = np.flatnonzero(pixel_counts[j] >= min_pixels)
        if len(ok) and rng.random() >= p_whole:
            out[j] = int(ok[int(rng.integers(len(ok)))])
    return out


def train_alpha_stage(
    encoder: AlphaCLIPEncoder, scenes: SceneSet, cfg: AlphaStageConfig, *, state_path: Path | None = None,
    progress: bool = True, tag: dict[str, Any] | None = None, restart: bool = False,
    teacher: AlphaCLIPEncoder | None = None,
) -> dict[str, Any]:
    """Tune ``encoder``'s visual tower (conv1_alpha + the rest at a lower lr) in place; text tower frozen.
    ``state_path`` / ``tag`` / ``restart`` / ``teacher``: as in :func:`.stage1_clip.train_clip_stage`."""
    model = encoder.model
    device = encoder.device
    pixels = preprocess_all(encoder, scenes.rgb)
    # the teacher's view of a recoloured scene: the same view unrecoloured (as in stage 1)
    plain = teacher_pixels(encoder, scenes, pixels, cfg.distill)
    size = scenes.rgb.shape[1]
    counts = np.stack([object_masks(scenes.bits, k).reshape(len(scenes), -1).sum(1) for k in range(len(OBJECTS))], 1)
    min_px = min_mask_pixels(size, cfg.min_pixels_at_128)
    n = len(scenes)
    bsz = min(cfg.batch_size, n)
    model.requires_grad_(False)
    groups = alpha_finetune_param_groups(encoder, lr=cfg.lr, rest_scale=cfg.rest_scale)
    for g in groups:
        g["weight_decay"] = 0.0 if g["name"] == "conv1_alpha" else cfg.weight_decay
    opt = torch.optim.AdamW(groups, betas=(0.9, 0.98), eps=1e-6)
    model.visual.train()
    text = TextCache(encoder)
    scale = model.logit_scale.exp().detach()
    if cfg.consistency and cfg.views < 2:
        raise ValueError("AlphaStageConfig.consistency needs views >= 2")
    teacher = frozen_teacher(teacher, cfg.distill, "AlphaStageConfig")
    n_scene = bsz // cfg.views

    def step_fn(step: int) -> dict[str, float]:
        rng = np.random.default_rng([cfg.seed, 2, step])
        idx = np.sort(rng.choice(n, n_scene, replace=False))
        regions = np.repeat(sample_regions(scenes.states[idx], counts[idx], rng, cfg.p_whole, min_px), cfg.views)
        idx = np.repeat(idx, cfg.views)  # a scene's views side by side, with the same region
        st = scenes.states[idx]
        caps = [scene_caption(st[j], rng, cfg.p_single) if r < 0 else region_caption(int(r), bool(st[j, r]), rng)
                for j, r in enumerate(regions)]
        if cfg.counterfactuals:
            caps += [c for c in (counterfactual(c, rng) for c in caps) if c is not None]
        caps = unique_captions(caps)
        texts, pos_np = merge_caption_columns(caps, caption_positives(caps, st, regions))
        pos = torch.from_numpy(pos_np).to(device)
        masks = np.ones((len(idx), size, size), np.uint8)
        for j, r in enumerate(regions):
            if r >= 0:
                masks[j] = object_masks(scenes.bits[idx[j]], int(r))
        alpha = encoder.preprocess_mask(masks, len(idx)).float()
        img_in = pixels[idx].to(device, torch.float32)
        target = None
        if cfg.distill:  # the teacher sees the views and masks unaugmented, the surfaces as they were
            with torch.no_grad():
                target = teacher.model.visual(img_in if plain is pixels else plain[idx].to(device, torch.float32), alpha)
        if cfg.augment.active:
            img_in, alpha = augment_encoder_inputs(encoder, img_in, draw_params(rng, len(idx), cfg.augment), alpha)
        img = model.visual(img_in, alpha)
        loss = multi_positive_contrastive_loss(img, text(texts), pos, scale)
        consistency = view_consistency_loss(img, cfg.views) if cfg.consistency else torch.zeros(())
        distill = feature_distillation_loss(img, target) if target is not None else torch.zeros(())
        loss = loss + cfg.consistency * consistency + cfg.distill * distill
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_([p for g in groups for p in g["params"]], 1.0)
        opt.step()
        return {"loss": loss.item(), "regions": float((regions >= 0).mean()), "captions": float(len(caps)),
                "alpha_norm": model.visual.conv1_alpha.weight.norm().item(), "consistency": consistency.item(),
                "distill": distill.item()}

    return train_stage("alpha", encoder, opt, step_fn, cfg, state_path=state_path, progress=progress, tag=tag,
                       restart=restart)


