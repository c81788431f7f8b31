"""Is an object's state in the pixels, in the frozen image features, or neither? A linear-probe diagnostic.

Gate 1 (``results/encoders.md``) finds CLIP-mini's zero-shot state recognition at chance for the light switch and
the stove knob, and 100% for the five larger objects. Two explanations predict different things here:

* the state is lost before the model sees it (the 128 px render is resized to the 96 px model input), so a
  linear probe on the 96 px pixels fails too;
* the state survives into the image features, but the image-text alignment never learnt it, so a linear probe
  on the frozen image features succeeds where the zero-shot caption test fails.

It first prints the text tower's side: how far apart it puts an object's two state captions.

A third row set locates the loss inside the tower: the same probe on CLIP-mini's patch tokens after each
transformer block and on its class token (the pooled output before the projection).

The probe is ridge regression on +-1 labels (dual form, standardised inputs), trained on freshly rendered scenes
(``--train canonical``: the held-out kitchen's distribution, unseen seeds; ``random``: the encoders' training
distribution) and tested on the gate's own held-out canonical scenes (same content key as the build's). Figures
are accuracies on those held-out scenes, per object; chance is the majority state's share (~50%).

    python experiments/state_probe/state_probe.py                  # ~8 min beside two sweeps (rendering ~4 of it)
    python experiments/state_probe/state_probe.py --train-scenes 300 --train canonical   # quicker, noisier

The probe itself (``ridge_probe``) and the text-tower report are in ``rclip_policy.pretrain.probes``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from rclip_policy.encoders import build_encoder
from rclip_policy.pretrain.data import SIZES, render_scenes
from rclip_policy.pretrain.datasets import SceneSet, object_masks
from rclip_policy.pretrain.gates import encode_images
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.probes import resized_pixels, ridge_probe, text_state_report, vit_block_tokens
from rclip_policy.pretrain.scenes import SceneRecipe

PER_SHARD = 100


def probe_rows(train: SceneSet, test: SceneSet, lam: float) -> dict[str, dict[str, float]]:
    """Per-object held-out accuracy for each input kind (pixels at two sizes, frozen encoder features)."""
    rows: dict[str, dict[str, float]] = {}

    def add(label: str, x_tr: np.ndarray, x_te: np.ndarray, k: int) -> None:
        pred = ridge_probe(x_tr, train.states[:, k], x_te, lam)
        rows.setdefault(label, {})[OBJECTS[k].name] = float((pred == test.states[:, k]).mean())

    inputs = {"pixels 128 px (render)": (resized_pixels(train.rgb, 128), resized_pixels(test.rgb, 128)),
              "pixels 96 px (model input)": (resized_pixels(train.rgb, 96), resized_pixels(test.rgb, 96))}
    torch.manual_seed(0)
    clip, alpha = build_encoder("clip"), build_encoder("alpha")
    tok_tr, tok_te = vit_block_tokens(clip, train.rgb), vit_block_tokens(clip, test.rgb)
    inputs.update({f"CLIP-mini {k}": (tok_tr[k], tok_te[k]) for k in tok_tr})
    inputs["CLIP-mini features"] = (encode_images(clip, train.rgb).numpy(), encode_images(clip, test.rgb).numpy())
    inputs["Alpha-CLIP-mini features, whole-image mask"] = (encode_images(alpha, train.rgb).numpy(),
                                                            encode_images(alpha, test.rgb).numpy())
    for label, (x_tr, x_te) in inputs.items():
        for k in range(len(OBJECTS)):
            add(label, x_tr.astype(np.float64), x_te.astype(np.float64), k)
    for k in range(len(OBJECTS)):  # the object's own mask: what Alpha-CLIP's region input adds
        f_tr = encode_images(alpha, train.rgb, object_masks(train.bits, k)).numpy()
        f_te = encode_images(alpha, test.rgb, object_masks(test.bits, k)).numpy()
        add("Alpha-CLIP-mini features, object mask", f_tr.astype(np.float64), f_te.astype(np.float64), k)
    rows["majority state (chance)"] = {o.name: float(max(test.states[:, k].mean(), 1 - test.states[:, k].mean()))
                                       for k, o in enumerate(OBJECTS)}
    return rows


def markdown(rows: dict[str, dict[str, float]], title: str) -> str:
    names = [o.name for o in OBJECTS]
    out = [f"| {title} | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    out += [f"| {label} | " + " | ".join(f"{100 * r[n]:.1f}" for n in names) + " |" for label, r in rows.items()]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train-scenes", type=int, default=1000, help="probe training scenes (rendered, cached)")
    ap.add_argument("--train", default="canonical,random", help="probe training distributions, comma-separated")
    ap.add_argument("--lam", type=float, default=1e-2, help="ridge penalty per input dimension")
    ap.add_argument("--root", type=Path, default=Path("cache/pretrain"),
                    help="render cache folder (the build's, so its held-out scenes are reused)")
    args = ap.parse_args()
    print(text_state_report(build_encoder("clip")) + "\n")
    s = SIZES["full"]
    scene = SceneRecipe(image_size=s.image_size)
    canon = replace(scene, canonical=True)
    test = SceneSet.load(render_scenes("scenes-heldout", canon, s.heldout_scenes_per_shard, s.heldout_scene_shards, 2,
                                       args.root))
    recipes = {"canonical": (canon, 21), "random": (scene, 22)}  # seeds unused by the build (1-4)
    for name in args.train.split(","):
        recipe, seed = recipes[name]
        shards = max(1, -(-args.train_scenes // PER_SHARD))
        train = SceneSet.load(render_scenes(f"probe-{name}", recipe, PER_SHARD, shards, seed, args.root))
        rows = probe_rows(train, test, args.lam)
        print(f"\nLinear probe trained on {len(train)} {name} scenes, tested on {len(test)} held-out canonical "
              f"scenes (accuracy %, lam {args.lam:g}):\n")
        print(markdown(rows, f"probe input (train: {name})"))


if __name__ == "__main__":
    main()
