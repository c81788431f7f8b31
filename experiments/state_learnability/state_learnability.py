"""Can the CLIP-mini image tower learn the light switch / stove knob state at all? A supervised check.

Trains a fresh ``RCLIP-Mini`` image tower plus a linear head with binary cross-entropy on one object's state,
from whole training renders or from object-centred crops (``sample_object_crops``), and prints the accuracy on
200 held-out canonical views every 50 steps. This separates "the signal is not learnable from these images" from
"the contrastive loss does not find it" (``results/encoders.md``, Gate 1).

    python experiments/state_learnability/state_learnability.py --object light --view full --jitter 1  # session-2 data
    python experiments/state_learnability/state_learnability.py --object light --view full --jitter 0  # fixed camera
    python experiments/state_learnability/state_learnability.py --object light --view crop --jitter 1  # tight crops

The training scenes are the build's (6,000, seed 1) at the given camera jitter: rendered into ``--root`` when
missing (~7 min on one process).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from rclip_policy.encoders import build_encoder
from rclip_policy.pretrain.crops import sample_object_crops
from rclip_policy.pretrain.data import SIZES, render_scenes
from rclip_policy.pretrain.datasets import SceneSet
from rclip_policy.pretrain.objects import OBJECTS, object_index
from rclip_policy.pretrain.scenes import SceneRecipe


def views(ss: SceneSet, k: int, view: str, rng: np.random.Generator, n: int, size: int,
          min_side: int) -> tuple[np.ndarray, np.ndarray]:
    """n (image, state-of-object-k) pairs: whole renders or crops around object k."""
    if view == "full":
        idx = rng.choice(len(ss), n, replace=False)
        return ss.rgb[idx], ss.states[idx, k]
    weights = np.eye(len(OBJECTS))[k]
    imgs, _, rows, _ = sample_object_crops(ss, n, rng, size, weights, min_side)
    return np.stack(imgs), rows[:, k]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="light", help=", ".join(o.name for o in OBJECTS))
    ap.add_argument("--view", choices=("full", "crop"), default="full")
    ap.add_argument("--jitter", type=float, default=1.0, help="camera jitter of the training scenes")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--min-side", type=int, default=16, help="crop window floor (render px)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--root", type=Path, default=Path("cache/pretrain"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    k = object_index(args.object)
    s = SIZES["full"]
    recipe = SceneRecipe(image_size=s.image_size)
    train = SceneSet.load(render_scenes("scenes", replace(recipe, camera_jitter=args.jitter), s.scenes_per_shard,
                                        s.scene_shards, 1, args.root))
    test = SceneSet.load(render_scenes("scenes-heldout", replace(recipe, canonical=True), s.heldout_scenes_per_shard,
                                       s.heldout_scene_shards, 2, args.root))
    enc = build_encoder("clip", weights="random:RCLIP-Mini", seed=0)
    tower = enc.model.visual.train().requires_grad_(True)
    head = torch.nn.Linear(enc.encode_image(test.rgb[:1]).shape[-1], 1)
    opt = torch.optim.AdamW([*tower.parameters(), *head.parameters()], lr=args.lr, weight_decay=0.05)
    x_te, y_te = views(test, k, args.view, np.random.default_rng(123), 200, enc.image_size, args.min_side)
    x_te, y_te = enc.preprocess_rgb(x_te).float(), torch.from_numpy(y_te)
    chance = 100 * max(y_te.float().mean().item(), 1 - y_te.float().mean().item())
    print(f"{args.object}, {args.view} views, training jitter {args.jitter:g}; held-out majority {chance:.1f}%")
    t0 = time.perf_counter()
    for step in range(args.steps):
        x, y = views(train, k, args.view, np.random.default_rng([7, step]), args.batch, enc.image_size, args.min_side)
        logit = head(tower(enc.preprocess_rgb(x).float())).squeeze(-1)
        loss = F.binary_cross_entropy_with_logits(logit, torch.from_numpy(y).float())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if (step + 1) % 50 == 0:
            tower.eval()
            with torch.no_grad():
                acc = ((head(tower(x_te)).squeeze(-1) > 0) == y_te).float().mean().item()
            tower.train()
            print(f"step {step + 1}: loss {loss.item():.3f}, held-out accuracy {100 * acc:.1f}% "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
