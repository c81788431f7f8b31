"""Training loop of the Robotic-CLIP adapter (the image and text towers stay frozen).

Each :class:`AdapterBatch` holds B videos' two frames t1 < t2 with object masks and the instructions. The loop
minimises ``lam * L_con + L_tri`` (:mod:`.losses`) over the adapter's parameters with AdamW, shows a tqdm bar,
logs every ``log_every`` steps and checkpoints every ``ckpt_every`` steps:

* ``checkpoint_path`` (``X.safetensors`` + ``X.json``): the whole encoder via :func:`save_encoder`, provenance =
  the training config + last metrics; loadable with ``build_encoder("robotic", weights="file:X.safetensors")``.
* ``X.train.pt``: the training state (adapter + optimizer state, step, history) for resuming. When it exists the
  loop resumes from it and skips the first ``step`` batches of ``batches`` so that a deterministic batch stream
  continues where it stopped.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from .checkpoint import checkpoint_paths, save_encoder
from .losses import robotic_clip_loss
from .robotic import RoboticCLIP

__all__ = ["AdapterBatch", "AdapterTrainConfig", "train_adapter", "train_state_path"]


@dataclass
class AdapterBatch:
    """B training videos: frames (B,H,W,3) uint8 and masks (B,H,W) {0,1} at t1 < t2, and B instructions."""

    rgb_t1: np.ndarray | torch.Tensor
    mask_t1: np.ndarray | torch.Tensor
    rgb_t2: np.ndarray | torch.Tensor
    mask_t2: np.ndarray | torch.Tensor
    instructions: Sequence[str]


@dataclass
class AdapterTrainConfig:
    """Adapter training settings (the paper gives none of tau, eps, lr or schedule; these are ours).

    Attributes:
        lr: AdamW learning rate of the adapter.
        weight_decay: AdamW weight decay.
        steps: optimisation steps (stops earlier if ``batches`` runs out).
        tau: contrastive temperature.
        eps: triplet margin, on L2-normalised features (distances in [0, 2]).
        lam: weight of the contrastive term (paper: 0.1).
        use_triplet: False trains the "no triplet loss" ablation.
        grad_clip: max global grad norm (None: no clipping).
        seed: seeds torch inside the loop (forked RNG: the caller's global RNG is left alone).
        log_every: record a history row every this many steps.
        ckpt_every: checkpoint every this many steps (0: only at the end).
        progress: show a tqdm progress bar.
    """

    lr: float = 1e-4
    weight_decay: float = 0.01
    steps: int = 1000
    tau: float = 0.07
    eps: float = 0.1
    lam: float = 0.1
    use_triplet: bool = True
    grad_clip: float | None = 1.0
    seed: int = 0
    log_every: int = 10
    ckpt_every: int = 200
    progress: bool = True


def train_state_path(checkpoint_path: str | Path) -> Path:
    st, _ = checkpoint_paths(checkpoint_path)
    return st.with_name(st.name.removesuffix(".safetensors") + ".train.pt")


def _save(encoder: RoboticCLIP, opt: torch.optim.Optimizer, step: int, history: list, cfg: AdapterTrainConfig,
          checkpoint_path: Path) -> None:
    provenance = {**encoder.provenance, "adapter_training": {**asdict(cfg), "step": step,
                                                             "last": history[-1] if history else None}}
    save_encoder(encoder, checkpoint_path, provenance=provenance)
    torch.save({"adapter": encoder.adapter.state_dict(), "optimizer": opt.state_dict(), "step": step,
                "history": history}, train_state_path(checkpoint_path))


def _resume(encoder: RoboticCLIP, opt: torch.optim.Optimizer, checkpoint_path: Path | None) -> tuple[int, list]:
    path = train_state_path(checkpoint_path) if checkpoint_path else None
    if path is None or not path.is_file():
        return 0, []
    state = torch.load(path, map_location=encoder.device, weights_only=True)
    encoder.adapter.load_state_dict(state["adapter"])
    opt.load_state_dict(state["optimizer"])
    return int(state["step"]), list(state["history"])


def _step(encoder: RoboticCLIP, batch: AdapterBatch, opt: torch.optim.Optimizer, cfg: AdapterTrainConfig) -> dict:
    v1, v2, p = encoder.training_forward(batch.rgb_t1, batch.mask_t1, batch.rgb_t2, batch.mask_t2,
                                         list(batch.instructions))
    terms = robotic_clip_loss(v1, v2, p, tau=cfg.tau, eps=cfg.eps, lam=cfg.lam, use_triplet=cfg.use_triplet)
    opt.zero_grad(set_to_none=True)
    terms.total.backward()
    if cfg.grad_clip is not None:
        torch.nn.utils.clip_grad_norm_(encoder.adapter.parameters(), cfg.grad_clip)
    opt.step()
    return {"loss": terms.total.item(), "loss_con": terms.contrastive.item(), "loss_tri": terms.triplet.item()}


def train_adapter(
    encoder: RoboticCLIP, batches: Iterable[AdapterBatch], cfg: AdapterTrainConfig,
    device: str | torch.device = "cpu", checkpoint_path: str | Path | None = None,
) -> dict[str, Any]:
    """Train ``encoder.adapter`` in place; returns metrics (last losses, steps, history, seconds, resumed_from).

    The encoder is left frozen (eval, no grads) afterwards, whatever happens.
    """
    if not isinstance(encoder, RoboticCLIP):
        raise TypeError(f"train_adapter needs a RoboticCLIP encoder, got {type(encoder).__name__}")
    checkpoint_path = Path(checkpoint_path) if checkpoint_path else None
    encoder.to(device)
    encoder.adapter.train().requires_grad_(True)
    opt = torch.optim.AdamW(encoder.adapter.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    start, history = _resume(encoder, opt, checkpoint_path)
    metrics: dict[str, float] = {}
    step, t0 = start, time.perf_counter()
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed + start)
            stream = itertools.islice(batches, start, None)
            bar = tqdm(total=cfg.steps, initial=start, disable=not cfg.progress, desc="adapter", unit="step")
            for batch in itertools.islice(stream, max(0, cfg.steps - start)):
                metrics = _step(encoder, batch, opt, cfg)
                step += 1
                bar.update(1)
                bar.set_postfix(loss=f"{metrics['loss']:.4f}")
                if step % max(1, cfg.log_every) == 0 or step == cfg.steps:
                    history.append({"step": step, **metrics})
                if checkpoint_path and cfg.ckpt_every and step % cfg.ckpt_every == 0:
                    _save(encoder, opt, step, history, cfg, checkpoint_path)
            bar.close()
        if checkpoint_path and step > start:
            _save(encoder, opt, step, history, cfg, checkpoint_path)
    finally:
        encoder.freeze()
    return {**metrics, "steps": step, "resumed_from": start, "history": history,
            "seconds": time.perf_counter() - t0}
