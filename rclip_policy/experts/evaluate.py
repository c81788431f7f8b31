"""Score a scripted expert on seeded, reset-randomised episodes (state only, no rendering)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.experts.scripted import make_expert

__all__ = ["ExpertScore", "score_expert"]


@dataclass(frozen=True)
class ExpertScore:
    """Success count and steps-to-success of an expert on ``episodes`` seeds."""

    task: str
    noise: float
    successes: int
    episodes: int
    steps: tuple[int, ...]

    @property
    def rate(self) -> float:
        return self.successes / self.episodes

    @property
    def mean_steps(self) -> float:
        return float(np.mean(self.steps))


def score_expert(task: str, episodes: int = 50, noise: float = 0.1, first_seed: int = 0) -> ExpertScore:
    """Run the expert on seeds ``first_seed .. first_seed + episodes - 1`` and count successes."""
    env = KitchenPixelEnv(task, image_size=16, render_observations=False)
    wins, steps = 0, []
    try:
        for seed in range(first_seed, first_seed + episodes):
            env.reset(seed=seed)
            expert = make_expert(env, noise=noise, seed=seed)
            for t in range(env.horizon):
                _, _, terminated, truncated, info = env.step(expert.act())
                if terminated or truncated:
                    break
            wins += int(info["success"])
            steps.append(t + 1)
    finally:
        env.close()
    return ExpertScore(task, noise, wins, episodes, tuple(steps))
