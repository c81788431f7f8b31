"""Stage 3: the Robotic-CLIP adapter on the frozen stage-2 encoder (:func:`train_robotic_stage`).

Training is :func:`rclip_policy.pretrain.adapter_training.train_adapter` (``lam * L_con + L_tri``, lam 0.1; ``use_triplet=False``
for the ablation) on a deterministic stream of frame pairs (:class:`ClipPairStream`): each batch holds, for every
action, one clip forward (t1 < t2, forward instruction) and one clip time-reversed (reverse instruction), so the
batch's instructions are all different (no false negatives in the in-batch contrastive loss). The adapter's
prompt substitution ("replace", the paper's, or "add") is its ``AdapterConfig.substitution``
(:func:`fresh_robotic`), saved in the checkpoint. Build v3 augments each pair (:mod:`.augment`): both frames and
their masks get the same move and colour change, as a camera or light change would give them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from rclip_policy.encoders import robotic_from_alpha
from rclip_policy.encoders.augment import AugmentConfig, augment_uint8, draw_params, tile_params
from rclip_policy.pretrain.adapter_training import AdapterBatch, AdapterTrainConfig, train_adapter
from rclip_policy.encoders.alpha import AlphaCLIPEncoder
from rclip_policy.encoders.configs import default_adapter_config
from rclip_policy.encoders.robotic import RoboticCLIP
from rclip_policy.pretrain.clips import ACTIONS
from rclip_policy.pretrain.datasets import ClipSet

__all__ = ["RoboticStageConfig", "ClipPairStream", "fresh_robotic", "train_robotic_stage"]


@dataclass
class RoboticStageConfig:
    """Stage-3 (Robotic-CLIP adapter) settings; the loss and loop are :func:`train_adapter`'s.

    Attributes:
        steps: optimisation steps; each batch holds 2 x (number of actions) pairs (see :class:`ClipPairStream`).
        lr / weight_decay / tau / eps / lam / grad_clip: :class:`AdapterTrainConfig` fields (lam 0.1: paper).
        use_triplet: False trains the ablation without the triplet term.
        p_first: probability that a pair's earlier frame is the clip's first one (the deployment-time choice:
            the episode's first frame and the current one).
        augment: ranges of the pair augmentation (:class:`.augment.AugmentConfig`; all 0 = none, as in v2).
        consistency: weight of the text-consistency term (augmented pair's text pulled to the clean pair's;
            :func:`.adapter_losses.text_consistency_loss`); 0 (v2, v3): none. Needs ``augment``.
        substitution: how the adapter output enters the prompt: "replace" (the paper, shipped:
            e' = e (1 - m) + e_a m) or "add" (experiment: e' = e + e_a m, the verb's own embedding stays, so "open
            X" and "close X" remain different prompts; results/encoders.md, Gate 3).
        seed: stream and adapter-init seed.
    """

    steps: int = 1500
    lr: float = 3e-4
    weight_decay: float = 0.01
    tau: float = 0.07
    eps: float = 0.1
    lam: float = 0.1
    grad_clip: float | None = 1.0
    use_triplet: bool = True
    p_first: float = 0.5
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    substitution: str = "replace"
    consistency: float = 0.0
    seed: int = 0
    ckpt_every: int = 250
    log_every: int = 10

    def adapter_config(self, progress: bool) -> AdapterTrainConfig:
        return AdapterTrainConfig(lr=self.lr, weight_decay=self.weight_decay, steps=self.steps, tau=self.tau,
                                  eps=self.eps, lam=self.lam, use_triplet=self.use_triplet, grad_clip=self.grad_clip,
                                  consistency=self.consistency, seed=self.seed, log_every=self.log_every,
                                  ckpt_every=self.ckpt_every,
                                  progress=progress)


@dataclass
class ClipPairStream:
    """Deterministic, restartable stream of :class:`AdapterBatch` from action clips.

    Batch ``s`` (``default_rng([seed, 3, s])``) holds, for every action present, one random clip forward
    (frames t1 < t2, forward instruction) and one random clip time-reversed (the clip's frames in reverse
    order, t1 < t2 in reversed time, reverse instruction): 2 x actions pairs with distinct instructions.
    With probability ``p_first`` t1 is the first frame (of the direction's time). ``augment``: each pair's two
    frames and masks moved and recoloured alike (drawn from ``default_rng([seed, 3, s, 1])``, so the pairs are
    those of the same stream without augmentation). ``keep_clean``: each batch also carries those unaugmented pairs
    (``AdapterBatch.clean``, for the consistency term)."""

    clips: ClipSet
    steps: int
    seed: int = 0
    p_first: float = 0.5
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    keep_clean: bool = False
    by_action: dict[int, np.ndarray] = field(init=False)

    def __post_init__(self) -> None:
        self.by_action = {int(a): np.flatnonzero(self.clips.action == a) for a in np.unique(self.clips.action)}

    def pairs(self, step: int) -> list[tuple[int, int, int, str]]:
        """[(clip, frame a, frame b, instruction)]: frames a then b in the pair's time order."""
        rng = np.random.default_rng([self.seed, 3, step])
        t = self.clips.rgb.shape[1]
        out = []
        for a, idx in self.by_action.items():
            for reverse in (False, True):
                c = int(idx[int(rng.integers(len(idx)))])
                t1 = 0 if rng.random() < self.p_first else int(rng.integers(0, t - 1))
                t2 = int(rng.integers(t1 + 1, t))
                if reverse:
                    t1, t2 = t - 1 - t1, t - 1 - t2
                out.append((c, t1, t2, ACTIONS[a].reverse if reverse else ACTIONS[a].forward))
        return out

    def batch(self, step: int) -> AdapterBatch:
        p = self.pairs(step)
        c = np.array([x[0] for x in p])
        t1 = np.array([x[1] for x in p])
        t2 = np.array([x[2] for x in p])
        rgb = np.concatenate([self.clips.rgb[c, t1], self.clips.rgb[c, t2]])
        mask = np.concatenate([self.clips.mask[c, t1], self.clips.mask[c, t2]])
        b, texts = len(p), [x[3] for x in p]
        clean = AdapterBatch(rgb[:b], mask[:b], rgb[b:], mask[b:], texts) if self.keep_clean else None
        if self.augment.active:
            params = draw_params(np.random.default_rng([self.seed, 3, step, 1]), len(p), self.augment)
            rgb, mask = augment_uint8(rgb, mask, tile_params(params, 2))
        return AdapterBatch(rgb[:b], mask[:b], rgb[b:], mask[b:], texts, clean=clean)

    def __iter__(self) -> Iterator[AdapterBatch]:
        for s in range(self.steps):
            yield self.batch(s)


def fresh_robotic(alpha: AlphaCLIPEncoder, cfg: RoboticStageConfig, name: str = "robotic") -> RoboticCLIP:
    """A Robotic-CLIP on ``alpha`` with a fresh adapter (seed ``cfg.seed``) of substitution ``cfg.substitution``."""
    adapter = replace(default_adapter_config(alpha.backbone), substitution=cfg.substitution)
    return robotic_from_alpha(alpha, adapter_cfg=adapter, seed=cfg.seed, name=name)


def train_robotic_stage(
    encoder: RoboticCLIP, clips: ClipSet, cfg: RoboticStageConfig, *, checkpoint_path: Path | None = None,
    progress: bool = True, tag: dict[str, Any] | None = None, restart: bool = False,
) -> dict[str, Any]:
    """Train ``encoder.adapter`` in place with :func:`train_adapter`, resumable from ``checkpoint_path`` (a state
    saved with other settings or another ``tag``, what else the result depends on, is refused unless
    ``restart``)."""
    if cfg.consistency and not cfg.augment.active:
        raise ValueError("RoboticStageConfig.consistency needs an augmentation (augment): without one every pair "
                         "is its own clean pair and the term is 0")
    stream = ClipPairStream(clips, cfg.steps, cfg.seed, cfg.p_first, cfg.augment, keep_clean=cfg.consistency > 0)
    return train_adapter(encoder, stream, cfg.adapter_config(progress), device=encoder.device,
                         checkpoint_path=checkpoint_path, tag=tag, restart=restart)
