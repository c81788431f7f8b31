"""The per-stage settings of the shipped build (:data:`FULL_STAGE_CONFIGS`) and of the smoke build (tests, CI).

Step counts are chosen from step times measured on the 2 shared CPU cores (results/encoders.md): stage 1
~0.85-1.3 s/step at batch 128, stage 2 ~0.6-1.2 s/step, stage 3 ~0.16-0.35 s/step (12 pairs, per adapter) ->
50-85 min of training (50 min on a quiet machine) after ~14 min of rendering.
"""

from __future__ import annotations

from typing import Any

from rclip_policy.pretrain.stage1_clip import ClipStageConfig
from rclip_policy.pretrain.stage2_alpha import AlphaStageConfig
from rclip_policy.pretrain.stage3_robotic import RoboticStageConfig

__all__ = ["FULL_STAGE_CONFIGS", "SMOKE_STAGE_CONFIGS"]

FULL_STAGE_CONFIGS: dict[str, Any] = {
    # A quarter of each batch is tight crops around one object, mostly the light switch and the stove knob (6x as
    # often as each other object): without them those two states were never learnt (results/encoders.md, Gate 1).
    # 2500 steps: at 1500 the stove knob was still being learnt (88.2% zero-shot, +3 pp per 100 steps).
    "clip": ClipStageConfig(steps=2500, batch_size=128, lr=5e-4, warmup=100, crop_share=0.25,
                            crop_weights=(1.0, 1.0, 1.0, 1.0, 6.0, 6.0, 1.0), crop_min_side=16),
    "alpha": AlphaStageConfig(steps=600, batch_size=128, lr=5e-4, rest_scale=0.1, warmup=50),
    "robotic": RoboticStageConfig(steps=1500, lr=3e-4),
}
SMOKE_STAGE_CONFIGS: dict[str, Any] = {
    "clip": ClipStageConfig(steps=3, batch_size=12, warmup=1, ckpt_every=2, log_every=1),
    "alpha": AlphaStageConfig(steps=3, batch_size=12, warmup=1, ckpt_every=2, log_every=1),
    "robotic": RoboticStageConfig(steps=3, ckpt_every=2, log_every=1),
}
