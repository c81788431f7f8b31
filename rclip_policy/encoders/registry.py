"""The encoder registry: names -> (kind, backbone, default weights), and ``build_encoder`` (cf. open_clip factory).

=====================  ========  ==========  ===============================  ===============================
name                   kind      backbone    default weights                  aliases
=====================  ========  ==========  ===============================  ===============================
clip                   clip      RCLIP-Mini  shipped:clip-mini
alpha                  alpha     RCLIP-Mini  shipped:alpha-mini               alpha-clip
robotic                robotic   RCLIP-Mini  shipped:robotic-mini             robotic-clip
robotic-notriplet      robotic   RCLIP-Mini  shipped:robotic-mini-notriplet   robotic-clip-notriplet
random                 clip      RCLIP-Mini  random (seeded; always there)
=====================  ========  ==========  ===============================  ===============================

``weights=`` overrides the default with any spec of :mod:`.weights`, e.g. ``build_encoder("clip",
weights="openclip:ViT-B-32/openai")`` or ``build_encoder("alpha", weights="random:ViT-B-16")``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from open_clip.model import CLIP

from .alpha import is_official_alpha_visual, load_official_alpha_visual
from .base import FrozenEncoder
from .checkpoint import is_encoder_checkpoint, load_encoder
from .clip import clip_model_from_state_dict, create_clip_model, read_state_dict
from .errors import CheckpointError, UnknownNameError
from .factory import make_encoder
from .weights import WeightSource, parse_weights, resolve_openclip, shipped_path, weights_available

__all__ = ["EncoderSpec", "ENCODERS", "resolve_encoder", "encoder_names", "build_encoder", "list_encoders"]


@dataclass(frozen=True)
class EncoderSpec:
    """One registry entry.

    Attributes:
        name: canonical name; ``aliases`` resolve to it.
        kind: "clip", "alpha" or "robotic".
        backbone: open_clip model config name of the default weights.
        weights: default weight spec (see :mod:`.weights`).
        description: one line for ``rclip-bench encoders``.
    """

    name: str
    kind: str
    backbone: str
    weights: str
    aliases: tuple[str, ...] = ()
    description: str = ""


ENCODERS: dict[str, EncoderSpec] = {
    s.name: s
    for s in (
        EncoderSpec("clip", "clip", "RCLIP-Mini", "shipped:clip-mini", (), "CLIP (open_clip ViT)"),
        EncoderSpec("alpha", "alpha", "RCLIP-Mini", "shipped:alpha-mini", ("alpha-clip",),
                    "Alpha-CLIP: CLIP + mask channel (conv1_alpha)"),
        EncoderSpec("robotic", "robotic", "RCLIP-Mini", "shipped:robotic-mini", ("robotic-clip",),
                    "Robotic-CLIP: Alpha-CLIP + frame adapter in the prompt's action tokens"),
        EncoderSpec("robotic-notriplet", "robotic", "RCLIP-Mini", "shipped:robotic-mini-notriplet",
                    ("robotic-clip-notriplet",), "Robotic-CLIP trained without the triplet loss (ablation)"),
        EncoderSpec("random", "clip", "RCLIP-Mini", "random", (), "randomly initialised CLIP (seeded baseline)"),
    )
}


def encoder_names(include_aliases: bool = False) -> list[str]:
    names = list(ENCODERS)
    return names + [a for s in ENCODERS.values() for a in s.aliases] if include_aliases else names


def resolve_encoder(name: str) -> EncoderSpec:
    """Look a name or alias up (case-insensitive); unknown names list the valid ones."""
    key = name.strip().lower()
    for spec in ENCODERS.values():
        if key == spec.name or key in spec.aliases:
            return spec
    valid = ", ".join(f"{s.name}" + (f" ({', '.join(s.aliases)})" if s.aliases else "") for s in ENCODERS.values())
    raise UnknownNameError(f"unknown encoder {name!r}; valid encoders: {valid}")


def _base_model(source: WeightSource, spec: EncoderSpec, seed: int) -> tuple[CLIP, str, dict, dict]:
    """(model, backbone, model_cfg, leftovers) from a random / openclip / raw-file source."""
    if source.scheme == "random":
        backbone = (source.target or spec.backbone).replace("/", "-")  # "ViT-B/16" -> open_clip's "ViT-B-16"
        model, cfg = create_clip_model(backbone, seed=seed)
        return model, backbone, cfg, {}
    if source.scheme == "openclip":
        arch, path, pcfg = resolve_openclip(source.target)
        sd, _ = read_state_dict(path)
        openai = bool(pcfg.get("quick_gelu", False))
        model, backbone, cfg = clip_model_from_state_dict(sd, openai=openai, preferred=arch, what=str(source))
        from open_clip.model import get_model_preprocess_cfg, set_model_preprocess_cfg

        pp = get_model_preprocess_cfg(model)
        pp.update({k: pcfg[k] for k in ("mean", "std") if k in pcfg})
        set_model_preprocess_cfg(model, pp)
        return model, backbone, cfg, {}
    sd, openai = read_state_dict(source.target)
    if is_official_alpha_visual(sd):
        raise CheckpointError(
            f"{source.target} is a visual-tower-only Alpha-CLIP checkpoint; name the text tower's source too, "
            f"e.g. weights='openclip:ViT-B-16/openai+file:{source.target}'"
        )
    leftovers = {k: sd.pop(k) for k in list(sd) if k == "visual.conv1_alpha.weight"}
    model, backbone, cfg = clip_model_from_state_dict(sd, openai=openai, preferred=spec.backbone, what=source.target)
    return model, backbone, cfg, leftovers


def _apply_overlay(encoder: FrozenEncoder, source: WeightSource) -> None:
    sd, _ = read_state_dict(source.target)
    if not is_official_alpha_visual(sd):
        raise CheckpointError(f"overlay {source.target} is not an Alpha-CLIP visual-tower checkpoint")
    if encoder.kind not in ("alpha", "robotic"):
        raise CheckpointError(f"overlay {source.target} holds Alpha-CLIP weights; a {encoder.kind!r} encoder "
                              "has no mask channel (use 'alpha' or 'robotic')")
    load_official_alpha_visual(encoder.model, sd, what=source.target)


def build_encoder(
    name: str, *, weights: str | None = None, device: str | torch.device = "cpu",
    dtype: torch.dtype = torch.float32, seed: int = 0,
) -> FrozenEncoder:
    """Build a frozen encoder by registry name.

    Args:
        name: a registry name or alias (see the table above).
        weights: a weight spec overriding the entry's default (see :mod:`.weights`).
        device, dtype: where and in which dtype the encoder runs.
        seed: seeds random initialisation (``random`` weights, a fresh Robotic-CLIP adapter).
    """
    spec = resolve_encoder(name)
    weights = weights or spec.weights
    base, *overlays = parse_weights(weights)
    if base.scheme == "shipped" or (base.scheme == "file" and is_encoder_checkpoint(base.target)):
        path = shipped_path(base.target) if base.scheme == "shipped" else base.target
        encoder = load_encoder(path, kind=spec.kind, name=spec.name)
    else:
        model, backbone, cfg, leftovers = _base_model(base, spec, seed)
        encoder = make_encoder(spec.kind, spec.name, model, backbone, cfg, seed=seed)
        if leftovers and spec.kind == "clip":
            raise CheckpointError(f"{base.target} holds Alpha-CLIP weights (conv1_alpha); build 'alpha' from it")
        if leftovers:
            encoder.model.visual.conv1_alpha.weight.data.copy_(leftovers["visual.conv1_alpha.weight"])
    for overlay in overlays:
        _apply_overlay(encoder, overlay)
    encoder.weights = weights
    return encoder.to(device=device, dtype=dtype).freeze()


def list_encoders() -> list[dict[str, Any]]:
    """One row per encoder for ``rclip-bench encoders``: name, aliases, kind, backbone, weights, available, ..."""
    rows = []
    for spec in ENCODERS.values():
        rows.append({
            "name": spec.name,
            "aliases": list(spec.aliases),
            "kind": spec.kind,
            "backbone": spec.backbone,
            "weights": spec.weights,
            "available": weights_available(spec.weights),
            "uses_mask": spec.kind in ("alpha", "robotic"),
            "text_depends_on_frames": spec.kind == "robotic",
            "description": spec.description,
        })
    return rows

