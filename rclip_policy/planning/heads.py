"""The "LIV fine-tuned" rows: the LIV head trained on the task's demonstrations, as ``rclip-bench kitchen`` does.

Same demos (``pipeline.specs.DemoSpec``: demos, noise, image size, camera, mount shift; collected or found
under the folders' ``data_dir``), same cached features (``rollouts.feature_cache``), same trainer and settings
(``baselines.heads.train_liv_head`` with the pipeline's default ``mlp`` head, ``liv_steps`` steps, the run's
seed). Only the LIV head is trained: planning needs no policy.
"""

from __future__ import annotations

from typing import Any

import torch

from rclip_policy.baselines.heads import LIVHead, LIVHeadConfig, train_liv_head
from rclip_policy.data.demos import collect_demos
from rclip_policy.rollouts.feature_cache import cached_dataset_features
from rclip_policy.pipeline.specs import DemoSpec, Folders

__all__ = ["HEAD_KIND", "head_config", "train_task_head"]

HEAD_KIND = "mlp"  # KitchenRunConfig.head's default: the head behind the benchmark's "LIV" rows


def head_config(liv_steps: int, seed: int) -> LIVHeadConfig:
    """The head's training settings (part of the run id)."""
    return LIVHeadConfig(kind=HEAD_KIND, steps=liv_steps, seed=seed)


def train_task_head(encoder: Any, task: str, seed: int, *, demos: DemoSpec, folders: Folders, liv_steps: int,
                    device: str = "cpu", progress: bool = False) -> LIVHead:
    """The task's LIV head (``liv_steps`` steps, seeded by ``seed``, on ``device``) on ``encoder``'s features of
    its ``demos`` (collected under ``folders.data_dir`` first when missing; features cached under
    ``folders.cache_dir``)."""
    ds_dir = collect_demos(demos.config(task), folders.data_dir, progress=progress)
    feats = cached_dataset_features(encoder, ds_dir, folders.cache_dir, progress=progress).features
    head, _ = train_liv_head([f.image for f in feats], [f.text for f in feats], head_config(liv_steps, seed),
                             torch.device(device), text_terms=True, progress=progress)
    return head
