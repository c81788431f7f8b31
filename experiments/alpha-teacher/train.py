"""Build v5's stage 2 (Alpha-CLIP-mini on v5's ResNet CLIP-mini) again with another distillation teacher, and print
its Gates 1-2 (state recognition with the object masks in, naming):

    python experiments/alpha-teacher/train.py --teacher self --out cache/alpha-teacher/self

``--teacher v2`` is v5's own recipe (v2's ViT Alpha-CLIP-mini, ``shipped:alpha-mini@v2``); ``self`` is a frozen
copy of the student as it starts (v5's CLIP-mini tower with a zero alpha conv, i.e. v5's CLIP features, which
ignore the mask); ``none`` drops the term (``--distill 0``); ``split`` sends the whole-image views (region mask all ones) to
``self`` and the masked views to ``v2``. ``--out`` gets v5's clip-mini copied and the new
alpha-mini (the training state lives there too: resumable). Then the invariance gate:
``rclip-bench encoders gates --encoder alpha --weights file:OUT/alpha-mini.safetensors --no-heldout``.
"""

from __future__ import annotations

import argparse
import copy
import json
import shutil

import torch
from dataclasses import replace
from pathlib import Path

from rclip_policy.encoders import load_encoder
from rclip_policy.encoders.checkpoint import checkpoint_paths, save_encoder
from rclip_policy.encoders.kinds import make_encoder
from rclip_policy.encoders.weights import WEIGHTS_DIR
from rclip_policy.pretrain.build import STORAGE_DTYPE, run_gates
from rclip_policy.pretrain.config import SHIPPED_NAMES
from rclip_policy.pretrain.data import render_pretraining_data
from rclip_policy.pretrain.datasets import SceneSet
from rclip_policy.pretrain.presets import RECIPE_TEXTURE, RECIPES
from rclip_policy.pretrain.stage2_alpha import train_alpha_stage


class _SplitVisual(torch.nn.Module):
    """Whole-image views (a constant alpha channel: the region mask all ones) go to ``whole``, masked views to
    ``masked``: the student's own start where ignoring the mask is right, v2's Alpha-CLIP where it is not."""

    def __init__(self, whole: torch.nn.Module, masked: torch.nn.Module) -> None:
        super().__init__()
        self.whole, self.masked = whole, masked

    def forward(self, img: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
        is_whole = alpha.flatten(1).std(1) < 1e-6
        out = self.masked(img, alpha)
        if is_whole.any():
            out = out.clone()
            out[is_whole] = self.whole(img[is_whole], alpha[is_whole]).to(out.dtype)
        return out


class SplitTeacher:
    """A teacher object as ``train_alpha_stage`` uses one (``teacher.model.visual(img, alpha)``)."""

    def __init__(self, whole: object, masked: object) -> None:
        self.model = torch.nn.Module()
        self.model.visual = _SplitVisual(whole.model.visual, masked.model.visual)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--teacher", choices=("v2", "self", "none", "split"), required=True)
    p.add_argument("--distill", type=float, default=None, help="default: the recipe's (5); 0 with --teacher none")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--data-root", type=Path, default=Path("cache/pretrain"))
    p.add_argument("--steps", type=int, default=None, help="default: the recipe's (600); a few for a smoke run")
    p.add_argument("--rest-scale", type=float, default=None,
                   help="lr scale of the tower's trunk (default: the recipe's 0.1; 0: only conv1_alpha learns)")
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    for src in checkpoint_paths(WEIGHTS_DIR / "v5" / SHIPPED_NAMES["clip"]):
        if not (a.out / src.name).exists():
            shutil.copyfile(src, a.out / src.name)
    data = render_pretraining_data(a.data_root, "full", progress=False, texture=RECIPE_TEXTURE["v5"])
    base_cfg = RECIPES["v5"]["alpha"]
    distill = (0.0 if a.teacher == "none" else base_cfg.distill) if a.distill is None else a.distill
    scfg = replace(base_cfg, distill=distill, teacher=None if a.teacher != "v2" else base_cfg.teacher,
                   steps=a.steps or base_cfg.steps,
                   rest_scale=base_cfg.rest_scale if a.rest_scale is None else a.rest_scale)
    base_st = checkpoint_paths(a.out / SHIPPED_NAMES["clip"])[0]
    clip = load_encoder(base_st, kind="clip")
    enc = make_encoder("alpha", "alpha", clip.model, clip.backbone, clip.model_cfg)
    if a.teacher == "v2":
        from rclip_policy.encoders.factory import build_encoder  # noqa: PLC0415
        teacher = build_encoder("alpha", weights=base_cfg.teacher)
    elif a.teacher == "self":
        teacher = copy.deepcopy(enc)  # the student at its start: v5's CLIP features, the mask ignored
    elif a.teacher == "split":
        from rclip_policy.encoders.factory import build_encoder  # noqa: PLC0415
        teacher = SplitTeacher(copy.deepcopy(enc), build_encoder("alpha", weights=base_cfg.teacher))
    else:
        teacher = None
    scenes = SceneSet.load(data.scenes)
    tag = {"experiment": "alpha-teacher", "teacher": a.teacher, "distill": distill, "base": str(base_st),
           "rest_scale": scfg.rest_scale}
    metrics = train_alpha_stage(enc, scenes, scfg, state_path=a.out / "alpha.train.pt", progress=False, tag=tag,
                                teacher=teacher)
    enc.weights = f"file:{a.out / SHIPPED_NAMES['alpha']}.safetensors"
    save_encoder(enc.to("cpu"), a.out / SHIPPED_NAMES["alpha"], provenance={"experiment": tag}, base=base_st,
                 storage_dtype=STORAGE_DTYPE)
    gates = run_gates(a.out, data, {"alpha"})  # loaded back as shipped, as the build's gates do
    result = {"teacher": a.teacher, "distill": distill, "rest_scale": scfg.rest_scale, "seconds": metrics.get("seconds"),
              "gates": gates}
    (a.out / "gates.json").write_text(json.dumps(result, default=str, indent=1))
    print(json.dumps({k: v for k, v in gates.items()}, default=str)[:2000])


if __name__ == "__main__":
    main()
