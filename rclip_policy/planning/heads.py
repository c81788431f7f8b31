"""The "LIV fine-tuned" rows: the LIV head trained on the task's demonstrations, as ``rclip-bench kitchen`` does.

Same demos (``pipeline.session.demo_config``: demos, noise, image size, camera, mount shift; collected or found
under ``data_dir``), same cached features (``rollouts.feature_cache``), same trainer and settings
(``baselines.heads.train_liv_head`` with the pipeline's default ``mlp`` head, ``liv_steps`` steps, the run's
seed). Only the LIV head is trained: planning needs no policy.
"""

from __future__ import annotations

from typing import Any

import torch

from rclip_policy.baselines.heads import LIVHead, LIVHeadConfig, train_liv_head
from rclip_policy.data.demos import collect_demos
from rclip_policy.rollouts.feature_cache import cached_dataset_features
from rclip_policy.pipeline.session import demo_config

__all__ = ["HEAD_KIND", "head_config", "train_task_head"]

HEAD_KIND = "mlp"  # KitchenRunConfig.head's default: the head behind the benchmark's "LIV" rows


def head_config(liv_steps: int, seed: int) -> LIVHeadConfig:
    """The head's training settings (part of the run id)."""
    return LIVHeadConfig(kind=HEAD_KIND, steps=liv_steps, seed=seed)


def train_task_head(encoder: Any, cfg: Any, task: str, seed: int, progress: bool = False) -> LIVHead:
    """The task's LIV head on ``encoder``'s features of its demos (collected first when missing)."""
    ds_dir = collect_demos(demo_config(cfg, task), cfg.data_dir, progress=progress)
    feats = cached_dataset_features(encoder, ds_dir, cfg.cache_dir, progress=progress).features
    head, _ = train_liv_head([f.image for f in feats], [f.text for f in feats], head_config(cfg.liv_steps, seed),
                             torch.device(cfg.device), text_terms=True, progress=progress)
    return head
