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

    python benchmarks/state_probe.py                       # ~8 min beside two sweeps (rendering ~4 of it)
    python benchmarks/state_probe.py --train-scenes 300 --train canonical   # quicker, noisier
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from rclip_policy.encoders import build_encoder
from rclip_policy.pretrain.cache import build_shards
from rclip_policy.pretrain.data import SIZES
from rclip_policy.pretrain.gates import encode_images
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.scenes import SceneRecipe, scene_shard_maker, state_caption
from rclip_policy.pretrain.train import SceneSet, object_masks

PER_SHARD = 100


def scenes(kind: str, recipe: SceneRecipe, per_shard: int, shards: int, seed: int, root: Path) -> SceneSet:
    """Render (or reuse) a scene dataset under the build's key scheme (``rclip_policy.pretrain.data``), so the
    build's own datasets are found by their kind, recipe and seed."""
    folder = build_shards(kind, {**asdict(recipe), "n": per_shard, "seed": seed}, shards,
                          scene_shard_maker(recipe, per_shard), root)
    return SceneSet.load(folder)


def ridge_probe(x_tr: np.ndarray, y_tr: np.ndarray, x_te: np.ndarray, lam: float) -> np.ndarray:
    """Predicted {0,1} labels of ``x_te`` from ridge regression on +-1 targets (dual form: n x n system)."""
    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-6
    a, b = (x_tr - mu) / sd, (x_te - mu) / sd
    t = 2.0 * y_tr.astype(np.float64) - 1.0
    k = a @ a.T
    alpha = np.linalg.solve(k + lam * a.shape[1] * np.eye(len(a)), t - t.mean())
    return ((b @ a.T) @ alpha + t.mean()) > 0


def pixels(rgb: np.ndarray, size: int) -> np.ndarray:
    """Frames resized as the encoders do (bicubic, antialiased), flattened to float64."""
    x = torch.from_numpy(rgb).permute(0, 3, 1, 2).float() / 255.0
    if x.shape[-1] != size:
        x = F.interpolate(x, size=(size, size), mode="bicubic", antialias=True, align_corners=False).clamp(0, 1)
    return x.flatten(1).numpy().astype(np.float64)


def vit_tokens(encoder, rgb: np.ndarray, batch: int = 100) -> dict[str, np.ndarray]:
    """The image tower's tokens after each transformer block: (N, 64 patch tokens x width) flattened, and the
    class token after the last block (before ``ln_post`` and the projection), via forward hooks."""
    visual = encoder.model.visual
    out: dict[int, list[torch.Tensor]] = {}
    hooks = [blk.register_forward_hook(lambda m, i, o, j=j: out.setdefault(j, []).append(o.detach()))
             for j, blk in enumerate(visual.transformer.resblocks)]
    try:
        encode_images(encoder, rgb, batch=batch)
    finally:
        for h in hooks:
            h.remove()
    rows: dict[str, np.ndarray] = {}
    for j, parts in out.items():
        x = torch.cat(parts if getattr(visual.transformer, "batch_first", True)
                      else [p.transpose(0, 1) for p in parts])  # (N, 1 + patches, width)
        rows[f"CLIP-mini patch tokens after block {j + 1}"] = x[:, 1:].flatten(1).numpy()
        if j == len(out) - 1:
            rows[f"CLIP-mini class token after block {j + 1}"] = x[:, 0].numpy()
    return rows


def probe_rows(train: SceneSet, test: SceneSet, lam: float) -> dict[str, dict[str, float]]:
    """Per-object held-out accuracy for each input kind (pixels at two sizes, frozen encoder features)."""
    rows: dict[str, dict[str, float]] = {}

    def add(label: str, x_tr: np.ndarray, x_te: np.ndarray, k: int) -> None:
        pred = ridge_probe(x_tr, train.states[:, k], x_te, lam)
        rows.setdefault(label, {})[OBJECTS[k].name] = float((pred == test.states[:, k]).mean())

    inputs = {"pixels 128 px (render)": (pixels(train.rgb, 128), pixels(test.rgb, 128)),
              "pixels 96 px (model input)": (pixels(train.rgb, 96), pixels(test.rgb, 96))}
    torch.manual_seed(0)
    clip, alpha = build_encoder("clip"), build_encoder("alpha")
    tok_tr, tok_te = vit_tokens(clip, train.rgb), vit_tokens(clip, test.rgb)
    inputs.update({k: (tok_tr[k], tok_te[k]) for k in tok_tr})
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


def text_side(encoder) -> str:
    """The text tower's half of the story: cos(true, false state caption) per object, and cos between the
    objects' name prompts ("a photo of the X", Gate 2's) of the light, the stove and the microwave."""
    rows = ["| text tower (CLIP-mini) | " + " | ".join(o.name for o in OBJECTS) + " |", "|---|" + "---|" * len(OBJECTS)]
    cos = []
    for k in range(len(OBJECTS)):
        t = encoder.encode_text([state_caption(k, True), state_caption(k, False)])
        cos.append(float(t[0] @ t[1]))
    rows.append("| cos(state_caption(k, True), state_caption(k, False)) | " + " | ".join(f"{c:+.4f}" for c in cos) + " |")
    names = ["light", "stove", "microwave"]
    t = encoder.encode_text([f"a photo of the {n}" for n in names])
    pairs = ", ".join(f"{names[i]}-{names[j]} {float(t[i] @ t[j]):+.4f}" for i in range(3) for j in range(i + 1, 3))
    return "\n".join(rows) + f"\n\ncos between name prompts \"a photo of the X\": {pairs}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train-scenes", type=int, default=1000, help="probe training scenes (rendered, cached)")
    ap.add_argument("--train", default="canonical,random", help="probe training distributions, comma-separated")
    ap.add_argument("--lam", type=float, default=1e-2, help="ridge penalty per input dimension")
    ap.add_argument("--root", type=Path, default=Path("cache/pretrain"),
                    help="render cache folder (the build's, so its held-out scenes are reused)")
    args = ap.parse_args()
    print(text_side(build_encoder("clip")) + "\n")
    s = SIZES["full"]
    scene = SceneRecipe(image_size=s.image_size)
    canon = replace(scene, canonical=True)
    test = scenes("scenes-heldout", canon, s.heldout_scenes_per_shard, s.heldout_scene_shards, 2, args.root)
    recipes = {"canonical": (canon, 21), "random": (scene, 22)}  # seeds unused by the build (1-4)
    for name in args.train.split(","):
        recipe, seed = recipes[name]
        train = scenes(f"probe-{name}", recipe, PER_SHARD, max(1, -(-args.train_scenes // PER_SHARD)), seed,
                       args.root)
        rows = probe_rows(train, test, args.lam)
        print(f"\nLinear probe trained on {len(train)} {name} scenes, tested on {len(test)} held-out canonical "
              f"scenes (accuracy %, lam {args.lam:g}):\n")
        print(markdown(rows, f"probe input (train: {name})"))


if __name__ == "__main__":
    main()
