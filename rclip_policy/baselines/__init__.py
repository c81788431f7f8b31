"""Baselines on frozen encoder features: the LIV objective, LIV heads and reward, language-conditioned BC.

Submodules: ``liv`` (pure loss functions), ``heads`` (trainable heads over frozen features), ``reward`` (LIV
reward, gymnasium wrapper, reward-quality check), ``bc`` (behaviour cloning).
"""

from rclip_policy.baselines.bc import BCConfig, BCDataset, BCPolicy, BCResult, load_policy, save_policy, train_bc
from rclip_policy.baselines.heads import LIVHead, LIVHeadConfig, load_head, save_head, train_liv_head
from rclip_policy.baselines.liv import LIVLossConfig, clip_loss, liv_loss, liv_similarity, vip_loss
from rclip_policy.baselines.reward import (
    LIVReward,
    liv_reward,
    plot_similarity_curves,
    reward_quality,
    similarity_curves,
)

__all__ = [
    "BCConfig", "BCDataset", "BCPolicy", "BCResult", "train_bc", "save_policy", "load_policy",
    "LIVHead", "LIVHeadConfig", "train_liv_head", "save_head", "load_head",
    "LIVLossConfig", "liv_similarity", "vip_loss", "clip_loss", "liv_loss",
    "LIVReward", "liv_reward", "similarity_curves", "reward_quality", "plot_similarity_curves",
]
