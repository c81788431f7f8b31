"""Does a convolutional image tower get closer to the invariance gate than the ViT? (issue 29, Gate 4)

Trains a CLIP-mini image tower from random initialisation by build v3's stage-1 recipe (augmented views,
distillation to v2's CLIP-mini features of the unaugmented views, contrastive against v2's frozen text tower,
object crops), with either an open_clip ModifiedResNet (``--tower rn``: RCLIP-Mini-RN.json, 5.4 M parameters) or the
shipped ViT (``--tower vit``: RCLIP-Mini, the control), then measures Gate 1 (zero-shot state per object on the
held-out scenes) and the invariance gate's image rows beside build v3's CLIP-mini. Resumable (``--out``).

    python experiments/conv-tower/train.py --tower rn --steps 800 --out /work/exp/conv-rn
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import open_clip
import torch

from rclip_policy.encoders import build_encoder
from rclip_policy.encoders.configs import register_model_configs
from rclip_policy.encoders.factory import make_encoder
from rclip_policy.pretrain import gates as G
from rclip_policy.pretrain import invariance as inv
from rclip_policy.pretrain.data import render_pretraining_data
from rclip_policy.pretrain.datasets import SceneSet
from rclip_policy.pretrain.presets import V3_STAGE_CONFIGS
from rclip_policy.pretrain.stage1_clip import train_clip_stage

HERE = Path(__file__).resolve().parent
BACKBONES = {"rn": "RCLIP-Mini-RN", "vit": "RCLIP-Mini"}


def student(tower: str, teacher, seed: int):
    """A random image tower of ``tower`` with the teacher's (v2's) text tower and logit scale."""
    register_model_configs()
    open_clip.add_model_config(HERE)
    name = BACKBONES[tower]
    cfg = json.loads((HERE / f"{name}.json").read_text()) if tower == "rn" else None
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = open_clip.create_model(name, pretrained=None)
    text = {k: v for k, v in teacher.model.state_dict().items() if not k.startswith("visual.")}
    model.load_state_dict(text, strict=False)
    if cfg is None:
        from rclip_policy.encoders.configs import get_model_config

        cfg = get_model_config(name)
    return make_encoder("clip", "clip", model.eval(), name, cfg)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tower", choices=list(BACKBONES), default="rn")
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--data-root", type=Path, default=Path("cache/pretrain"))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gate-tasks", default="all", help="comma-separated tasks of the invariance gate (all: five)")
    ap.add_argument("--gate-seeds", type=int, default=3)
    ap.add_argument("--gate-frames", type=int, default=10)
    a = ap.parse_args()
    import logging

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")  # the stage's progress lines
    torch.set_num_threads(a.threads)
    a.out.mkdir(parents=True, exist_ok=True)
    data = render_pretraining_data(a.data_root, "full", progress=False)
    teacher = build_encoder("clip", weights="shipped:clip-mini@v2")
    enc = student(a.tower, teacher, a.seed)
    cfg = replace(V3_STAGE_CONFIGS["clip"], steps=a.steps, batch_size=a.batch, lr=a.lr, warmup=50, init=None,
                  seed=a.seed, ckpt_every=50)
    t0 = time.perf_counter()
    metrics = train_clip_stage(enc, SceneSet.load(data.scenes), cfg, state_path=a.out / "clip.train.pt",
                               progress=False, tag={"backbone": BACKBONES[a.tower], "experiment": "conv-tower"},
                               teacher=teacher)
    train_s = time.perf_counter() - t0
    enc.model.eval()
    torch.save(enc.model.state_dict(), a.out / "model.pt")
    with torch.no_grad():
        z = G.zero_shot_state_gate(enc, SceneSet.load(data.heldout_scenes))
        v3 = build_encoder("clip")  # the shipped build v3
        zv3 = G.zero_shot_state_gate(v3, SceneSet.load(data.heldout_scenes))
        from rclip_policy.common.seeds import eval_seeds
        from rclip_policy.envs.tasks import task_names

        tasks = tuple(task_names()) if a.gate_tasks == "all" else tuple(a.gate_tasks.split(","))
        views = inv.gate_views_config(heldout=False, tasks=tasks, seeds=tuple(eval_seeds(a.gate_seeds)),
                                      frames=a.gate_frames)
        gate = inv.measure_invariance({a.tower: enc, "clip@v3": v3}, views, log=print)
    result = {"tower": a.tower, "steps": a.steps, "batch": a.batch, "lr": a.lr, "train_seconds": round(train_s),
              "params_visual": sum(p.numel() for p in enc.model.visual.parameters()),
              "gate1": {a.tower: z, "clip@v3": zv3}, "invariance": gate,
              "final_history": metrics.get("history", [])[-3:]}
    (a.out / "result.json").write_text(json.dumps(result, indent=1, default=str))
    print(inv.invariance_markdown(gate))
    for k, r in result["gate1"].items():
        print(k, "Gate 1 mean", round(r["mean"], 3), "min", round(r["min"], 3), "failing", r["failing"])


if __name__ == "__main__":
    main()
