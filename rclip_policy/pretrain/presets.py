"""The per-stage settings of each build recipe (:data:`RECIPES`; :data:`FULL_STAGE_CONFIGS` is the shipped one,
v3, which continues v2 and needs v2's files; v2 rebuilds the build of the tables made before 2026-12-21) and of
the smoke build (tests, CI).

Step counts are chosen from step times measured on the 2 CPU cores (results/encoders.md): stage 1 ~0.85-1.3 s/step
at batch 128, stage 2 ~0.6-1.2 s/step, stage 3 ~0.16-0.35 s/step (12 pairs, per adapter).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from rclip_policy.encoders.augment import AugmentConfig
from rclip_policy.pretrain.stage1_clip import ClipStageConfig
from rclip_policy.pretrain.stage2_alpha import AlphaStageConfig
from rclip_policy.pretrain.stage3_robotic import RoboticStageConfig

__all__ = ["V3_AUGMENT", "RECIPES", "RECIPE_TEXTURE", "FULL_STAGE_CONFIGS", "SMOKE_STAGE_CONFIGS"]

V2_STAGE_CONFIGS: dict[str, Any] = {
    # A quarter of each batch is tight crops around one object, mostly the light switch and the stove knob (6x as
    # often as each other object): without them those two states were never learnt (results/encoders.md, Gate 1).
    # 2500 steps: at 1500 the stove knob was still being learnt (88.2% zero-shot, +3 pp per 100 steps).
    "clip": ClipStageConfig(steps=2500, batch_size=128, lr=5e-4, warmup=100, crop_share=0.25,
                            crop_weights=(1.0, 1.0, 1.0, 1.0, 6.0, 6.0, 1.0), crop_min_side=16),
    "alpha": AlphaStageConfig(steps=600, batch_size=128, lr=5e-4, rest_scale=0.1, warmup=50),
    "robotic": RoboticStageConfig(steps=1500, lr=3e-4),
}

# Build v3's view augmentation (issue 29): moves of up to 4 px of the 128 px render (a camera move of ~1 cm gives
# ~3 px), 3% zoom, 1.5 degrees of roll, +-30% brightness, +-20% contrast and saturation, +-8% colour casts, and a
# light blur on a fifth of the views; half of the views are left canonical (p 0.5), where the distillation term
# holds the teacher's features. pretrain.shift_ranges documents it and checks it against its limits.
V3_AUGMENT = AugmentConfig(shift=4 / 128, scale=0.03, rotate_deg=1.5, brightness=0.3, contrast=0.2, saturation=0.2,
                           channel_gain=0.08, blur_p=0.2, blur_sigma=1.0, p=0.5)

V3_STAGE_CONFIGS: dict[str, Any] = {
    # Stage 1 continues build v2's CLIP-mini (init): its image tower only, against v2's frozen text tower, for 600
    # steps at 1e-4, every view augmented, and each augmented view's feature tied to v2's feature of the same view
    # unaugmented (distill 5, v2 the frozen teacher): the canonical features, which hold the state detail, stay
    # v2's while moved and re-lit views are mapped onto them. Three recipes that failed Gate 1 on the way
    # (results/encoders.md, "Build v3"): from scratch with this augmentation the light switch and stove knob were
    # still at chance at step 2000 of 3000; continuing v2 with both towers trained (lr 2e-4, consistency 2) merged
    # the cabinet's and the stove's state captions within 100 steps; the image tower alone with two views and a
    # consistency term but no teacher lost the stove knob in its first 100 steps (93.5 -> 52%, 73% at the end).
    "clip": replace(V2_STAGE_CONFIGS["clip"], steps=600, lr=1e-4, warmup=50, init="shipped:clip-mini@v2",
                    train_text=False, augment=V3_AUGMENT, distill=5.0, teacher="shipped:clip-mini@v2"),
    # Stage 2 as v2's on the new CLIP-mini, augmented, with v2's Alpha-CLIP-mini as the teacher.
    "alpha": replace(V2_STAGE_CONFIGS["alpha"], augment=V3_AUGMENT, distill=5.0, teacher="shipped:alpha-mini@v2"),
    "robotic": replace(V2_STAGE_CONFIGS["robotic"], augment=V3_AUGMENT),
}

# Build v4 (shipped since 2026-12-21): v3's stages 1-2 unchanged; the adapter's text of an augmented pair pulled to the
# clean pair's (consistency 0.2). v3's adapter, trained with the same augmentation but no such term, moves its text
# features 0.41 of an episode's span under a 3 mm camera move (v2's: 0.26); at consistency 0.2 it moves 0.13 with
# the span kept (0.33 vs 0.35) and Gate 3 unchanged (48.3 vs 47.0%); at 5 the text stopped following the episode
# (span 0.03: a constant adapter). experiments/robotic-text-drift/README.md.
V4_STAGE_CONFIGS: dict[str, Any] = {**V3_STAGE_CONFIGS,
                                    "robotic": replace(V3_STAGE_CONFIGS["robotic"], consistency=0.2)}

# Build v5 (issue 29): a convolutional image tower (RCLIP-Mini-RN, open_clip's ModifiedResNet) from random
# initialisation, trained by v3's stage-1 recipe against v2's frozen text tower and distilled from v2's CLIP-mini
# (experiments/conv-tower: with the same recipe it moved 2.5x less than the ViT under camera=0.003, 5x less under
# a 2-pixel roll, but read texture twice as much); the training renders' surfaces recoloured (RECIPE_TEXTURE: the
# texture shift's change at U(0, 0.3)), the teachers seeing the unrecoloured views. Stages 2-3 as v4's.
V5_STAGE_CONFIGS: dict[str, Any] = {
    "clip": replace(V3_STAGE_CONFIGS["clip"], steps=1500, batch_size=64, lr=5e-4, warmup=50,
                    init="random:RCLIP-Mini-RN", text_init="shipped:clip-mini@v2"),
    "alpha": V4_STAGE_CONFIGS["alpha"],
    "robotic": V4_STAGE_CONFIGS["robotic"],
}

RECIPES: dict[str, dict[str, Any]] = {"v2": V2_STAGE_CONFIGS, "v3": V3_STAGE_CONFIGS,
                                      "v4": V4_STAGE_CONFIGS, "v5": V5_STAGE_CONFIGS}  # = config.RECIPE_NAMES
# The training renders' surface recolouring per recipe (BuildConfig.texture's default; absent: 0).
RECIPE_TEXTURE: dict[str, float] = {"v5": 0.3}
FULL_STAGE_CONFIGS = RECIPES["v4"]  # the shipped build's (since 2026-12-21; results/encoders.md)

SMOKE_STAGE_CONFIGS: dict[str, Any] = {  # v3's code paths (augmentation, two views) for a few steps
    "clip": ClipStageConfig(steps=3, batch_size=12, warmup=1, ckpt_every=2, log_every=1, augment=V3_AUGMENT,
                            views=2, consistency=1.0),
    "alpha": AlphaStageConfig(steps=3, batch_size=12, warmup=1, ckpt_every=2, log_every=1, augment=V3_AUGMENT,
                              views=2, consistency=1.0),
    "robotic": RoboticStageConfig(steps=3, ckpt_every=2, log_every=1, augment=V3_AUGMENT),
}
