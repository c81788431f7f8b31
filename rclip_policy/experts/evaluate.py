"""Score a scripted expert on seeded, reset-randomised episodes (state only, no rendering)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization
from rclip_policy.envs.tasks import DEFAULT_MOUNT_SHIFT
from rclip_policy.experts.scripted import make_expert
from rclip_policy.experts.versions import DEFAULT_EXPERT

__all__ = ["ExpertScore", "score_expert"]


@dataclass(frozen=True)
class ExpertScore:
    """Success count, steps-to-success and the failed seeds of an expert on ``episodes`` seeds."""

    task: str
    noise: float
    successes: int
    episodes: int
    steps: tuple[int, ...]
    failed: tuple[int, ...] = ()

    @property
    def rate(self) -> float:
        return self.successes / self.episodes

    @property
    def mean_steps(self) -> float:
        return float(np.mean(self.steps))


def score_expert(task: str, episodes: int = 50, noise: float = 0.1, first_seed: int = 0,
                 mount_shift: float = DEFAULT_MOUNT_SHIFT, version: str = DEFAULT_EXPERT,
                 seeds: Sequence[int] | None = None) -> ExpertScore:
    """Run the expert (``version``) on seeds ``first_seed .. first_seed + episodes - 1`` (or on ``seeds``) with
    the reset's mount shift +-``mount_shift`` m and count successes."""
    seeds = list(range(first_seed, first_seed + episodes)) if seeds is None else list(seeds)
    env = KitchenPixelEnv(task, image_size=16, render_observations=False,
                          randomization=ResetRandomization.with_mount_shift(mount_shift))
    wins, steps, failed = 0, [], []
    try:
        for seed in seeds:
            env.reset(seed=seed)
            expert = make_expert(env, noise=noise, seed=seed, version=version)
            for t in range(env.horizon):
                _, _, terminated, truncated, info = env.step(expert.act())
                if terminated or truncated:
                    break
            wins += int(info["success"])
            steps.append(t + 1)
            if not info["success"]:
                failed.append(seed)
    finally:
        env.close()
    return ExpertScore(task, noise, wins, len(seeds), tuple(steps), tuple(failed))
