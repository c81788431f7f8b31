"""Follow a running stage-1 build: at every saved training state, Gate 1 per object and the text tower's
cos("the X is on/open", "... off/closed").

The build saves its resumable state every 100 steps (``cache/build/clip.train.pt`` by default); this script
polls it, loads the state into a fresh CLIP-mini and prints one block per step, so the moment the light switch
and the stove knob are learnt (or the two captions of each collapse onto one point) can be seen during the
build. It runs beside the build on one thread, ~10 s per state.

    rclip-bench encoders build &
    python experiments/watch_stage1/watch_stage1.py cache/build/clip.train.pt
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from rclip_policy.encoders import build_encoder
from rclip_policy.pretrain.data import SIZES, render_scenes
from rclip_policy.pretrain.datasets import SceneSet
from rclip_policy.pretrain.gates import zero_shot_state_gate
from rclip_policy.pretrain.presets import FULL_STAGE_CONFIGS
from rclip_policy.pretrain.probes import text_state_report
from rclip_policy.pretrain.scenes import SceneRecipe


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("state", type=Path, help="the stage-1 training state (<work>/clip.train.pt)")
    ap.add_argument("--until", type=int, default=FULL_STAGE_CONFIGS["clip"].steps,
                    help="stop after the state of this step (default: the build's stage-1 steps)")
    ap.add_argument("--poll", type=float, default=30.0, help="seconds between looks")
    ap.add_argument("--root", type=Path, default=Path("cache/pretrain"), help="render cache (held-out scenes)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    s = SIZES["full"]
    canon = SceneRecipe(image_size=s.image_size, canonical=True)
    test = SceneSet.load(render_scenes("scenes-heldout", canon, s.heldout_scenes_per_shard, s.heldout_scene_shards, 2,
                                       args.root))
    seen = -1
    while seen < args.until:
        if args.state.is_file():
            state = torch.load(args.state, map_location="cpu", weights_only=True)
            if state["step"] != seen:
                seen = int(state["step"])
                enc = build_encoder("clip", weights="random:RCLIP-Mini", seed=0)
                enc.model.load_state_dict(state["module"])
                enc.freeze()
                gate = zero_shot_state_gate(enc, test)["per_object"]
                loss = state["history"][-1].get("loss") if state["history"] else None
                print(f"== step {seen} ({state['seconds']:.0f} s of training), last logged loss {loss}")
                print("Gate 1 (%): " + ", ".join(f"{k} {100 * v:.1f}" for k, v in gate.items()))
                print(text_state_report(enc), flush=True)
                continue
        time.sleep(args.poll)


if __name__ == "__main__":
    main()
