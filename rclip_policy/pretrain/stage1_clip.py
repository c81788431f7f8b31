"""Stage 1: contrastive pretraining of an open_clip model (``RCLIP-Mini``) from random initialisation, image and
text towers together, on randomised static scenes (:func:`train_clip_stage`).

Captions are made from the true object states and re-drawn every step (:mod:`.captions`); each keeps its
(object, state) clauses, so the loss is **multi-positive** (:func:`.losses.multi_positive_contrastive_loss`):
image j is a positive of caption i iff every clause of i is true of j ("the light is on" is true of half the
scenes). Captions mix single-object state sentences (the zero-shot prompts' form, ``p_single``) with 1-3-clause
scene captions, and each batch adds the counterfactual of every caption (one clause's state flipped), so "the X
is open" always meets "the X is closed". A share of each batch can be object-centred crops (:mod:`.crops`).
Build v3 augments every view (:mod:`.augment`) and shows each drawn scene ``views`` times, differently augmented,
adding ``consistency`` x the cosine distance between a scene's views (:func:`.losses.view_consistency_loss`)
and ``distill`` x the cosine distance between each augmented view's feature and a frozen teacher's feature of the
same view unaugmented (:func:`.losses.feature_distillation_loss`; the teacher is built by the caller); where the
scenes' surfaces were recoloured (``SceneSet.rgb_plain``, build v5) the teacher sees the view as it was before.
Batch ``s`` is drawn from ``default_rng([seed, 1, s])``; the loop is :func:`.loop.train_stage`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from rclip_policy.encoders.base import FrozenEncoder
from rclip_policy.encoders.augment import AugmentConfig, augment_encoder_inputs, draw_params
from rclip_policy.pretrain.captions import caption_positives, counterfactual, scene_caption, unique_captions
from rclip_policy.pretrain.crops import crop_positives, sample_object_crops
from rclip_policy.pretrain.datasets import SceneSet
from rclip_policy.pretrain.losses import (
    feature_distillation_loss,
    multi_positive_contrastive_loss,
    view_consistency_loss,
)
from rclip_policy.pretrain.loop import train_stage
from rclip_policy.pretrain.towers import TextCache, encode_captions, frozen_teacher, preprocess_all, teacher_pixels

__all__ = ["ClipStageConfig", "train_clip_stage"]


@dataclass
class ClipStageConfig:
    """Stage-1 (contrastive CLIP pretraining) settings.

    Attributes:
        steps: optimisation steps; batch_size: images per step.
        lr / weight_decay / warmup: AdamW with linear warm-up then cosine decay to 10%.
        p_single: share of single-object state captions (the zero-shot prompt form) among the captions.
        counterfactuals: add every caption's one-clause-flipped twin to the batch's captions.
        object_weights: how often captions name each object (``OBJECTS`` order, any positive scale); None =
            uniform (the shipped build). ``experiments/stage1_continue`` measures what weighting the small
            objects does.
        crop_share: share of each batch replaced by object-centred crops (``sample_object_crops``), each
            captioned with its object's state sentence; 0 = none (same random stream as without the option).
        crop_weights: how often the crops show each object (``OBJECTS`` order); None = uniform.
        crop_min_side: smallest crop window in render pixels (``object_crop``'s ``min_side``).
        logit_scale_max: clamp of exp(logit_scale) (CLIP: 100).
        augment: ranges of the per-view augmentation (:class:`.augment.AugmentConfig`; all 0 = none, as in v2).
        views: differently augmented views of each drawn scene in a batch (1 = each scene once, as in v2); the
            batch keeps ``batch_size`` images, so ``views`` 2 draws half as many scenes.
        consistency: weight of the view-consistency term (needs ``views`` >= 2; 0 = none).
        train_text: train the text tower and the logit scale too (CLIP); False keeps them frozen (their features
            cached by string) and tunes the image tower only against them, as a continuation of a build whose text
            tower already tells every state apart (build v3: from v2, where tuning both towers merged "the cabinet
            is open" and "... closed" again within 100 steps).
        distill: weight of the distillation term (needs a ``teacher``; 0 = none): each augmented view's image feature
            is pulled towards the teacher's feature of the same view unaugmented, so a moved or re-lit frame gets
            the canonical frame's feature and the teacher's state detail is kept.
        teacher: weights of the frozen teacher (a ``build_encoder`` spec of a CLIP-kind encoder, e.g.
            ``shipped:clip-mini@v2``, the start weights of build v3); None = no teacher.
        init: weights the stage starts from (a ``build_encoder`` weight spec, e.g. ``shipped:clip-mini@v2``: a
            continuation of that build, or ``random:RCLIP-Mini-RN``: another backbone from random initialisation);
            None = random initialisation (``random:RCLIP-Mini``, as in v2).
        text_init: weights whose text tower and logit scale replace ``init``'s before training (a CLIP-kind
            ``build_encoder`` spec with the same text config; build v5: v2's, kept frozen with ``train_text``
            False, so a new image tower learns against a text tower that already tells every state apart);
            None = ``init``'s own.
        seed: batch sampling and caption seed (the model's init seed is the build's).
        ckpt_every / log_every: training-state / history period in steps.
    """

    steps: int = 1500
    batch_size: int = 128
    lr: float = 5e-4
    weight_decay: float = 0.1
    warmup: int = 100
    p_single: float = 0.5
    counterfactuals: bool = True
    object_weights: tuple[float, ...] | None = None
    crop_share: float = 0.0
    crop_weights: tuple[float, ...] | None = None
    crop_min_side: int = 32
    logit_scale_max: float = 100.0
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    views: int = 1
    consistency: float = 0.0
    distill: float = 0.0
    teacher: str | None = None
    train_text: bool = True
    init: str | None = None
    text_init: str | None = None
    seed: int = 0
    ckpt_every: int = 100
    log_every: int = 10


def _param_groups_wd(named: Sequence[tuple[str, torch.nn.Parameter]], lr: float, wd: float) -> list[dict[str, Any]]:
    """open_clip's split: no weight decay on gains, biases, embeddings' 1-d params and the logit scale."""
    decay, no_decay = [], []
    for n, p in named:
        (no_decay if p.ndim < 2 or "ln" in n or "bias" in n or "logit_scale" in n else decay).append(p)
    return [{"params": decay, "lr": lr, "weight_decay": wd}, {"params": no_decay, "lr": lr, "weight_decay": 0.0}]


def train_clip_stage(
    encoder: FrozenEncoder, scenes: SceneSet, cfg: ClipStageConfig, *, state_path: Path | None = None,
    progress: bool = True, tag: dict[str, Any] | None = None, restart: bool = False,
    teacher: FrozenEncoder | None = None,
) -> dict[str, Any]:
    """Train ``encoder.model`` (both towers) in place on ``scenes``; returns metrics (steps, seconds, history).

    ``state_path``: the resumable training state (a state saved with another ``cfg`` or ``tag`` is refused unless
    ``restart``); ``tag``: what else the result depends on (the build's data and backbone); ``teacher``: the
    frozen encoder of ``cfg.teacher`` (needed when ``cfg.distill`` > 0; same preprocessing as ``encoder``)."""
    model = encoder.model
    device = encoder.device
    pixels = preprocess_all(encoder, scenes.rgb)
    # the teacher's view of a scene whose surfaces were recoloured: the same view unrecoloured (build v5)
    plain = teacher_pixels(encoder, scenes, pixels, cfg.distill)
    states = scenes.states
    n = len(scenes)
    bsz = min(cfg.batch_size, n)
    model.train().requires_grad_(True)
    if not cfg.train_text:  # only the image tower learns; the frozen text tower's features are cached by string
        model.requires_grad_(False)
        model.visual.requires_grad_(True)
    text = TextCache(encoder) if not cfg.train_text else None
    trained = [(k, p) for k, p in model.named_parameters() if p.requires_grad]
    opt = torch.optim.AdamW(_param_groups_wd(trained, cfg.lr, cfg.weight_decay),
                            betas=(0.9, 0.98), eps=1e-6)
    max_log = math.log(cfg.logit_scale_max)

    n_crop = int(round(bsz * cfg.crop_share))
    n_scene = (bsz - n_crop) // cfg.views
    if cfg.consistency and cfg.views < 2:
        raise ValueError("ClipStageConfig.consistency needs views >= 2")
    teacher = frozen_teacher(teacher, cfg.distill, "ClipStageConfig")

    def step_fn(step: int) -> dict[str, float]:
        rng = np.random.default_rng([cfg.seed, 1, step])
        idx = np.repeat(np.sort(rng.choice(n, n_scene, replace=False)), cfg.views)  # a scene's views side by side
        caps = [scene_caption(states[i], rng, cfg.p_single, object_weights=cfg.object_weights) for i in idx]
        views, objs, crop_states, crop_caps = sample_object_crops(scenes, n_crop, rng, encoder.image_size,
                                                                  cfg.crop_weights, cfg.crop_min_side)
        caps += crop_caps
        if cfg.counterfactuals:
            caps += [c for c in (counterfactual(c, rng) for c in caps) if c is not None]
        caps = unique_captions(caps)
        pos = caption_positives(caps, states[idx], np.full(len(idx), -1))
        img_in = pixels[idx].to(device, torch.float32)
        if n_crop:
            pos = np.concatenate([pos, crop_positives(caps, objs, crop_states)])
            img_in = torch.cat([img_in, encoder.preprocess_rgb(np.stack(views)).float()])
        target = None
        if cfg.distill:  # the teacher sees the views unaugmented (and, where recoloured, with the surfaces as they were)
            t_in = img_in if plain is pixels else torch.cat([plain[idx].to(device, torch.float32), img_in[len(idx):]])
            with torch.no_grad():
                target = teacher.model.encode_image(t_in)
        if cfg.augment.active:  # drawn after the batch, so the batch is that of the same config without augmentation
            img_in, _ = augment_encoder_inputs(encoder, img_in, draw_params(rng, len(img_in), cfg.augment))
        pos = torch.from_numpy(pos).to(device)
        img = model.encode_image(img_in)
        txt = encode_captions(encoder, [c.text for c in caps]) if text is None else text([c.text for c in caps])
        loss = multi_positive_contrastive_loss(img, txt, pos, model.logit_scale.exp())
        consistency = view_consistency_loss(img[:len(idx)], cfg.views) if cfg.consistency else torch.zeros(())
        distill = feature_distillation_loss(img, target) if target is not None else torch.zeros(())
        loss = loss + cfg.consistency * consistency + cfg.distill * distill
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_([p for _, p in trained], 1.0)
        opt.step()
        with torch.no_grad():
            model.logit_scale.clamp_(0, max_log)
        return {"loss": loss.item(), "logit_scale": model.logit_scale.exp().item(), "captions": float(len(caps)),
                "consistency": consistency.item(), "distill": distill.item()}

    return train_stage("clip", encoder, opt, step_fn, cfg, state_path=state_path, progress=progress, tag=tag,
                       restart=restart)

