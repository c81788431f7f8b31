"""Do object-centred crops break CLIP-mini's stuck point on the light switch and the stove knob? An experiment on
top of the shipped CLIP-mini (nothing shipped changes).

``results/encoders.md`` (Gate 1) found the text tower mapping every light/stove sentence to one point and the
image features blind to both states; more steps, weighted captions or a fixed camera did not move it
(``stage1_continue.py``). Here a quarter of every stage-1 batch is replaced by crops centred on one object
(window 3x the object's mask box, at least 32 px of the 128 px render, resized to the model input), captioned
with that object's state sentence ``state_caption(k, s)`` plus its counterfactual. In a crop the switch fills
several patches, so the two states look different, which gives the text tower a reason to separate them.

A crop of object k is a positive of exactly the captions whose clauses are all about k and true of it; the
whole images keep the build's captions and positives. Measured as in ``stage1_continue.py``: Gate 1 and the
feature probe on the held-out canonical scenes (whole images, no crops), and the text tower's cos(on, off).

    python benchmarks/stage1_crops.py --steps 400      # ~8 min on 2 idle cores
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stage1_continue import measure  # noqa: E402
from state_probe import PER_SHARD, scenes, text_side  # noqa: E402

from rclip_policy.encoders import build_encoder  # noqa: E402
from rclip_policy.pretrain.data import SIZES  # noqa: E402
from rclip_policy.pretrain.objects import OBJECTS  # noqa: E402
from rclip_policy.pretrain.scenes import SceneRecipe, state_caption  # noqa: E402
from rclip_policy.pretrain.train import (  # noqa: E402
    Caption, _lr_factor, _param_groups_wd, caption_positives, counterfactual, encode_text_fast,
    multi_positive_contrastive_loss, object_masks, scene_caption, unique_captions)


def crop(rgb: np.ndarray, mask: np.ndarray, rng: np.random.Generator, size: int) -> np.ndarray | None:
    """A square window around the mask's box (3x its size, >= 32 px, centre jittered), resized to ``size``."""
    ys, xs = np.nonzero(mask)
    if len(ys) < 8:
        return None
    side = int(min(rgb.shape[0], max(32, 3 * max(np.ptp(ys), np.ptp(xs)) + 3)))
    cy, cx = (ys.min() + ys.max()) / 2 + rng.uniform(-side / 8, side / 8), (xs.min() + xs.max()) / 2 + rng.uniform(-side / 8, side / 8)
    y0 = int(np.clip(round(cy - side / 2), 0, rgb.shape[0] - side))
    x0 = int(np.clip(round(cx - side / 2), 0, rgb.shape[1] - side))
    x = torch.from_numpy(np.ascontiguousarray(rgb[y0:y0 + side, x0:x0 + side])).permute(2, 0, 1)[None].float()
    return F.interpolate(x, size=(size, size), mode="bicubic", antialias=True, align_corners=False).clamp(0, 255)[0].permute(1, 2, 0).round().byte().numpy()


def crop_positives(captions: list[Caption], objs: list[int], states: np.ndarray) -> np.ndarray:
    """(n_crops, U): crop j (object objs[j], scene states[j]) satisfies caption i iff every clause is about
    objs[j] and true."""
    pos = np.zeros((len(objs), len(captions)), bool)
    for i, c in enumerate(captions):
        for j, k in enumerate(objs):
            pos[j, i] = bool(c.clauses) and all(o == k and s is not None and bool(states[j, k]) == s for o, s in c.clauses)
    return pos


def train(enc, data, steps: int, lr: float, warmup: int, crop_share: float, seed: int) -> float:
    model, size = enc.model, enc.image_size
    pixels = torch.cat([enc.preprocess_rgb(data.rgb[i:i + 256]).half() for i in range(0, len(data), 256)])
    model.train().requires_grad_(True)
    opt = torch.optim.AdamW(_param_groups_wd(list(model.named_parameters()), lr, 0.1), betas=(0.9, 0.98), eps=1e-6)
    n_crop = int(round(128 * crop_share))
    loss = float("nan")
    for step in range(steps):
        for g in opt.param_groups:
            g["lr"] = lr * _lr_factor(step, steps, warmup)
        rng = np.random.default_rng([seed, 7, step])
        idx = np.sort(rng.choice(len(data), 128 - n_crop, replace=False))
        caps = [scene_caption(data.states[i], rng) for i in idx]
        crops, objs, cst = [], [], []
        while len(crops) < n_crop:
            j, k = int(rng.integers(len(data))), int(rng.integers(len(OBJECTS)))
            c = crop(data.rgb[j], object_masks(data.bits[j], k), rng, size)
            if c is not None:
                crops.append(c), objs.append(k), cst.append(data.states[j])
                caps.append(Caption(state_caption(k, bool(data.states[j, k])), ((k, bool(data.states[j, k])),)))
        caps += [c for c in (counterfactual(c, rng) for c in caps) if c is not None]
        caps = unique_captions(caps)
        pos = np.concatenate([caption_positives(caps, data.states[idx], np.full(len(idx), -1)),
                              crop_positives(caps, objs, np.stack(cst))])
        img_in = torch.cat([pixels[idx].float(), enc.preprocess_rgb(np.stack(crops)).float()])
        img = model.encode_image(img_in)
        txt = encode_text_fast(model, enc.tokenize([c.text for c in caps]))
        out = multi_positive_contrastive_loss(img, txt, torch.from_numpy(pos), model.logit_scale.exp())
        opt.zero_grad(set_to_none=True)
        out.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        with torch.no_grad():
            model.logit_scale.clamp_(0, math.log(100.0))
        loss = out.item()
        if step % 50 == 0:
            print(f"step {step} loss {loss:.3f}", flush=True)
    enc.freeze()
    return loss


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--warmup", type=int, default=40)
    ap.add_argument("--crop-share", type=float, default=0.25, help="share of each batch of 128 that is crops")
    ap.add_argument("--root", type=Path, default=Path("cache/pretrain"))
    args = ap.parse_args()
    s = SIZES["full"]
    recipe = SceneRecipe(image_size=s.image_size)
    canon = replace(recipe, canonical=True)
    data = scenes("scenes", recipe, s.scenes_per_shard, s.scene_shards, 1, args.root)
    test = scenes("scenes-heldout", canon, s.heldout_scenes_per_shard, s.heldout_scene_shards, 2, args.root)
    probe_train = scenes("probe-canonical", canon, PER_SHARD, 10, 21, args.root)
    torch.manual_seed(0)
    enc = build_encoder("clip")
    t0 = time.perf_counter()
    last = train(enc, data, args.steps, args.lr, args.warmup, args.crop_share, seed=1)
    r = measure(enc, probe_train, test)
    names = [o.name for o in OBJECTS]
    print(f"\n+{args.steps} steps with {args.crop_share:.0%} object crops: {time.perf_counter() - t0:.0f} s, "
          f"last loss {last:.3f}")
    for kind in ("zero-shot", "probe"):
        print(f"{kind}: " + ", ".join(f"{n} {r[kind][n]:.1f}" for n in names))
    print(text_side(enc))


if __name__ == "__main__":
    main()
