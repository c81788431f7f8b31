"""Train one Robotic-CLIP-mini adapter (stage 3 only, the triplet variant) on the build's cached clips with a given
text-consistency weight, and print its Gate 3 (12-way choice on held-out clips):

    python experiments/robotic-text-drift/train_one.py --consistency 0.2 --out cache/v4r-c0.2 --data-root cache/pretrain

``--out`` gets clip-mini / alpha-mini copied from the shipped weights and the new robotic-mini (resumable: the
training state lives there too). Then ``drift.py file:OUT/robotic-mini.safetensors`` measures it.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import replace
from pathlib import Path

from rclip_policy.encoders import load_encoder
from rclip_policy.encoders.checkpoint import checkpoint_paths
from rclip_policy.encoders.weights import WEIGHTS_DIR
from rclip_policy.pretrain import gates as G
from rclip_policy.pretrain.config import SHIPPED_NAMES, BuildConfig
from rclip_policy.pretrain.data import render_pretraining_data
from rclip_policy.pretrain.datasets import ClipSet
from rclip_policy.pretrain.presets import RECIPES
from rclip_policy.pretrain.stage3_robotic import fresh_robotic, train_robotic_stage


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--consistency", type=float, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--data-root", type=Path, default=Path("cache/pretrain"))
    p.add_argument("--base-recipe", default="v3")
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    for name in ("clip", "alpha"):
        for src in checkpoint_paths(WEIGHTS_DIR / SHIPPED_NAMES[name]):
            if not (a.out / src.name).exists():
                shutil.copyfile(src, a.out / src.name)
    data = render_pretraining_data(a.data_root, "full", progress=False)
    scfg = replace(RECIPES[a.base_recipe]["robotic"], consistency=a.consistency)
    base = checkpoint_paths(a.out / SHIPPED_NAMES["alpha"])[0]
    enc = fresh_robotic(load_encoder(base, kind="alpha"), scfg, "robotic")
    metrics = train_robotic_stage(enc, ClipSet.load(data.clips), scfg, checkpoint_path=a.out / "robotic-mini",
                                  progress=False, tag={"experiment": "robotic-text-drift", "base": str(base)})
    gate = G.robotic_gates(enc, ClipSet.load(data.heldout_clips))
    print(json.dumps({"consistency": a.consistency, "train": {k: v for k, v in metrics.items() if k != "history"},
                      "gate3": gate}, default=str, indent=1))


if __name__ == "__main__":
    main()
