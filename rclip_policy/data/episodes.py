"""Typed demonstration episodes: the one in-memory form the rest of the code consumes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Episode"]


@dataclass
class Episode:
    """One demonstration (or evaluation rollout) of a kitchen task.

    Observations hold T+1 entries (the reset observation plus one per step), actions and per-step arrays T.

    Attributes:
        task: task slug (see ``rclip_policy.envs.tasks``).
        instruction: the language instruction.
        seed: the reset seed that produced the episode.
        rgb: (T+1, H, W, 3) uint8 frames.
        mask: (T+1, H, W) uint8 binary mask (0/1) of the task's object.
        proprio: (T+1, 9) float32 robot joint positions (7 arm + 2 fingers).
        actions: (T, 9) float32 normalised joint-velocity actions in [-1, 1].
        rewards: (T,) float32 env rewards (1.0 on success steps).
        success: (T,) bool, the task's success criterion after each step.
    """

    task: str
    instruction: str
    seed: int
    rgb: np.ndarray
    mask: np.ndarray
    proprio: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    success: np.ndarray

    def __post_init__(self) -> None:
        t = len(self.actions)
        for name in ("rgb", "mask", "proprio"):
            if len(getattr(self, name)) != t + 1:
                raise ValueError(f"Episode.{name} has {len(getattr(self, name))} entries, expected {t + 1}")
        for name in ("rewards", "success"):
            if len(getattr(self, name)) != t:
                raise ValueError(f"Episode.{name} has {len(getattr(self, name))} entries, expected {t}")

    @property
    def length(self) -> int:
        """Number of steps T."""
        return len(self.actions)

    @property
    def succeeded(self) -> bool:
        return bool(np.any(self.success))
