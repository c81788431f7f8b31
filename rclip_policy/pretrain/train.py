"""The three training stages of the shipped encoders: CLIP -> Alpha-CLIP -> Robotic-CLIP, on simulator renders.

* :func:`train_clip_stage` (stage 1): contrastive pretraining of an open_clip model (``RCLIP-Mini``) from random
  initialisation, image and text towers together, on randomised static scenes. Captions are made from the true
  object states and re-drawn every step; each keeps its (object, state) clauses, so the loss can be
  **multi-positive** (:func:`multi_positive_contrastive_loss`): image j is a positive of caption i iff every
  clause of i is true of j ("the light is on" is true of half the scenes). Captions mix single-object state
  sentences (the zero-shot prompts' form, ``p_single``) with 1-3-clause scene captions, and each batch adds the
  counterfactual of every caption (one clause's state flipped), so "the X is open" always meets "the X is closed".
* :func:`train_alpha_stage` (stage 2): Alpha-CLIP tuning of the stage-1 model: ``conv1_alpha`` from zero at
  ``lr``, the rest of the visual tower at ``lr * rest_scale`` (:func:`alpha_finetune_param_groups`), text tower and
  logit scale frozen (as in Alpha-CLIP; text features are therefore cached by string). Samples mix region samples
  (one object's mask from ``bits``, a caption about that object) with whole-image samples (all-ones mask, a scene
  caption), as Alpha-CLIP mixes region and whole-image data; objects with nearly empty masks are skipped.
* :func:`train_robotic_stage` (stage 3): the Robotic-CLIP adapter on the frozen stage-2 encoder, through
  :func:`rclip_policy.encoders.train_adapter` (``lam * L_con + L_tri``, lam 0.1; ``use_triplet=False`` for the
  ablation), on a deterministic stream of frame pairs (:class:`ClipPairStream`): each batch holds, for every
  action, one clip forward (t1 < t2, forward instruction) and one clip time-reversed (reverse instruction), so
  the batch's instructions are all different (no false negatives in the in-batch contrastive loss).

Stages 1 and 2 run :func:`_train_loop`: AdamW, linear warm-up + cosine decay, deterministic batches (batch ``s``
is drawn from ``default_rng([seed, stage, s])``), a tqdm bar, a history row every ``log_every`` steps (also sent
to the ``rclip_policy.pretrain`` logger) and a resumable training state every ``ckpt_every`` steps
(``<work>/<stage>.train.pt``: model, optimizer, step, history, seconds). Rerunning continues where it stopped and
gives the same result as an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from open_clip.transformer import text_global_pool
from tqdm.auto import tqdm

from rclip_policy.encoders import AdapterBatch, AdapterTrainConfig, alpha_finetune_param_groups, train_adapter
from rclip_policy.encoders.alpha import AlphaCLIPEncoder
from rclip_policy.encoders.base import FrozenEncoder
from rclip_policy.encoders.configs import AdapterConfig
from rclip_policy.encoders.robotic import RoboticCLIP, text_features_from_embeddings
from rclip_policy.pretrain.cache import load_shards
from rclip_policy.pretrain.clips import ACTIONS
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.scenes import _clause, state_caption

__all__ = [
    "SceneSet",
    "ClipSet",
    "Caption",
    "scene_caption",
    "region_caption",
    "counterfactual",
    "caption_positives",
    "unique_captions",
    "merge_caption_columns",
    "object_crop",
    "crop_positives",
    "sample_object_crops",
    "multi_positive_contrastive_loss",
    "encode_text_fast",
    "ClipStageConfig",
    "AlphaStageConfig",
    "RoboticStageConfig",
    "ClipPairStream",
    "train_clip_stage",
    "train_alpha_stage",
    "train_robotic_stage",
    "object_masks",
    "SUBSTITUTIONS",
    "substitution_supported",
    "resolve_substitution",
    "AdditiveSubstitutionRoboticCLIP",
]

log = logging.getLogger("rclip_policy.pretrain")


# ----------------------------------------------------------------------------------------------------- data
@dataclass
class SceneSet:
    """Static scenes: rgb (N,H,W,3) uint8, bits (N,H,W) uint8 (bit k = OBJECTS[k]), states (N, n_objects) bool."""

    rgb: np.ndarray
    bits: np.ndarray
    states: np.ndarray

    @classmethod
    def load(cls, folder: str | Path) -> "SceneSet":
        d = load_shards(Path(folder))
        return cls(d["rgb"], d["bits"], d["states"].astype(bool))

    def __len__(self) -> int:
        return len(self.rgb)

    def subset(self, idx: np.ndarray) -> "SceneSet":
        return SceneSet(self.rgb[idx], self.bits[idx], self.states[idx])


@dataclass
class ClipSet:
    """Action clips: rgb (N,T,H,W,3) uint8, mask (N,T,H,W) {0,1} (the acted-on object), action (N,) into ACTIONS."""

    rgb: np.ndarray
    mask: np.ndarray
    action: np.ndarray
    seed: np.ndarray | None = None

    @classmethod
    def load(cls, folder: str | Path, exclude: Sequence[str] = ()) -> "ClipSet":
        d = load_shards(Path(folder))
        out = cls(d["rgb"], d["mask"], d["action"].astype(np.int64), d.get("seed"))
        if exclude:
            out = out.select(~out.of_tasks(exclude))
        return out

    def of_tasks(self, slugs: Sequence[str]) -> np.ndarray:
        """(N,) bool: the clips whose action belongs to one of the task slugs."""
        return np.isin(self.action, [i for i, a in enumerate(ACTIONS) if a.task.slug in set(slugs)])

    def select(self, keep: np.ndarray) -> "ClipSet":
        """The clips where ``keep`` (bool mask or indices) holds."""
        return ClipSet(self.rgb[keep], self.mask[keep], self.action[keep], None if self.seed is None else self.seed[keep])

    def __len__(self) -> int:
        return len(self.rgb)


def object_masks(bits: np.ndarray, k: int) -> np.ndarray:
    """(…,H,W) bit field -> {0,1} uint8 mask of OBJECTS[k]."""
    return ((bits >> k) & 1).astype(np.uint8)


def min_mask_pixels(image_size: int, at_128: int = 8) -> int:
    """The "nearly empty" threshold: ``at_128`` pixels of a 128x128 frame, scaled by area."""
    return max(1, round(at_128 * (image_size / 128) ** 2))


# ------------------------------------------------------------------------------------------------- captions
@dataclass(frozen=True)
class Caption:
    """A caption and what makes it true.

    Attributes:
        text: the string.
        clauses: (object index, state) pairs that must all hold; state None = "the object is there".
        region: object index for a region caption (about the masked object), -1 for a whole-image caption.
    """

    text: str
    clauses: tuple[tuple[int, bool | None], ...]
    region: int = -1


def scene_caption(states: np.ndarray, rng: np.random.Generator, p_single: float = 0.5, max_clauses: int = 3,
                  object_weights: Sequence[float] | None = None) -> Caption:
    """A whole-image caption: with probability ``p_single`` one object's canonical state sentence
    (``state_caption``, the zero-shot prompt form), otherwise like ``scenes.caption_scene`` (1..max_clauses
    clauses in random order and phrasing, with its random prefix).

    ``object_weights`` (one per object, any positive scale) makes the caption talk about some objects more
    often than others; None draws them uniformly, with the exact random stream of the shipped build."""
    n = len(states)
    p = None if object_weights is None else np.asarray(object_weights, float) / np.sum(object_weights)
    if rng.random() < p_single:
        k = int(rng.integers(n)) if p is None else int(rng.choice(n, p=p))
        return Caption(state_caption(k, bool(states[k])), ((k, bool(states[k])),))
    m = int(rng.integers(1, max_clauses + 1))
    if p is None:
        picks = [int(i) for i in rng.permutation(n)[:m]]
    else:
        picks = [int(i) for i in rng.choice(n, min(m, int((p > 0).sum())), replace=False, p=p)]
    return _compose(picks, [bool(states[i]) for i in picks], rng)


def _compose(picks: list[int], values: list[bool], rng: np.random.Generator, prefix: str | None = None) -> Caption:
    clauses = [_clause(i, v, rng) for i, v in zip(picks, values)]
    body = clauses[0] if len(clauses) == 1 else ", ".join(clauses[:-1]) + " and " + clauses[-1]
    prefix = ["", "a kitchen where ", "a photo of a kitchen: "][int(rng.integers(3))] if prefix is None else prefix
    return Caption(prefix + body, tuple(zip(picks, values)))


def region_caption(k: int, on: bool, rng: np.random.Generator) -> Caption:
    """A caption about one masked object, in ``scenes.caption_object``'s forms: its name ("the X", "a photo of
    the X") or a state clause."""
    name = OBJECTS[k].name
    form = int(rng.integers(3))
    if form == 0:
        return Caption(f"the {name}", ((k, None),), k)
    if form == 1:
        return Caption(f"a photo of the {name}", ((k, None),), k)
    return Caption(_clause(k, on, rng), ((k, on),), k)


def counterfactual(caption: Caption, rng: np.random.Generator) -> Caption | None:
    """The caption with one stated clause's state flipped (None when it states no state)."""
    stated = [i for i, (_, s) in enumerate(caption.clauses) if s is not None]
    if not stated:
        return None
    flip = stated[int(rng.integers(len(stated)))]
    clauses = [(k, (not s) if i == flip else s) for i, (k, s) in enumerate(caption.clauses)]
    if caption.region >= 0:
        k, s = clauses[0]
        return Caption(_clause(k, bool(s), rng), ((k, s),), caption.region)
    if len(clauses) == 1 and caption.text == state_caption(*caption.clauses[0]):  # type: ignore[arg-type]
        return Caption(state_caption(clauses[0][0], bool(clauses[0][1])), tuple(clauses))
    prefix = next((p for p in ("a kitchen where ", "a photo of a kitchen: ") if caption.text.startswith(p)), "")
    return _compose([k for k, _ in clauses], [bool(s) for _, s in clauses], rng, prefix)


def caption_positives(captions: Sequence[Caption], states: np.ndarray, regions: np.ndarray) -> np.ndarray:
    """(B_images, U_captions) bool: image j satisfies caption i.

    A region caption (region k) is true of a region sample of object k whose states satisfy its clause; a
    whole-image caption is true of a whole-image sample (region -1) whose states satisfy every clause."""
    states = np.asarray(states, bool)
    regions = np.asarray(regions)
    pos = np.zeros((len(states), len(captions)), bool)
    for i, c in enumerate(captions):
        ok = regions == c.region
        for k, s in c.clauses:
            if s is not None:
                ok &= states[:, k] == s
        pos[:, i] = ok
    return pos


def object_crop(rgb: np.ndarray, mask: np.ndarray, rng: np.random.Generator, size: int,
                min_pixels: int = 8, min_side: int = 32) -> np.ndarray | None:
    """A square window around ``mask``'s box (3x its size, >= ``min_side`` px, centre jittered by +-1/8 of the
    window), resized to ``size`` (bicubic, antialiased) as (size, size, 3) uint8; None when the mask is nearly
    empty."""
    ys, xs = np.nonzero(mask)
    if len(ys) < min_pixels:
        return None
    side = int(min(rgb.shape[0], rgb.shape[1], max(min_side, 3 * max(np.ptp(ys), np.ptp(xs)) + 3)))
    cy = (ys.min() + ys.max()) / 2 + rng.uniform(-side / 8, side / 8)
    cx = (xs.min() + xs.max()) / 2 + rng.uniform(-side / 8, side / 8)
    y0 = int(np.clip(round(cy - side / 2), 0, rgb.shape[0] - side))
    x0 = int(np.clip(round(cx - side / 2), 0, rgb.shape[1] - side))
    x = torch.from_numpy(np.ascontiguousarray(rgb[y0:y0 + side, x0:x0 + side])).permute(2, 0, 1)[None].float()
    x = F.interpolate(x, size=(size, size), mode="bicubic", antialias=True, align_corners=False).clamp(0, 255)
    return x[0].permute(1, 2, 0).round().byte().numpy()


def crop_positives(captions: Sequence[Caption], objects: Sequence[int], states: np.ndarray) -> np.ndarray:
    """(n_crops, U) bool: a crop of object ``objects[j]`` (scene states ``states[j]``) satisfies caption i iff
    every clause of i is about that object and true of it (a crop shows nothing else for sure)."""
    pos = np.zeros((len(objects), len(captions)), bool)
    for i, c in enumerate(captions):
        for j, k in enumerate(objects):
            pos[j, i] = bool(c.clauses) and all(o == k and s is not None and bool(states[j, k]) == s
                                                for o, s in c.clauses)
    return pos


def sample_object_crops(
    scenes: SceneSet, n_crops: int, rng: np.random.Generator, size: int, weights: Sequence[float] | None = None,
    min_side: int = 32,
) -> tuple[list[np.ndarray], list[int], np.ndarray, list[Caption]]:
    """``n_crops`` object-centred views (``object_crop``) of random scenes, each of an object drawn with
    ``weights`` (``OBJECTS`` order; None = uniform) and captioned with its state sentence.

    Returns the (size, size, 3) views, their object indices, their scenes' state rows and their captions."""
    p = None if weights is None else np.asarray(weights, float) / np.sum(weights)
    views, objs, rows = [], [], []
    while len(views) < n_crops:
        j = int(rng.integers(len(scenes)))
        k = int(rng.integers(len(OBJECTS))) if p is None else int(rng.choice(len(OBJECTS), p=p))
        view = object_crop(scenes.rgb[j], object_masks(scenes.bits[j], k), rng, size, min_side=min_side)
        if view is not None:
            views.append(view), objs.append(k), rows.append(scenes.states[j])
    caps = [Caption(state_caption(k, bool(st[k])), ((k, bool(st[k])),)) for k, st in zip(objs, rows)]
    return views, objs, np.asarray(rows).reshape(-1, scenes.states.shape[1]), caps


def unique_captions(captions: Sequence[Caption]) -> list[Caption]:
    """Captions with duplicate (text, region) pairs removed, first kept (equal pairs have equal clauses here).

    The same text can remain twice, once as a whole-image and once as a region caption ("the light is on");
    ``merge_caption_columns`` then joins their positives, so the loss sees each string once."""
    seen: dict[tuple[str, int], Caption] = {}
    for c in captions:
        seen.setdefault((c.text, c.region), c)
    return list(seen.values())


def merge_caption_columns(captions: Sequence[Caption], positives: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Unique texts (first-seen order) and their positives: an image is a positive of a text when it satisfies
    any caption with that text."""
    texts = list(dict.fromkeys(c.text for c in captions))
    col = {t: i for i, t in enumerate(texts)}
    merged = np.zeros((positives.shape[0], len(texts)), bool)
    for i, c in enumerate(captions):
        merged[:, col[c.text]] |= positives[:, i]
    return texts, merged


# --------------------------------------------------------------------------------------------------- losses
def multi_positive_contrastive_loss(
    image_features: torch.Tensor, text_features: torch.Tensor, positives: torch.Tensor, logit_scale: torch.Tensor | float
) -> torch.Tensor:
    """Symmetric InfoNCE with several positives: cross-entropy against the uniform distribution over positives.

    Args:
        image_features: (B, D); text_features: (U, D) (normalised here).
        positives: (B, U) bool, every image row with at least one positive; caption columns without a positive
            (a counterfactual no image in the batch satisfies) only act as negatives of the image->text term.
        logit_scale: multiplier of the cosine similarities (CLIP's exp(logit_scale)).

    With one positive per row and column (a permutation) this is exactly CLIP's loss.
    """
    img = F.normalize(image_features, dim=-1)
    txt = F.normalize(text_features, dim=-1)
    logits = logit_scale * img @ txt.T
    pos = positives.to(logits.dtype)
    if bool((pos.sum(1) == 0).any()):
        raise ValueError("every image needs at least one positive caption")
    i2t = -(F.log_softmax(logits, dim=1) * pos / pos.sum(1, keepdim=True)).sum(1).mean()
    cols = pos.sum(0) > 0
    lt = logits.T[cols]
    pt = pos.T[cols]
    t2i = -(F.log_softmax(lt, dim=1) * pt / pt.sum(1, keepdim=True)).sum(1).mean()
    return (i2t + t2i) / 2


def encode_text_fast(model: Any, tokens: torch.Tensor) -> torch.Tensor:
    """``CLIP.encode_text`` (unnormalised) on the tokens up to the batch's last end-of-text token.

    The text tower is causal and pools at the end-of-text token (CLIP's highest token id, so ``argmax``), so
    the padding after it cannot change the result: cutting it gives the same features at a fraction of the cost
    for our short captions."""
    length = int(tokens.argmax(dim=-1).max()) + 1
    tokens = tokens[:, :length]
    cast = model.transformer.get_cast_dtype()
    x = model.token_embedding(tokens).to(cast) + model.positional_embedding[:length].to(cast)
    mask = model.attn_mask[:length, :length] if model.attn_mask is not None else None
    x = model.transformer(x, attn_mask=mask)
    x = model.ln_final(x)
    x = text_global_pool(x, tokens, model.text_pool_type, eos_token_id=getattr(model, "text_eos_id", None))
    if model.text_projection is not None:
        x = model.text_projection(x) if isinstance(model.text_projection, torch.nn.Linear) else x @ model.text_projection
    return x


# ---------------------------------------------------------------------------------------------- the loop
def _lr_factor(step: int, steps: int, warmup: int, floor: float = 0.1) -> float:
    if step < warmup:
        return (step + 1) / warmup
    t = (step - warmup) / max(1, steps - warmup)
    return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * min(1.0, t)))


def _param_groups_wd(named: Sequence[tuple[str, torch.nn.Parameter]], lr: float, wd: float) -> list[dict[str, Any]]:
    """open_clip's split: no weight decay on gains, biases, embeddings' 1-d params and the logit scale."""
    decay, no_decay = [], []
    for n, p in named:
        (no_decay if p.ndim < 2 or "ln" in n or "bias" in n or "logit_scale" in n else decay).append(p)
    return [{"params": decay, "lr": lr, "weight_decay": wd}, {"params": no_decay, "lr": lr, "weight_decay": 0.0}]


def _atomic_torch_save(obj: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _train_loop(
    name: str, module: torch.nn.Module, opt: torch.optim.Optimizer, step_fn: Callable[[int], dict[str, float]],
    *, steps: int, warmup: int, state_path: Path | None, ckpt_every: int, log_every: int, progress: bool,
    tag: dict[str, Any],
) -> dict[str, Any]:
    """Resumable loop over ``step_fn(step) -> metrics``; the state holds ``module`` (its trainable part is
    all that changes, but saving it whole keeps the logic simple) and the optimizer."""
    for g in opt.param_groups:
        g.setdefault("initial_lr", g["lr"])
    start, history, seconds = 0, [], 0.0
    if state_path is not None and state_path.is_file():
        state = torch.load(state_path, map_location="cpu", weights_only=False)
        if state.get("tag") == tag:
            module.load_state_dict(state["module"])
            opt.load_state_dict(state["optimizer"])
            start, history, seconds = int(state["step"]), list(state["history"]), float(state["seconds"])
            log.info("%s: resuming at step %d/%d", name, start, steps)
        else:
            log.warning("%s: training state %s was made from other inputs/settings; starting over", name, state_path)

    def save(step: int) -> None:
        if state_path is not None:
            _atomic_torch_save({"module": module.state_dict(), "optimizer": opt.state_dict(), "step": step,
                                "history": history, "seconds": seconds + time.perf_counter() - t0, "tag": tag},
                               state_path)

    t0 = time.perf_counter()
    metrics: dict[str, float] = {}
    bar = tqdm(total=steps, initial=start, desc=name, unit="step", disable=not progress, mininterval=2.0)
    for step in range(start, steps):
        factor = _lr_factor(step, steps, warmup)
        for g in opt.param_groups:
            g["lr"] = g["initial_lr"] * factor
        metrics = step_fn(step)
        bar.update(1)
        bar.set_postfix(loss=f"{metrics['loss']:.4f}")
        done = step + 1
        if done % max(1, log_every) == 0 or done == steps:
            row = {"step": done, **{k: round(float(v), 5) for k, v in metrics.items()},
                   "seconds": round(seconds + time.perf_counter() - t0, 1)}
            history.append(row)
            log.info("%s %s", name, row)
        if ckpt_every and done % ckpt_every == 0 and done < steps:
            save(done)
    bar.close()
    if start < steps:
        save(steps)
    seconds += time.perf_counter() - t0
    last = history[-1] if history else {}
    return {"steps": steps, "resumed_from": start, "seconds": seconds, "last": last, "history": history}


# --------------------------------------------------------------------------------------------- stage 1: CLIP
@dataclass
class ClipStageConfig:
    """Stage-1 (contrastive CLIP pretraining) settings.

    Attributes:
        steps: optimisation steps; batch_size: images per step.
        lr / weight_decay / warmup: AdamW with linear warm-up then cosine decay to 10%.
        p_single: share of single-object state captions (the zero-shot prompt form) among the captions.
        counterfactuals: add every caption's one-clause-flipped twin to the batch's captions.
        object_weights: how often captions name each object (``OBJECTS`` order, any positive scale); None =
            uniform (the shipped build). ``benchmarks/stage1_continue.py`` measures what weighting the small
            objects does.
        crop_share: share of each batch replaced by object-centred crops (``sample_object_crops``), each
            captioned with its object's state sentence; 0 = none (same random stream as without the option).
        crop_weights: how often the crops show each object (``OBJECTS`` order); None = uniform.
        crop_min_side: smallest crop window in render pixels (``object_crop``'s ``min_side``).
        logit_scale_max: clamp of exp(logit_scale) (CLIP: 100).
        seed: batch sampling and caption seed (the model's init seed is the build's).
        ckpt_every / log_every: training-state / history period in steps.
    """

    steps: int = 1500
    batch_size: int = 128
    lr: float = 5e-4
    weight_decay: float = 0.1
    warmup: int = 100
    p_single: float = 0.5
    counterfactuals: bool = True
    object_weights: tuple[float, ...] | None = None
    crop_share: float = 0.0
    crop_weights: tuple[float, ...] | None = None
    crop_min_side: int = 32
    logit_scale_max: float = 100.0
    seed: int = 0
    ckpt_every: int = 100
    log_every: int = 10


def _preprocess_all(encoder: FrozenEncoder, rgb: np.ndarray, chunk: int = 256) -> torch.Tensor:
    """All frames resized + normalised once (fp16 in memory, float32 per batch)."""
    out = [encoder.preprocess_rgb(rgb[i:i + chunk]).to(torch.float16) for i in range(0, len(rgb), chunk)]
    return torch.cat(out)


def _tokenize(encoder: FrozenEncoder, texts: Sequence[str]) -> torch.Tensor:
    return encoder.tokenize(list(texts))


def train_clip_stage(
    encoder: FrozenEncoder, scenes: SceneSet, cfg: ClipStageConfig, *, state_path: Path | None = None,
    progress: bool = True, tag: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train ``encoder.model`` (both towers) in place on ``scenes``; returns metrics (steps, seconds, history)."""
    model = encoder.model
    device = encoder.device
    pixels = _preprocess_all(encoder, scenes.rgb)
    states = scenes.states
    n = len(scenes)
    bsz = min(cfg.batch_size, n)
    model.train().requires_grad_(True)
    opt = torch.optim.AdamW(_param_groups_wd(list(model.named_parameters()), cfg.lr, cfg.weight_decay),
                            betas=(0.9, 0.98), eps=1e-6)
    max_log = math.log(cfg.logit_scale_max)

    n_crop = int(round(bsz * cfg.crop_share))

    def step_fn(step: int) -> dict[str, float]:
        rng = np.random.default_rng([cfg.seed, 1, step])
        idx = np.sort(rng.choice(n, bsz - n_crop, replace=False))
        caps = [scene_caption(states[i], rng, cfg.p_single, object_weights=cfg.object_weights) for i in idx]
        views, objs, crop_states, crop_caps = sample_object_crops(scenes, n_crop, rng, encoder.image_size,
                                                                  cfg.crop_weights, cfg.crop_min_side)
        caps += crop_caps
        if cfg.counterfactuals:
            caps += [c for c in (counterfactual(c, rng) for c in caps) if c is not None]
        caps = unique_captions(caps)
        pos = caption_positives(caps, states[idx], np.full(len(idx), -1))
        img_in = pixels[idx].to(device, torch.float32)
        if n_crop:
            pos = np.concatenate([pos, crop_positives(caps, objs, crop_states)])
            img_in = torch.cat([img_in, encoder.preprocess_rgb(np.stack(views)).float()])
        pos = torch.from_numpy(pos).to(device)
        img = model.encode_image(img_in)
        txt = encode_text_fast(model, _tokenize(encoder, [c.text for c in caps]))
        loss = multi_positive_contrastive_loss(img, txt, pos, model.logit_scale.exp())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        with torch.no_grad():
            model.logit_scale.clamp_(0, max_log)
        return {"loss": loss.item(), "logit_scale": model.logit_scale.exp().item(), "captions": float(len(caps))}

    return _run_stage("clip", encoder, model, opt, step_fn, cfg, state_path, progress, tag)


def _run_stage(name: str, encoder: Any, model: Any, opt: Any, step_fn: Any, cfg: Any, state_path: Any,
               progress: bool, tag: dict | None) -> Any:
    """Run a stage's ``_train_loop`` with its config's schedule; the encoder is frozen again afterwards."""
    try:
        return _train_loop(name, model, opt, step_fn, steps=cfg.steps, warmup=cfg.warmup, state_path=state_path,
                           ckpt_every=cfg.ckpt_every, log_every=cfg.log_every, progress=progress,
                           tag={"stage": name, "cfg": asdict(cfg), **(tag or {})})
    finally:
        encoder.freeze()


# ---------------------------------------------------------------------------------------- stage 2: Alpha-CLIP
@dataclass
class AlphaStageConfig:
    """Stage-2 (Alpha-CLIP tuning) settings.

    Attributes:
        steps / batch_size / warmup: as in stage 1.
        lr: learning rate of ``conv1_alpha`` (zero-initialised); rest_scale: the rest of the visual tower gets
            ``lr * rest_scale`` (the official recipe's structure, 4e-5 and 0.01x there for a pretrained ViT and
            a far longer schedule; ours are larger for a few thousand steps).
        p_whole: share of whole-image samples (all-ones mask, scene caption); the rest are region samples.
        p_single: single-object state captions among the whole-image captions (as in stage 1).
        min_pixels_at_128: objects with fewer mask pixels (scaled from a 128x128 frame) are not used as regions.
        counterfactuals: add the one-clause-flipped twin of every stated caption.
    """

    steps: int = 600
    batch_size: int = 128
    lr: float = 5e-4
    rest_scale: float = 0.1
    weight_decay: float = 0.05
    warmup: int = 50
    p_whole: float = 0.3
    p_single: float = 0.5
    min_pixels_at_128: int = 8
    counterfactuals: bool = True
    seed: int = 0
    ckpt_every: int = 100
    log_every: int = 10


class TextCache:
    """Features of a frozen text tower, by string (encoded on first use)."""

    def __init__(self, encoder: FrozenEncoder) -> None:
        self.encoder = encoder
        self.features: dict[str, torch.Tensor] = {}

    def __call__(self, texts: Sequence[str]) -> torch.Tensor:
        missing = [t for t in dict.fromkeys(texts) if t not in self.features]
        if missing:
            with torch.no_grad():
                f = encode_text_fast(self.encoder.model, _tokenize(self.encoder, missing)).float()
            self.features.update(zip(missing, f))
        return torch.stack([self.features[t] for t in texts])


def sample_regions(states: np.ndarray, pixel_counts: np.ndarray, rng: np.random.Generator, p_whole: float,
                   min_pixels: int) -> np.ndarray:
    """Per image: an object index whose mask has >= min_pixels pixels, or -1 (whole image)."""
    out = np.full(len(states), -1)
    for j in range(len(states)):
        ok = np.flatnonzero(pixel_counts[j] >= min_pixels)
        if len(ok) and rng.random() >= p_whole:
            out[j] = int(ok[int(rng.integers(len(ok)))])
    return out


def train_alpha_stage(
    encoder: AlphaCLIPEncoder, scenes: SceneSet, cfg: AlphaStageConfig, *, state_path: Path | None = None,
    progress: bool = True, tag: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Tune ``encoder``'s visual tower (conv1_alpha + the rest at a lower lr) in place; text tower frozen."""
    model = encoder.model
    device = encoder.device
    pixels = _preprocess_all(encoder, scenes.rgb)
    size = scenes.rgb.shape[1]
    counts = np.stack([object_masks(scenes.bits, k).reshape(len(scenes), -1).sum(1) for k in range(len(OBJECTS))], 1)
    min_px = min_mask_pixels(size, cfg.min_pixels_at_128)
    n = len(scenes)
    bsz = min(cfg.batch_size, n)
    model.requires_grad_(False)
    groups = alpha_finetune_param_groups(encoder, lr=cfg.lr, rest_scale=cfg.rest_scale)
    for g in groups:
        g["weight_decay"] = 0.0 if g["name"] == "conv1_alpha" else cfg.weight_decay
    opt = torch.optim.AdamW(groups, betas=(0.9, 0.98), eps=1e-6)
    model.visual.train()
    text = TextCache(encoder)
    scale = model.logit_scale.exp().detach()

    def step_fn(step: int) -> dict[str, float]:
        rng = np.random.default_rng([cfg.seed, 2, step])
        idx = np.sort(rng.choice(n, bsz, replace=False))
        st = scenes.states[idx]
        regions = sample_regions(st, counts[idx], rng, cfg.p_whole, min_px)
        caps = [scene_caption(st[j], rng, cfg.p_single) if r < 0 else region_caption(int(r), bool(st[j, r]), rng)
                for j, r in enumerate(regions)]
        if cfg.counterfactuals:
            caps += [c for c in (counterfactual(c, rng) for c in caps) if c is not None]
        caps = unique_captions(caps)
        texts, pos_np = merge_caption_columns(caps, caption_positives(caps, st, regions))
        pos = torch.from_numpy(pos_np).to(device)
        masks = np.ones((bsz, size, size), np.uint8)
        for j, r in enumerate(regions):
            if r >= 0:
                masks[j] = object_masks(scenes.bits[idx[j]], int(r))
        alpha = encoder.preprocess_mask(masks, bsz).float()
        img = model.visual(pixels[idx].to(device, torch.float32), alpha)
        loss = multi_positive_contrastive_loss(img, text(texts), pos, scale)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_([p for g in groups for p in g["params"]], 1.0)
        opt.step()
        return {"loss": loss.item(), "regions": float((regions >= 0).mean()), "captions": float(len(caps)),
                "alpha_norm": model.visual.conv1_alpha.weight.norm().item()}

    return _run_stage("alpha", encoder, model, opt, step_fn, cfg, state_path, progress, tag)


# ------------------------------------------------------------------------------------- stage 3: Robotic-CLIP
@dataclass
class RoboticStageConfig:
    """Stage-3 (Robotic-CLIP adapter) settings; the loss and loop are :func:`train_adapter`'s.

    Attributes:
        steps: optimisation steps; each batch holds 2 x (number of actions) pairs (see :class:`ClipPairStream`).
        lr / weight_decay / tau / eps / lam / grad_clip: :class:`AdapterTrainConfig` fields (lam 0.1: paper).
        use_triplet: False trains the ablation without the triplet term.
        p_first: probability that a pair's earlier frame is the clip's first one (the deployment-time choice:
            the episode's first frame and the current one).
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
    substitution: str = "replace"
    seed: int = 0
    ckpt_every: int = 250
    log_every: int = 10

    def adapter_config(self, progress: bool) -> AdapterTrainConfig:
        return AdapterTrainConfig(lr=self.lr, weight_decay=self.weight_decay, steps=self.steps, tau=self.tau,
                                  eps=self.eps, lam=self.lam, use_triplet=self.use_triplet, grad_clip=self.grad_clip,
                                  seed=self.seed, log_every=self.log_every, ckpt_every=self.ckpt_every,
                                  progress=progress)


@dataclass
class ClipPairStream:
    """Deterministic, restartable stream of :class:`AdapterBatch` from action clips.

    Batch ``s`` (``default_rng([seed, 3, s])``) holds, for every action present, one random clip forward
    (frames t1 < t2, forward instruction) and one random clip time-reversed (the clip's frames in reverse
    order, t1 < t2 in reversed time, reverse instruction): 2 x actions pairs with distinct instructions.
    With probability ``p_first`` t1 is the first frame (of the direction's time)."""

    clips: ClipSet
    steps: int
    seed: int = 0
    p_first: float = 0.5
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
        return AdapterBatch(self.clips.rgb[c, t1], self.clips.mask[c, t1], self.clips.rgb[c, t2],
                            self.clips.mask[c, t2], [x[3] for x in p])

    def __iter__(self) -> Iterator[AdapterBatch]:
        for s in range(self.steps):
            yield self.batch(s)


def train_robotic_stage(
    encoder: RoboticCLIP, clips: ClipSet, cfg: RoboticStageConfig, *, checkpoint_path: Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Train ``encoder.adapter`` in place with :func:`train_adapter` (resumable from ``checkpoint_path``)."""
    stream = ClipPairStream(clips, cfg.steps, cfg.seed, cfg.p_first)
    metrics = train_adapter(encoder, stream, cfg.adapter_config(progress), device=encoder.device,
                            checkpoint_path=checkpoint_path)
    hist = metrics.get("history", [])
    for row in hist[-1:]:
        log.info("robotic%s %s", "" if cfg.use_triplet else "-notriplet", row)
    return metrics


# ------------------------------------------------------------------------------- prompt substitution variants
SUBSTITUTIONS = ("replace", "add")


def substitution_supported() -> bool:
    """Whether the encoder code knows substitution modes (an ``AdapterConfig.substitution`` field)."""
    return "substitution" in {f.name for f in dataclasses.fields(AdapterConfig)}


def resolve_substitution(mode: str) -> str:
    """``mode`` if it is a known substitution, else a ValueError naming the valid ones."""
    if mode not in SUBSTITUTIONS:
        raise ValueError(f"substitution must be one of {', '.join(SUBSTITUTIONS)}, got {mode!r}")
    return mode


class AdditiveSubstitutionRoboticCLIP(RoboticCLIP):
    """EXPERIMENTAL stand-in for ``AdapterConfig(substitution="add")`` where the encoder code lacks it:
    ``e' = e + m * (s(I_t1) + s(I_t2)) / 2``. With the paper's replacement, the forward and reverse instruction
    of an object ("open microwave" / "close microwave") become the same prompt once their (equally long) action
    tokens are replaced, and the mean over the two frames makes it independent of their order, so neither the
    direction nor the instruction can be told apart; keeping the verb's embedding removes both limits."""

    def text_features_from_frame_embeddings(self, texts: Sequence[str], s_a: torch.Tensor, s_b: torch.Tensor) -> torch.Tensor:
        tokens, mask = self.tokenize_with_actions(texts)
        embeds = self.model.token_embedding(tokens)
        embeds = embeds + ((s_a + s_b) / 2).to(embeds.dtype).unsqueeze(1) * mask.to(embeds.dtype).unsqueeze(-1)
        return F.normalize(text_features_from_embeddings(self.model, embeds, tokens).float(), dim=-1)


def as_additive(encoder: RoboticCLIP) -> RoboticCLIP:
    """Switch a RoboticCLIP instance to the experimental additive substitution (in place)."""
    encoder.__class__ = AdditiveSubstitutionRoboticCLIP
    return encoder
