"""Language-conditioned behaviour cloning on frozen features (the LIV / R3M FrankaKitchen protocol).

Input per step: ``[image features (after the LIV head), instruction features, proprioception (9)]``; an MLP
(256, 256) with ReLU regresses the 9-d action with MSE (Adam lr 1e-3, batch 32), as in LIV's Table 5 and R3M.

Normalisation: R3M puts a BatchNorm layer on the input. We instead store the training set's per-dimension
mean and std as buffers and standardise with them: what BatchNorm's eval-time path converges to (up to its
affine part, which the first linear layer can absorb), without train/eval discrepancies or batch-size
effects. Dimensions that are (near-)constant in the training set (std < ``min_std``, e.g. a finger joint the
demos never move) are only centred, so that tiny deviations at test time do not blow up. ``normalise="block"``
(``--bc-norm block``) gives the image block and the text block one scale each (the RMS of their dimensions'
stds) instead: per-dimension scaling magnifies the feature dimensions that barely move during the demos, which
are where a visual nuisance moves them (docs/augment.md, "Input normalisation").

One policy per task or one multi-task policy: only the dataset differs (``BCDataset.from_episodes`` over the
episodes of one or several tasks, ``BCDataset.concat``). The proprioception-only floor is the same code with
zero-width image and text features (``BCDataset.proprio_only``).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import ClassVar
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from rclip_policy.baselines._io import load_module, save_module
from torch import nn

__all__ = ["BCConfig", "BCDataset", "BCPolicy", "BCResult", "train_bc", "save_policy", "load_policy",
           "feature_noise", "input_scales", "NORMALISATIONS", "PROPRIO_DIM", "ACTION_DIM"]

PROPRIO_DIM = 9
ACTION_DIM = 9
NORMALISATIONS = ("dim", "block")  # BCConfig.normalise's values (``--bc-norm``)


@dataclass
class BCConfig:
    """Behaviour-cloning hyper-parameters (defaults: LIV Table 5 / R3M).

    Attributes:
        hidden: hidden layer widths of the MLP.
        lr: Adam learning rate.
        batch_size: samples per step, drawn uniformly with replacement.
        steps: optimiser steps (R3M: 20k).
        eval_every: call ``evaluate`` every this many steps (R3M: 1000); also at the last step.
        seed: seeds initialisation and batch sampling.
        min_std: input dims whose training std is below this are centred but not scaled.
        log_every: the loss curve records the batch loss every this many steps.
        input_noise: std of the Gaussian noise added to the encoder features (image and text) of every training
            batch, in units of each dimension's training-set std (0: none, the default of every table). Frames
            the policy never saw (a moved camera, another light) move the features; the noise teaches it that
            moves of that size carry no information (``--bc-noise``, docs/augment.md).
        normalise: ``"dim"`` (default, every table): each input dim standardised by its training std; ``"block"``:
            the image features and the instruction features get one scale each (the RMS of their dims' stds),
            proprioception keeps one per dim (``--bc-norm``).
    """

    hidden: tuple[int, ...] = (256, 256)
    lr: float = 1e-3
    batch_size: int = 32
    steps: int = 20_000
    eval_every: int = 1000
    seed: int = 0
    min_std: float = 1e-3
    log_every: int = 100
    input_noise: float = 0.0
    normalise: str = "dim"

    # What run ids hash (``common.hashing.identity_fields``): these fields always, the seed never (the run id holds
    # it), a field added later only when set away from its default.
    IDENTITY: ClassVar[tuple[str, ...]] = ("hidden", "lr", "batch_size", "steps", "eval_every", "min_std",
                                           "log_every")
    NOT_IDENTITY: ClassVar[tuple[str, ...]] = ("seed",)


def _rows(x: np.ndarray | None, n_obs: int, t: int, what: str) -> np.ndarray:
    """The T per-step rows of a (T+1, D) or (1, D) array (None -> zero width)."""
    if x is None:
        return np.zeros((t, 0), np.float32)
    x = np.asarray(x, np.float32)
    x = x.reshape(1, -1) if x.ndim == 1 else x
    if len(x) == 1:
        return np.repeat(x, t, axis=0)
    if len(x) != n_obs:
        raise ValueError(f"{what} has {len(x)} rows, expected {n_obs} (T+1) or 1")
    return x[:t]


@dataclass
class BCDataset:
    """Flat (state, action) pairs; row i is one step.

    Attributes:
        image: (N, Di) image features (Di = 0 for proprio-only).
        text: (N, Dt) instruction features (Dt = 0 for proprio-only).
        proprio: (N, 9) proprioception.
        actions: (N, 9) expert actions.
    """

    image: np.ndarray
    text: np.ndarray
    proprio: np.ndarray
    actions: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.actions)
        for name in ("image", "text", "proprio"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"BCDataset.{name} has {len(getattr(self, name))} rows, expected {n}")

    @classmethod
    def from_episodes(cls, episodes: Sequence[tuple[np.ndarray | None, np.ndarray | None, np.ndarray,
                                                    np.ndarray]]) -> BCDataset:
        """Build from per-episode ``(obs_feats (T+1, Di), text_feats (T+1 or 1, Dt), proprio (T+1, 9),
        actions (T, 9))``; observation t is paired with action t, the last observation is dropped.
        ``obs_feats`` / ``text_feats`` may be None (zero width)."""
        parts: list[tuple[np.ndarray, ...]] = []
        for obs, txt, prop, act in episodes:
            act = np.asarray(act, np.float32)
            t, n_obs = len(act), len(prop)
            if n_obs != t + 1:
                raise ValueError(f"proprio has {n_obs} rows for {t} actions, expected {t + 1}")
            parts.append((_rows(obs, n_obs, t, "obs_feats"), _rows(txt, n_obs, t, "text_feats"),
                          np.asarray(prop, np.float32)[:t], act))
        if not parts:
            raise ValueError("no episodes")
        return cls(*(np.concatenate(col) for col in zip(*parts)))

    @classmethod
    def concat(cls, datasets: Sequence[BCDataset]) -> BCDataset:
        """Stack datasets (e.g. per-task datasets into one multi-task dataset)."""
        return cls(*(np.concatenate([getattr(d, k) for d in datasets]) for k in ("image", "text", "proprio",
                                                                                 "actions")))

    def proprio_only(self) -> BCDataset:
        """The same steps with zero-width image and text features (the floor baseline)."""
        n = len(self)
        return BCDataset(np.zeros((n, 0), np.float32), np.zeros((n, 0), np.float32), self.proprio, self.actions)

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def dims(self) -> tuple[int, int, int]:
        """(image dim, text dim, proprio dim)."""
        return self.image.shape[1], self.text.shape[1], self.proprio.shape[1]

    def inputs(self) -> np.ndarray:
        """(N, Di + Dt + 9) policy inputs, in the order ``BCPolicy`` expects."""
        return np.concatenate([self.image, self.text, self.proprio], axis=1).astype(np.float32)


class BCPolicy(nn.Module):
    """Normalised-input MLP from ``[image, text, proprio]`` features to actions."""

    def __init__(self, image_dim: int, text_dim: int, proprio_dim: int = PROPRIO_DIM,
                 action_dim: int = ACTION_DIM, hidden: Sequence[int] = (256, 256)) -> None:
        super().__init__()
        self.image_dim, self.text_dim, self.proprio_dim = image_dim, text_dim, proprio_dim
        self.action_dim, self.hidden = action_dim, tuple(hidden)
        in_dim = self.in_dim
        self.register_buffer("in_mean", torch.zeros(in_dim))
        self.register_buffer("in_std", torch.ones(in_dim))
        layers: list[nn.Module] = []
        for width in self.hidden:
            layers += [nn.Linear(in_dim, width), nn.ReLU()]
            in_dim = width
        layers.append(nn.Linear(in_dim, action_dim))
        self.net = nn.Sequential(*layers)

    @property
    def in_dim(self) -> int:
        return self.image_dim + self.text_dim + self.proprio_dim

    def set_normalisation(self, inputs: np.ndarray, min_std: float = 1e-3, normalise: str = "dim") -> None:
        """Store the training inputs' per-dim mean and the scales of :func:`input_scales`."""
        blocks = ((0, self.image_dim), (self.image_dim, self.image_dim + self.text_dim))
        self.in_mean.copy_(torch.as_tensor(inputs.mean(axis=0), dtype=torch.float32))
        self.in_std.copy_(torch.as_tensor(input_scales(inputs, blocks, min_std, normalise), dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Raw (unclipped) actions for (B, in_dim) inputs; the training target of MSE."""
        return self.net((x - self.in_mean) / self.in_std)

    @torch.no_grad()
    def act(self, features: np.ndarray) -> np.ndarray:
        """Deterministic actions in [-1, 1] for (B, in_dim) features (or one (in_dim,) vector -> (9,))."""
        x = np.asarray(features, np.float32)
        single = x.ndim == 1
        x = torch.as_tensor(x.reshape(1, -1) if single else x, device=self.in_mean.device)
        out = self.forward(x).clamp(-1.0, 1.0).cpu().numpy()
        return out[0] if single else out

    def spec(self) -> dict:
        """Constructor arguments, to rebuild the policy before ``load_state_dict``."""
        return {"image_dim": self.image_dim, "text_dim": self.text_dim, "proprio_dim": self.proprio_dim,
                "action_dim": self.action_dim, "hidden": list(self.hidden)}


@dataclass
class BCResult:
    """The outcome of ``train_bc``.

    Attributes:
        policy: the policy with the FINAL weights, in eval mode.
        final_state: state dict at the last step.
        best_state: state dict at the best evaluation (= final when there was no evaluation).
        best_step: step of the best evaluation (first one on ties; the last step without evaluations).
        best_success: its success rate (NaN without evaluations).
        final_success: success rate at the last step (NaN without evaluations).
        eval_curve: (step, success rate) per evaluation.
        loss_curve: (step, batch MSE) every ``log_every`` steps.
    """

    policy: BCPolicy
    final_state: dict[str, torch.Tensor]
    best_state: dict[str, torch.Tensor]
    best_step: int
    best_success: float
    final_success: float
    eval_curve: list[tuple[int, float]] = field(default_factory=list)
    loss_curve: list[tuple[int, float]] = field(default_factory=list)

    def same_checkpoints(self) -> bool:
        """Whether the best and the final weights are equal (then one test of them stands for both)."""
        if self.best_state is self.final_state:
            return True
        return self.best_state.keys() == self.final_state.keys() and all(
            torch.equal(self.best_state[k], self.final_state[k]) for k in self.best_state)

    def load(self, which: str = "best") -> BCPolicy:
        """A fresh policy (eval mode) with the ``best`` or ``final`` weights."""
        if which not in ("best", "final"):
            raise ValueError(f"which must be 'best' or 'final', got {which!r}")
        policy = copy.deepcopy(self.policy)
        policy.load_state_dict(self.best_state if which == "best" else self.final_state)
        return policy.eval()


def input_scales(inputs: np.ndarray, blocks: Sequence[tuple[int, int]], min_std: float = 1e-3,
                 normalise: str = "dim") -> np.ndarray:
    """Per-dim divisors of the standardised input. ``dim``: each column's std; ``block``: every column of a
    ``(lo, hi)`` block of ``blocks`` gets the block's RMS std, sqrt(mean of its columns' variances), the others
    their own std. A scale below ``min_std`` (a constant column or block) becomes 1: centred only."""
    if normalise not in NORMALISATIONS:
        raise ValueError(f"unknown BC input normalisation {normalise!r}; use one of {', '.join(NORMALISATIONS)}")
    std = inputs.std(axis=0).astype(np.float64)
    if normalise == "block":
        for lo, hi in blocks:
            if hi > lo:
                std[lo:hi] = np.sqrt(np.mean(std[lo:hi] ** 2))
    return np.where(std < min_std, 1.0, std)


def feature_noise(batch: torch.Tensor, scale: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """``batch`` plus Gaussian noise of std ``scale`` (one value per input dim: ``input_noise`` x the training
    std on the feature dims, 0 on proprioception and on constant dims), drawn from ``generator``."""
    eps = torch.randn(batch.shape, generator=generator).to(batch.device)
    return batch + eps * scale


def _noise_scale(inputs: np.ndarray, n_features: int, sigma: float, device: torch.device) -> torch.Tensor:
    """Per-dim noise std: ``sigma`` x the training std of the encoder-feature dims; proprioception gets none."""
    scale = np.zeros(inputs.shape[1], np.float32)
    scale[:n_features] = sigma * inputs[:, :n_features].std(axis=0)
    return torch.as_tensor(scale, device=device)


def _state_copy(module: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def train_bc(dataset: BCDataset, cfg: BCConfig, device: torch.device | str,
             evaluate: Callable[[BCPolicy, int], float] | None = None, progress: bool = False) -> BCResult:
    """Train a BC policy, evaluating it every ``cfg.eval_every`` steps and at the last step.

    ``evaluate(policy, step)`` gets the live policy in eval mode and returns a success rate; training resumes
    afterwards. The result keeps both the best-evaluated and the final weights. Deterministic on CPU for a
    given seed (the caller's global torch RNG is left untouched). ``progress``: a bar over the steps with the loss.
    """
    device = torch.device(device)
    di, dt, dp = dataset.dims
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        policy = BCPolicy(di, dt, dp, dataset.actions.shape[1], cfg.hidden)
    inputs = dataset.inputs()
    policy.set_normalisation(inputs, cfg.min_std, cfg.normalise)
    policy.to(device)
    x = torch.as_tensor(inputs, device=device)
    y = torch.as_tensor(dataset.actions, dtype=torch.float32, device=device)
    if cfg.input_noise < 0:
        raise ValueError(f"input_noise must be >= 0 (a std in training-std units), got {cfg.input_noise}")
    scale = _noise_scale(inputs, di + dt, cfg.input_noise, device) if cfg.input_noise > 0 else None
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    eval_curve: list[tuple[int, float]] = []
    loss_curve: list[tuple[int, float]] = []
    best_state, best_step, best_success = None, cfg.steps, float("nan")
    bar = tqdm(range(1, cfg.steps + 1), desc="BC", unit="step", disable=not progress, leave=False, mininterval=0.5)
    for step in bar:
        policy.train()
        idx = torch.randint(0, len(x), (cfg.batch_size,), generator=gen).to(device)
        xb = x[idx] if scale is None else feature_noise(x[idx], scale, gen)  # no draw at 0: old runs unchanged
        loss = torch.mean((policy(xb) - y[idx]) ** 2)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % cfg.log_every == 0 or step == cfg.steps:
            loss_curve.append((step, float(loss.detach())))
            bar.set_postfix(loss=f"{loss_curve[-1][1]:.4f}", refresh=False)
        if evaluate is not None and (step % cfg.eval_every == 0 or step == cfg.steps):
            success = float(evaluate(policy.eval(), step))
            eval_curve.append((step, success))
            if best_state is None or success > best_success:  # strict: earliest best on ties
                best_state, best_step, best_success = _state_copy(policy), step, success
    bar.close()
    final_state = _state_copy(policy)
    final_success = eval_curve[-1][1] if eval_curve else float("nan")
    return BCResult(policy.eval(), final_state, best_state if best_state is not None else final_state,
                    best_step, best_success, final_success, eval_curve, loss_curve)


def save_policy(path: str | Path, policy: BCPolicy | BCResult, which: str = "best") -> Path:
    """Save a policy's spec and weights (for a ``BCResult``, the ``which`` checkpoint)."""
    if isinstance(policy, BCResult):
        policy = policy.load(which)
    return save_module(path, policy)


def load_policy(path: str | Path, device: torch.device | str) -> BCPolicy:
    """Rebuild a policy saved by ``save_policy`` on ``device``, in eval mode."""
    return load_module(path, BCPolicy, device)
