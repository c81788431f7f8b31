"""Follow a running stage-1 build: at every saved training state, Gate 1 per object and the text tower's
cos("the X is on/open", "... off/closed").

The build saves its resumable state every 100 steps (``cache/build/clip.train.pt`` by default); this script
polls it, loads the state into a fresh CLIP-mini and prints one block per step, so the moment the light switch
and the stove knob are learnt (or the two captions of each collapse onto one point) can be seen during the
build. It runs beside the build on one thread, ~10 s per state.

    rclip-bench encoders build &
    python benchmarks/watch_stage1.py cache/build/clip.train.pt
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from state_probe import scenes, text_side  # noqa: E402

from rclip_policy.encoders import build_encoder  # noqa: E402
from rclip_policy.pretrain.build import FULL_STAGE_CONFIGS  # noqa: E402
from rclip_policy.pretrain.data import SIZES  # noqa: E402
from rclip_policy.pretrain.gates import zero_shot_state_gate  # noqa: E402
from rclip_policy.pretrain.scenes import SceneRecipe  # noqa: E402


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
    test = scenes("scenes-heldout", canon, s.heldout_scenes_per_shard, s.heldout_scene_shards, 2, args.root)
    seen = -1
    while seen < args.until:
        if args.state.is_file():
            state = torch.load(args.state, map_location="cpu", weights_only=False)
            if state["step"] != seen:
                seen = int(state["step"])
                enc = build_encoder("clip", weights="random:RCLIP-Mini", seed=0)
                enc.model.load_state_dict(state["module"])
                enc.freeze()
                gate = zero_shot_state_gate(enc, test)["per_object"]
                loss = state["history"][-1].get("loss") if state["history"] else None
                print(f"== step {seen} ({state['seconds']:.0f} s of training), last logged loss {loss}")
                print("Gate 1 (%): " + ", ".join(f"{k} {100 * v:.1f}" for k, v in gate.items()))
                print(text_side(enc), flush=True)
                continue
        time.sleep(args.poll)


if __name__ == "__main__":
    main()
