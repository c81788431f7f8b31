"""MPPI (model-predictive path integral control) as in A. Rajeswaran's ``trajopt``, over any ``score`` callable.

Per executed step: sample ``samples`` perturbations of the mean action sequence (Gaussian, then filtered in time
so they are smooth), clip to the action box, score every sequence with ``score((K, H, A)) -> (K,)`` returns,
and replace the mean by the reward-weighted average ``sum_k w_k a_k`` with ``w_k ~ exp(kappa (R_k - max R))``;
repeat for ``iterations``; execute the first action, then shift the mean by one step (receding horizon), filling
its last slot from a prior sequence (the warm start, then zeros).

Pure numpy and seeded (``np.random.Generator``): no simulator here, so it is tested on a toy problem.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = ["MPPIParams", "perturb", "mppi_weights", "MPPI"]

Score = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class MPPIParams:
    """The planner's knobs (``PlanConfig`` documents them and holds the defaults; ``PlanConfig.specs()`` converts)."""

    samples: int
    horizon: int
    iterations: int
    temperature: float
    noise_std: float
    smoothing: tuple[float, float, float]
    low: float = -1.0
    high: float = 1.0

    # What planning run ids hash (``common.hashing.identity_fields``); later fields only when set away from
    # their default.
    IDENTITY: ClassVar[tuple[str, ...]] = ("samples", "horizon", "iterations", "temperature", "noise_std",
                                           "smoothing", "low", "high")


def perturb(mean: np.ndarray, n: int, rng: np.random.Generator, noise_std: float,
            smoothing: tuple[float, float, float]) -> np.ndarray:
    """``n`` smooth Gaussian perturbations of ``mean`` (H, A) -> (n, H, A), trajopt's filter applied in time."""
    b0, b1, b2 = smoothing
    eps = rng.normal(0.0, 1.0, size=(n, *mean.shape)) * noise_std
    for t in range(2, mean.shape[0]):  # trajopt filters from the third step on
        eps[:, t] = b0 * eps[:, t] + b1 * eps[:, t - 1] + b2 * eps[:, t - 2]
    return mean[None] + eps


def mppi_weights(returns: np.ndarray, temperature: float) -> np.ndarray:
    """Normalised weights ``exp(kappa (R - max R))`` (the max subtracted for stability; NaN returns weigh 0)."""
    r = np.asarray(returns, dtype=np.float64)
    if not np.isfinite(r).any():
        return np.full(len(r), 1.0 / len(r))
    w = np.where(np.isfinite(r), np.exp(temperature * (np.nan_to_num(r, nan=-np.inf) - np.nanmax(r))), 0.0)
    return w / w.sum()


class MPPI:
    """Receding-horizon MPPI over a mean action sequence.

    Args:
        params: the budget and the sampling settings.
        prior: (T, A) the sequence the mean is initialised from and refilled from as it shifts (the warm start
            padded with zeros); rows past its end are zeros.
        rng: the sampling generator (seed it for reproducible plans).
    """

    def __init__(self, params: MPPIParams, prior: np.ndarray, rng: np.random.Generator) -> None:
        self.p, self.rng = params, rng
        self.prior = np.asarray(prior, dtype=np.float64)
        self.t = 0  # executed steps so far
        self.mean = np.stack([self._prior_row(i) for i in range(params.horizon)])
        self.last_returns: np.ndarray | None = None

    def _prior_row(self, i: int) -> np.ndarray:
        return self.prior[i].copy() if i < len(self.prior) else np.zeros(self.prior.shape[1])

    def optimise(self, score: Score) -> np.ndarray:
        """Run the iterations from the current mean; returns the updated mean (H, A)."""
        p = self.p
        for _ in range(p.iterations):
            seqs = np.clip(perturb(self.mean, p.samples, self.rng, p.noise_std, p.smoothing), p.low, p.high)
            returns = np.asarray(score(seqs), dtype=np.float64)
            if returns.shape != (p.samples,):
                raise ValueError(f"score returned shape {returns.shape}, expected ({p.samples},)")
            self.mean = np.tensordot(mppi_weights(returns, p.temperature), seqs, axes=1)
            self.last_returns = returns
        return self.mean

    def act(self, score: Score) -> np.ndarray:
        """Optimise, then return the first action of the mean (A,) and shift the mean by one step."""
        action = self.optimise(score)[0].copy()
        self.advance()
        return action

    def advance(self) -> None:
        """Receding horizon: drop the executed first action, append the prior's next row."""
        self.t += 1
        self.mean = np.concatenate([self.mean[1:], self._prior_row(self.t + self.p.horizon - 1)[None]])
