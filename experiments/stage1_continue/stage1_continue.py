"""Does more stage-1 training, or captions that name the small objects more often, teach CLIP-mini the light
switch and the stove knob? An experiment on top of the shipped CLIP-mini (nothing shipped changes).

The figures in ``results/encoders.md`` (Gate 1, "More training does not fix it") were measured on the session-2
build (weights of commit a2822d1, trained at camera jitter 1 without crops); the build shipped since then is
trained at jitter 0 with crops and reads both states (Gate 1 of the session-7 build: light 97.8%, stove 93.5%).

``experiments/state_probe`` showed that the two states survive the resize to the 96 px model input (a linear
probe on those pixels reads them at 94% / 86%) but not the image tower (its features: chance). Gate 1 is at chance
for both. This script continues stage 1 (``train_clip_stage``, same loss, counterfactual captions and data as
the build) from the shipped weights, in two variants with the same steps and schedule:

* ``uniform``: captions name objects uniformly, as in the build (the control: is it only a matter of steps?);
* ``weighted``: ``ClipStageConfig.object_weights`` makes captions name the given objects more often.

``--camera-jitter 0`` trains on scenes rendered without camera jitter (the benchmark's camera is fixed; the
session-2 build jittered it), everything else randomised as in the build. ``--crop-share 0.25`` replaces a quarter of each
batch by object-centred crops captioned with the object's state (``ClipStageConfig.crop_share``), so the switch
and the knob fill several patches. After each variant the text tower's cos(on, off) is printed as well.

Each result is measured on the gate's held-out canonical scenes: zero-shot state recognition (Gate 1) and the
linear probe on the image features (trained on ``state_probe``'s canonical probe scenes).

    python experiments/stage1_continue/stage1_continue.py --steps 400   # needs the build's 6,000 training
                                                                        # scenes: rendered into cache/pretrain
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from rclip_policy.encoders import build_encoder
from rclip_policy.pretrain.data import SIZES, render_scenes
from rclip_policy.pretrain.datasets import SceneSet
from rclip_policy.pretrain.gates import encode_images, zero_shot_state_gate
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.probes import ridge_probe, text_state_report
from rclip_policy.pretrain.scenes import SceneRecipe
from rclip_policy.pretrain.stage1_clip import ClipStageConfig, train_clip_stage

PROBE_PER_SHARD = 100  # experiments/state_probe's probe scenes: 10 shards of 100, seed 21


def measure(enc, probe_train: SceneSet, test: SceneSet) -> dict[str, dict[str, float]]:
    """Gate 1 per object and the feature probe per object, in %."""
    zs = zero_shot_state_gate(enc, test)["per_object"]
    f_tr, f_te = encode_images(enc, probe_train.rgb).numpy(), encode_images(enc, test.rgb).numpy()
    probe = {o.name: float((ridge_probe(f_tr.astype(np.float64), probe_train.states[:, k], f_te.astype(np.float64),
                                        1e-2) == test.states[:, k]).mean()) for k, o in enumerate(OBJECTS)}
    return {"zero-shot": {k: 100 * v for k, v in zs.items()}, "probe": {k: 100 * v for k, v in probe.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400, help="extra stage-1 steps per variant")
    ap.add_argument("--lr", type=float, default=2e-4, help="peak lr (warm-up, cosine to 10%%)")
    ap.add_argument("--warmup", type=int, default=40)
    ap.add_argument("--variants", default="weighted,uniform", help="comma-separated: weighted, uniform")
    ap.add_argument("--weights", default="1,1,1,1,4,4,1", help="object_weights of 'weighted' (OBJECTS order: "
                    + ", ".join(o.name for o in OBJECTS) + ")")
    ap.add_argument("--camera-jitter", type=float, default=1.0,
                    help="SceneRecipe.camera_jitter of the training scenes (1 = the session-2 build's)")
    ap.add_argument("--crop-share", type=float, default=0.0, help="ClipStageConfig.crop_share (0 = none)")
    ap.add_argument("--root", type=Path, default=Path("cache/pretrain"), help="render cache (the build's)")
    ap.add_argument("--work", type=Path, default=Path("cache/stage1_continue"), help="resumable training states")
    args = ap.parse_args()
    s = SIZES["full"]
    recipe = SceneRecipe(image_size=s.image_size)
    canon = replace(recipe, canonical=True)
    train = SceneSet.load(render_scenes("scenes", replace(recipe, camera_jitter=args.camera_jitter),
                                        s.scenes_per_shard, s.scene_shards, 1, args.root))  # the build's, if there
    test = SceneSet.load(render_scenes("scenes-heldout", canon, s.heldout_scenes_per_shard, s.heldout_scene_shards, 2,
                                       args.root))
    probe_train = SceneSet.load(render_scenes("probe-canonical", canon, PROBE_PER_SHARD, 10, 21, args.root))
    weights = tuple(float(w) for w in args.weights.split(","))
    if len(weights) != len(OBJECTS):
        raise SystemExit(f"--weights needs {len(OBJECTS)} values, got {len(weights)}")
    results = {"shipped CLIP-mini": measure(build_encoder("clip"), probe_train, test)}
    for variant in args.variants.split(","):
        if variant not in ("weighted", "uniform"):
            raise SystemExit(f"unknown variant {variant!r}: weighted, uniform")
        torch.manual_seed(0)
        enc = build_encoder("clip")
        cfg = ClipStageConfig(steps=args.steps, lr=args.lr, warmup=args.warmup, seed=1, crop_share=args.crop_share,
                              object_weights=weights if variant == "weighted" else None)
        t0 = time.perf_counter()
        state = args.work / f"{variant}-jitter{args.camera_jitter:g}-crops{args.crop_share:g}.train.pt"
        m = train_clip_stage(enc, train, cfg, state_path=state, progress=False)
        label = (f"+{args.steps} steps, {variant}" + (f" {args.weights}" if variant == "weighted" else "")
                 + (f", camera jitter {args.camera_jitter:g}" if args.camera_jitter != 1.0 else "")
                 + (f", {args.crop_share:.0%} object crops" if args.crop_share else ""))
        results[label] = measure(enc, probe_train, test)
        print(f"{label}: {time.perf_counter() - t0:.0f} s, last loss {m['last'].get('loss')}", flush=True)
        print(text_state_report(enc), flush=True)
    names = [o.name for o in OBJECTS]
    for kind in ("zero-shot", "probe"):
        title = "Gate 1 zero-shot state (%)" if kind == "zero-shot" else "linear probe on image features (%)"
        print(f"\n| {title} | " + " | ".join(names) + " | mean |\n|---|" + "---|" * (len(names) + 1))
        for label, r in results.items():
            vals = [r[kind][n] for n in names]
            print(f"| {label} | " + " | ".join(f"{v:.1f}" for v in vals) + f" | {np.mean(vals):.1f} |")
    print(f"\nheld-out canonical scenes: {len(test)}; training scenes: {len(train)}; probe scenes: {len(probe_train)}")


if __name__ == "__main__":
    main()
