"""Training of the Robotic-CLIP adapter (the image and text towers stay frozen), on the build's one loop
(:func:`rclip_policy.pretrain.loop.train_loop`).

Each :class:`AdapterBatch` holds B videos' two frames t1 < t2 with object masks and the instructions. The loop
minimises ``lam * L_con + L_tri`` (:mod:`.adapter_losses`) over the adapter's parameters with AdamW (constant lr), shows a
tqdm bar, logs every ``log_every`` steps and checkpoints every ``ckpt_every`` steps:

* ``checkpoint_path`` (``X.safetensors`` + ``X.json``): the whole encoder via :func:`save_encoder`, provenance =
  the training config + last metrics; loadable with ``build_encoder("robotic", weights="file:X.safetensors")``.
* ``X.train.pt``: the training state (adapter + optimizer state, step, history, settings) for resuming. When it
  exists the loop resumes from it and skips the first ``step`` batches of ``batches``, so that a deterministic
  batch stream continues where it stopped. A state saved with other settings (any :class:`AdapterTrainConfig`
  field but ``steps`` and the logging ones, or another ``tag``) is refused with
  :class:`~rclip_policy.pretrain.loop.TrainingStateError` naming what changed; ``restart=True`` starts over.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np
import torch

from rclip_policy.encoders.checkpoint import checkpoint_paths, save_encoder
from rclip_policy.encoders.robotic import RoboticCLIP
from rclip_policy.pretrain.adapter_losses import robotic_clip_loss, text_consistency_loss
from rclip_policy.pretrain.loop import LoopConfig, train_loop

__all__ = ["AdapterBatch", "AdapterTrainConfig", "train_adapter", "train_state_path"]


@dataclass
class AdapterBatch:
    """B training videos: frames (B,H,W,3) uint8 and masks (B,H,W) {0,1} at t1 < t2, and B instructions;
    ``clean``: the same pairs before augmentation (for the consistency term; None without it)."""

    rgb_t1: np.ndarray | torch.Tensor
    mask_t1: np.ndarray | torch.Tensor
    rgb_t2: np.ndarray | torch.Tensor
    mask_t2: np.ndarray | torch.Tensor
    instructions: Sequence[str]
    clean: AdapterBatch | None = None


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
        consistency: weight of the text-consistency term on augmented pairs (:func:`.adapter_losses.
            text_consistency_loss`; 0: none, as in builds v2-v3). Needs batches with ``clean`` pairs.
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
    consistency: float = 0.0
    seed: int = 0
    log_every: int = 10
    ckpt_every: int = 200
    progress: bool = True


def train_state_path(checkpoint_path: str | Path) -> Path:
    st, _ = checkpoint_paths(checkpoint_path)
    return st.with_name(st.name.removesuffix(".safetensors") + ".train.pt")


# Fields that do not change what a step computes: left out of the resume check, so that a run can be continued
# with more steps or another logging period.
_NOT_CHECKED_ON_RESUME = ("steps", "log_every", "ckpt_every", "progress")


def _save_checkpoint(encoder: RoboticCLIP, step: int, history: list, cfg: AdapterTrainConfig,
                     checkpoint_path: Path) -> None:
    provenance = {**encoder.provenance, "adapter_training": {**asdict(cfg), "step": step,
                                                             "last": history[-1] if history else None}}
    save_encoder(encoder, checkpoint_path, provenance=provenance)


def _step(encoder: RoboticCLIP, batch: AdapterBatch, opt: torch.optim.Optimizer, cfg: AdapterTrainConfig) -> dict:
    v1, v2, p = encoder.training_forward(batch.rgb_t1, batch.mask_t1, batch.rgb_t2, batch.mask_t2,
                                         list(batch.instructions))
    terms = robotic_clip_loss(v1, v2, p, tau=cfg.tau, eps=cfg.eps, lam=cfg.lam, use_triplet=cfg.use_triplet)
    total, out = terms.total, {}
    if cfg.consistency > 0:
        if batch.clean is None:
            raise ValueError("consistency > 0 needs batches that carry their clean pairs (ClipPairStream with "
                             "keep_clean=True and an active augmentation)")
        with torch.no_grad():  # the clean pairs' text only: their image features would be thrown away
            c = batch.clean
            p_clean = encoder.pair_text_features(c.rgb_t1, c.mask_t1, c.rgb_t2, c.mask_t2, list(c.instructions))
        cons = text_consistency_loss(p, p_clean)
        total, out = total + cfg.consistency * cons, {"loss_cons": cons.item()}
    opt.zero_grad(set_to_none=True)
    total.backward()
    if cfg.grad_clip is not None:
        torch.nn.utils.clip_grad_norm_(encoder.adapter.parameters(), cfg.grad_clip)
    opt.step()
    return {"loss": total.item(), "loss_con": terms.contrastive.item(), "loss_tri": terms.triplet.item(), **out}


def train_adapter(
    encoder: RoboticCLIP, batches: Iterable[AdapterBatch], cfg: AdapterTrainConfig,
    device: str | torch.device = "cpu", checkpoint_path: str | Path | None = None, *,
    tag: dict[str, Any] | None = None, restart: bool = False,
) -> dict[str, Any]:
    """Train ``encoder.adapter`` in place; returns metrics (last losses, steps, history, seconds, resumed_from).

    ``tag``: what else the result depends on (e.g. the build's data and base checkpoint), checked on resume with
    the config. The encoder is left frozen (eval, no grads) afterwards, whatever happens.
    """
    if not isinstance(encoder, RoboticCLIP):
        raise TypeError(f"train_adapter needs a RoboticCLIP encoder, got {type(encoder).__name__}")
    checkpoint_path = Path(checkpoint_path) if checkpoint_path else None
    encoder.to(device)
    encoder.adapter.train().requires_grad_(True)
    opt = torch.optim.AdamW(encoder.adapter.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    stream: Iterator[AdapterBatch] | None = None

    def step_fn(step: int) -> dict[str, float] | None:
        nonlocal stream
        if stream is None:  # the first step of this call: skip the batches a resumed run already trained on
            stream = itertools.islice(iter(batches), step, None)
        batch = next(stream, None)
        return None if batch is None else _step(encoder, batch, opt, cfg)

    def on_save(step: int, history: list) -> None:
        if checkpoint_path is not None:
            _save_checkpoint(encoder, step, history, cfg, checkpoint_path)

    loop = LoopConfig(steps=cfg.steps, ckpt_every=cfg.ckpt_every, log_every=cfg.log_every, progress=cfg.progress,
                      torch_seed=cfg.seed)
    settings = {k: v for k, v in asdict(cfg).items() if k not in _NOT_CHECKED_ON_RESUME}
    if not cfg.consistency:  # added in build v4: states saved before it (without the key) still resume
        del settings["consistency"]
    try:
        r = train_loop(encoder.name, encoder.adapter, opt, step_fn, loop,
                       state_path=train_state_path(checkpoint_path) if checkpoint_path else None,
                       tag={"adapter_training": settings, **(tag or {})}, restart=restart, on_save=on_save)
    finally:
        encoder.freeze()
    return {**r.metrics, "steps": r.steps, "resumed_from": r.resumed_from, "history": r.history,
            "seconds": r.seconds}
