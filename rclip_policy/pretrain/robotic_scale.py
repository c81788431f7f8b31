"""Stage 3 at the paper's scale: the Robotic-CLIP adapter trained from tar shards with PyTorch's distributed stack.

Run it under ``torchrun`` (DDP over the adapter, NCCL on CUDA, gloo on CPU) or as one plain process; the code is
the same. What a step does (paper, section 3): for each of B videos, two kept frames t1 < t2 with their masks
(:class:`~rclip_policy.actiondata.shards.PairDataset`); the frozen Alpha-CLIP image tower gives ``v1, v2``; the
adapter (under DDP) gives ``s(I_t1), s(I_t2)`` in one forward over both frames; their mean replaces the action
tokens and the frozen text tower gives ``p``; the loss is ``lam * L_con + L_tri``
(:func:`rclip_policy.pretrain.adapter_losses.robotic_clip_loss`, lam 0.1). In-batch negatives are the rank's micro-batch
(no cross-rank feature gather: the paper gives no batch size, and this keeps the loss exactly the single-process
one per micro-batch).

* bf16 autocast on CUDA (``bf16=True``), fp32 master weights; none on CPU.
* Gradient accumulation: ``accum`` micro-batches of ``micro_batch`` per rank per optimiser step (DDP's
  ``no_sync`` on all but the last), so the global batch is ``micro_batch x accum x world``.
* Data order: epoch e is a permutation of all samples (``default_rng([seed, 7, e])``), dealt to ranks
  round-robin and cut to equal length, so every rank does the same number of steps and the order is a pure
  function of (seed, step): resuming needs no skipping.
* AdamW over the adapter, linear warm-up + cosine decay (:func:`rclip_policy.pretrain.loop.warmup_cosine`),
  grad clipping.
* Rank 0 writes, every ``ckpt_every`` steps and at the end: the encoder checkpoint ``OUT.safetensors`` + ``.json``
  (:func:`save_encoder`; it loads as ``--encoder robotic --weights file:OUT.safetensors`` everywhere), the
  training state ``OUT.train.pt`` (adapter, optimiser, step, history, the settings tag; a state of other
  settings is refused, naming what changed), and appends to the loss log ``OUT.log.jsonl``; a tqdm bar shows
  progress. ``replica_digests`` in the result are the sha256 of every rank's adapter parameters at the end
  (DDP keeps them equal; the test checks it); each checkpoint records them in its provenance.

Initialisation: ``alpha`` is any Alpha-CLIP weight spec of the registry (``shipped:alpha-mini``,
``openclip:ViT-B-16/openai+file:clip_b16_grit1m_fultune_8xe.pth``, ``random:RCLIP-Tiny``, ...); the adapter is
fresh (``adapter="paper"``: the paper's 12-layer ViT-B/16-sized adapter at 224 px; ``"default"``: the backbone's
default, small for the minis).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
import torch
import torch.distributed as dist
from tqdm.auto import tqdm

from rclip_policy.encoders.checkpoint import checkpoint_paths, save_encoder
from rclip_policy.encoders.configs import PAPER_ADAPTER, SUBSTITUTIONS, AdapterConfig, default_adapter_config
from rclip_policy.pretrain.loop import TrainingStateError, tag_changes, warmup_cosine
from rclip_policy.pretrain.adapter_losses import robotic_clip_loss
from rclip_policy.encoders.robotic import RoboticCLIP, robotic_from_alpha

__all__ = ["ScaleTrainConfig", "ADAPTERS", "make_encoder_for_training", "epoch_batches", "train_from_shards",
           "DistContext", "setup_distributed"]

log = logging.getLogger("rclip_policy.pretrain")
ADAPTERS = ("default", "paper")


@dataclass(frozen=True)
class ScaleTrainConfig:
    """Distributed stage-3 settings (the paper gives none but lam; ours are documented defaults).

    Attributes:
        alpha: Alpha-CLIP weight spec of the registry to start from (frozen image + text towers).
        adapter: "paper" (12-layer ViT, width 768, 224 px, patch 16) or "default" (the backbone's default).
        substitution: "replace" (the paper) or "add" (see :class:`AdapterConfig`).
        steps: optimiser steps.
        micro_batch: videos per rank per forward.
        accum: micro-batches per optimiser step (gradient accumulation).
        lr / weight_decay / warmup / grad_clip: AdamW, warm-up steps then cosine to 0.1 x lr, max grad norm.
        tau / eps / lam / use_triplet: the loss (:func:`robotic_clip_loss`).
        bf16: bf16 autocast on CUDA (ignored on CPU).
        workers: DataLoader worker processes per rank.
        seed: data order, frame pairs and adapter initialisation.
        ckpt_every / log_every: checkpoint and loss-log periods in steps.
    """

    alpha: str = "shipped:alpha-mini"
    adapter: str = "default"
    substitution: str = "replace"
    steps: int = 1000
    micro_batch: int = 64
    accum: int = 1
    lr: float = 1e-4
    weight_decay: float = 0.01
    warmup: int = 100
    grad_clip: float | None = 1.0
    tau: float = 0.07
    eps: float = 0.1
    lam: float = 0.1
    use_triplet: bool = True
    bf16: bool = True
    workers: int = 4
    seed: int = 0
    ckpt_every: int = 500
    log_every: int = 10

    def validate(self) -> None:
        if self.adapter not in ADAPTERS:
            raise ValueError(f"adapter must be one of {', '.join(ADAPTERS)}, got {self.adapter!r}")
        if self.substitution not in SUBSTITUTIONS:
            raise ValueError(f"substitution must be one of {', '.join(SUBSTITUTIONS)}, got {self.substitution!r}")
        if min(self.steps, self.micro_batch, self.accum) < 1:
            raise ValueError("steps, micro_batch and accum must be >= 1")
        if self.micro_batch < 2:
            raise ValueError("micro_batch must be >= 2: the contrastive loss needs in-batch negatives")

    def tag(self) -> dict[str, Any]:
        """What a step computes (resume check): everything but the step count and the logging periods."""
        return {k: v for k, v in asdict(self).items() if k not in ("steps", "ckpt_every", "log_every", "workers")}


@dataclass(frozen=True)
class DistContext:
    rank: int
    world: int
    local_rank: int
    device: torch.device

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed(device: str | None = None) -> DistContext:
    """Join torchrun's process group when launched by it (NCCL on CUDA, gloo otherwise); else one process."""
    cuda = torch.cuda.is_available() and device != "cpu"
    if "RANK" not in os.environ:
        return DistContext(0, 1, 0, torch.device(device or ("cuda" if cuda else "cpu")))
    local = int(os.environ.get("LOCAL_RANK", 0))
    if cuda:
        torch.cuda.set_device(local)
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if cuda else "gloo")
    return DistContext(dist.get_rank(), dist.get_world_size(), local,
                       torch.device(f"cuda:{local}") if cuda else torch.device("cpu"))


def make_encoder_for_training(cfg: ScaleTrainConfig, device: torch.device) -> RoboticCLIP:
    """A Robotic-CLIP on the frozen Alpha-CLIP of ``cfg.alpha`` with a fresh adapter (seed ``cfg.seed``)."""
    from rclip_policy.encoders import build_encoder  # noqa: PLC0415

    alpha = build_encoder("alpha", weights=cfg.alpha, seed=cfg.seed)
    base: AdapterConfig = PAPER_ADAPTER if cfg.adapter == "paper" else default_adapter_config(alpha.backbone)
    encoder = robotic_from_alpha(alpha, adapter_cfg=replace(base, substitution=cfg.substitution), seed=cfg.seed)
    encoder.provenance = {**encoder.provenance, "alpha_weights": cfg.alpha}
    return encoder.to(device)


def epoch_batches(n: int, epoch: int, rank: int, world: int, micro_batch: int, seed: int) -> list[list[int]]:
    """This rank's micro-batches of epoch ``epoch``: a seeded permutation dealt round-robin, equal per rank."""
    perm = np.random.default_rng([seed, 7, epoch]).permutation(n)
    per_rank = n // world
    mine = perm[rank::world][:per_rank]
    return [mine[i:i + micro_batch].tolist() for i in range(0, per_rank - micro_batch + 1, micro_batch)]


class _StepSampler:
    """Batch sampler: the (sample, epoch) lists of micro-batches ``first .. last - 1`` (global count)."""

    def __init__(self, n: int, ctx: DistContext, cfg: ScaleTrainConfig, first: int, last: int) -> None:
        self.n, self.ctx, self.cfg, self.first, self.last = n, ctx, cfg, first, last
        self.per_epoch = len(epoch_batches(n, 0, ctx.rank, ctx.world, cfg.micro_batch, cfg.seed))
        if self.per_epoch == 0:
            raise ValueError(f"{n} samples cannot fill one micro-batch of {cfg.micro_batch} on each of "
                             f"{ctx.world} ranks; lower --micro-batch or preprocess more videos")

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        cache: dict[int, list[list[int]]] = {}
        for g in range(self.first, self.last):
            epoch, j = divmod(g, self.per_epoch)
            if epoch not in cache:
                cache = {epoch: epoch_batches(self.n, epoch, self.ctx.rank, self.ctx.world, self.cfg.micro_batch,
                                              self.cfg.seed)}
            yield [(i, epoch) for i in cache[epoch][j]]

    def __len__(self) -> int:
        return self.last - self.first


def _collate(items: Sequence[dict[str, Any]]) -> dict[str, Any]:
    out = {k: torch.from_numpy(np.stack([it[k] for it in items])) for k in ("rgb_t1", "mask_t1", "rgb_t2", "mask_t2")}
    out["instruction"] = [it["instruction"] for it in items]
    return out


def _forward_loss(encoder: RoboticCLIP, adapter: torch.nn.Module, batch: dict[str, Any], cfg: ScaleTrainConfig,
                  amp: Any) -> Any:
    dev = encoder.device
    rgb1, m1 = batch["rgb_t1"].to(dev, non_blocking=True), batch["mask_t1"].to(dev, non_blocking=True)
    rgb2, m2 = batch["rgb_t2"].to(dev, non_blocking=True), batch["mask_t2"].to(dev, non_blocking=True)
    with amp:
        with torch.no_grad():  # frozen image tower
            v1, v2 = encoder.encode_image_grad(rgb1, m1), encoder.encode_image_grad(rgb2, m2)
        # One adapter forward over both frames: one DDP forward per backward.
        s = adapter(torch.cat([encoder.adapter_input(rgb1, m1), encoder.adapter_input(rgb2, m2)]))
        s1, s2 = s.float().chunk(2)
        p = encoder.text_features_from_frame_embeddings(batch["instruction"], s1, s2)
    return robotic_clip_loss(v1.float(), v2.float(), p.float(), tau=cfg.tau, eps=cfg.eps, lam=cfg.lam,
                             use_triplet=cfg.use_triplet)


def _paths(out: Path) -> tuple[Path, Path, Path]:
    st, _ = checkpoint_paths(out)
    stem = st.with_name(st.name.removesuffix(".safetensors"))
    return st, stem.with_name(stem.name + ".train.pt"), stem.with_name(stem.name + ".log.jsonl")


def _resume(state_path: Path, adapter: torch.nn.Module, opt: torch.optim.Optimizer, tag: dict[str, Any],
            restart: bool) -> tuple[int, list[dict[str, float]]]:
    if restart or not state_path.is_file():
        return 0, []
    state = torch.load(state_path, map_location="cpu", weights_only=True)
    changes = tag_changes(state.get("tag", {}), tag)
    if changes:
        raise TrainingStateError(f"the training state {state_path} was saved with other settings or data: "
                                 f"{'; '.join(changes)}. Rerun with those, or pass --restart to start over.")
    adapter.load_state_dict(state["adapter"])
    opt.load_state_dict(state["optimizer"])
    return int(state["step"]), list(state["history"])


def _trim_log(log_path: Path, start: int) -> None:
    """Drop loss-log rows after the step a run resumes from (they are logged again), all of them on a restart."""
    if not log_path.is_file():
        return
    rows = [x for x in log_path.read_text().splitlines() if x.strip() and json.loads(x)["step"] <= start]
    log_path.write_text("".join(r + "\n" for r in rows))


def _save(encoder: RoboticCLIP, opt: torch.optim.Optimizer, step: int, history: list, tag: dict[str, Any],
          out: Path, digests: list[str]) -> None:
    from rclip_policy.common.io import atomic_path  # noqa: PLC0415

    st, state_path, _ = _paths(out)
    record = {**tag, "step": step, "last": history[-1] if history else None, "replica_digests": digests}
    save_encoder(encoder, st, provenance={**encoder.provenance, "robotic_scale": record})
    with atomic_path(state_path, suffix=".pt") as tmp:
        torch.save({"adapter": encoder.adapter.state_dict(), "optimizer": opt.state_dict(), "step": step,
                    "history": history, "tag": tag}, tmp)


def _digest(module: torch.nn.Module) -> str:
    h = hashlib.sha256()
    for name, p in sorted(module.state_dict().items()):
        h.update(name.encode())
        h.update(p.detach().float().cpu().numpy().tobytes())
    return h.hexdigest()[:16]


def _replica_digests(module: torch.nn.Module, ctx: DistContext) -> list[str]:
    """Every rank's parameter digest (a collective: all ranks call it at the same step)."""
    mine = _digest(module)
    if ctx.world == 1:
        return [mine]
    gathered: list[Any] = [None] * ctx.world
    dist.all_gather_object(gathered, mine)
    return gathered


def _mean_over_ranks(values: dict[str, float], ctx: DistContext) -> dict[str, float]:
    if ctx.world == 1:
        return values
    t = torch.tensor(list(values.values()), dtype=torch.float64, device=ctx.device)
    dist.all_reduce(t)
    return dict(zip(values, (t / ctx.world).tolist()))


def train_from_shards(shards: Sequence[Path], out: Path, cfg: ScaleTrainConfig, *, device: str | None = None,
                      progress: bool = True, restart: bool = False) -> dict[str, Any]:
    """Train the adapter from the shard folders (see the module docstring) -> metrics (rank 0's view)."""
    from torch.nn.parallel import DistributedDataParallel as DDP  # noqa: PLC0415
    from torch.utils.data import DataLoader  # noqa: PLC0415

    from rclip_policy.actiondata.shards import PairDataset, load_index  # noqa: PLC0415

    cfg.validate()
    ctx = setup_distributed(device)
    out = Path(out)
    entries = load_index(shards)
    tag = {"train": cfg.tag(), "samples": len(entries), "world": ctx.world,
           "data": hashlib.sha256("|".join(f"{Path(e.tar).name}:{e.key}" for e in entries).encode()).hexdigest()[:16]}
    encoder = make_encoder_for_training(cfg, ctx.device)
    encoder.adapter.train().requires_grad_(True)
    opt = torch.optim.AdamW(encoder.adapter.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    st, state_path, log_path = _paths(out)
    start, history = _resume(state_path, encoder.adapter, opt, tag, restart)
    if ctx.main:
        _trim_log(log_path, start)
    adapter = DDP(encoder.adapter, device_ids=[ctx.local_rank] if ctx.device.type == "cuda" else None) \
        if ctx.world > 1 else encoder.adapter
    sampler = _StepSampler(len(entries), ctx, cfg, start * cfg.accum, cfg.steps * cfg.accum)
    loader = DataLoader(PairDataset(entries, cfg.seed), batch_sampler=sampler, num_workers=cfg.workers,
                        collate_fn=_collate, pin_memory=ctx.device.type == "cuda",
                        persistent_workers=False)
    amp = torch.autocast("cuda", dtype=torch.bfloat16) if cfg.bf16 and ctx.device.type == "cuda" else nullcontext()
    lr_factor = warmup_cosine(cfg.steps, cfg.warmup)
    for g in opt.param_groups:
        g.setdefault("initial_lr", g["lr"])
    bar = tqdm(total=cfg.steps, initial=start, desc="robotic stage 3", unit="step",
               disable=not (progress and ctx.main), mininterval=2.0)
    t0, step, sums, micro = time.perf_counter(), start, {}, 0
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        for batch in loader:
            if micro == 0:
                for g in opt.param_groups:
                    g["lr"] = g["initial_lr"] * lr_factor(step)
                sums = {"loss": 0.0, "loss_con": 0.0, "loss_tri": 0.0}
            last = micro == cfg.accum - 1
            sync = nullcontext() if last or not isinstance(adapter, DDP) else adapter.no_sync()
            with sync:
                terms = _forward_loss(encoder, adapter, batch, cfg, amp)
                (terms.total / cfg.accum).backward()
            for k, v in zip(sums, terms):
                sums[k] += float(v.detach()) / cfg.accum
            micro = (micro + 1) % cfg.accum
            if not last:
                continue
            if cfg.grad_clip is not None:
                torch.nn.utils.clip_grad_norm_(encoder.adapter.parameters(), cfg.grad_clip)
            opt.step()
            opt.zero_grad(set_to_none=True)
            step += 1
            metrics = _mean_over_ranks(sums, ctx)
            bar.update(1)
            bar.set_postfix(loss=f"{metrics['loss']:.4f}")
            if step % max(1, cfg.log_every) == 0 or step == cfg.steps or step == start + 1:
                row = {"step": step, **{k: round(v, 5) for k, v in metrics.items()},
                       "lr": opt.param_groups[0]["lr"], "seconds": round(time.perf_counter() - t0, 2),
                       "videos_per_s": round((step - start) * cfg.micro_batch * cfg.accum * ctx.world
                                             / max(1e-9, time.perf_counter() - t0), 2)}
                history.append(row)
                if ctx.main:
                    with log_path.open("a") as f:
                        f.write(json.dumps(row) + "\n")
            if (cfg.ckpt_every and step % cfg.ckpt_every == 0) or step == cfg.steps:
                digests = _replica_digests(encoder.adapter, ctx)
                if ctx.main:
                    _save(encoder, opt, step, history, tag, out, digests)
                if ctx.world > 1:
                    dist.barrier()
    finally:
        bar.close()
        encoder.freeze()
    digests = _replica_digests(encoder.adapter, ctx)
    if ctx.world > 1:
        dist.destroy_process_group()
    return {"steps": step, "resumed_from": start, "history": history, "checkpoint": str(st),
            "replica_digests": digests, "world": ctx.world, "samples": len(entries),
            "seconds": time.perf_counter() - t0}
