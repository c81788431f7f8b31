"""Build an encoder from its name (cf. open_clip's ``factory.py``): built-ins from the registry and their weight
sources, plug-ins (:mod:`.plugins`) and ``timm:<model>`` (:mod:`.adapters`); and the listing behind
``rclip-bench encoders``.

Names that are not built-in resolve, in this order, to a plug-in registered with ``@register_encoder``, an
installed package's entry point (group ``rclip_bench.encoders``), ``timm:<model>`` or ``package.module:factory``.
"""

from __future__ import annotations

from typing import Any

import torch
from open_clip.model import CLIP

from rclip_policy.common.errors import CheckpointError, UnknownNameError

from .adapters import timm_encoder
from .alpha import is_official_alpha_visual, load_official_alpha_visual
from .base import FrozenEncoder
from .checkpoint import is_encoder_checkpoint, load_encoder
from .clip import clip_model_from_state_dict, create_clip_model, read_state_dict
from .kinds import make_encoder
from .names import TIMM_PREFIX, resolve_any
from .plugins import PLUGINS, PluginSpec, call_factory, entry_points
from .registry import ENCODERS, EncoderSpec
from .weights import WeightSource, parse_weights, resolve_openclip, shipped_path, weights_available

__all__ = ["resolve_any", "build_encoder", "build_target", "list_encoders", "make_encoder"]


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
) -> Any:
    """Build a frozen encoder by name: a built-in (table above), a plug-in (:mod:`.plugins`) or ``timm:<model>``.

    Args:
        name: a registry name or alias, a registered / entry-point plug-in name, ``timm:<model>`` or
            ``package.module:factory``.
        weights: a weight spec overriding the default (built-ins: :mod:`.weights`; timm: ``hub``, ``random``,
            ``file:<path>``; plug-ins: passed to the factory).
        device, dtype: where and in which dtype the encoder runs.
        seed: seeds random initialisation (``random`` weights, a fresh Robotic-CLIP adapter).
    """
    return build_target(resolve_any(name), weights=weights, device=device, dtype=dtype, seed=seed)


def build_target(
    target: EncoderSpec | PluginSpec | str, *, weights: str | None = None, device: str | torch.device = "cpu",
    dtype: torch.dtype = torch.float32, seed: int = 0,
) -> Any:
    """``build_encoder`` of a name resolved already (``resolve_any``: a built-in's spec, a plug-in's, or the model
    part of ``timm:<model>[@size]``), so a run that resolved its name once builds from that resolution."""
    if isinstance(target, EncoderSpec):
        return _build_builtin(target, weights, device, dtype, seed)
    if isinstance(target, str):
        return timm_encoder(target, weights=weights, device=device, dtype=dtype, seed=seed)
    return call_factory(target, weights=weights, device=device, dtype=dtype, seed=seed)


def _build_builtin(spec: EncoderSpec, weights: str | None, device: str | torch.device, dtype: torch.dtype,
                   seed: int) -> FrozenEncoder:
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
    """One row per encoder for ``rclip-bench encoders``: name, aliases, kind, backbone, weights, available,
    source (``built-in``, ``register_encoder in <module>``, ``entry point ...``), ... Entry points are listed
    without being imported."""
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
            "source": "built-in",
        })
    for plugin in PLUGINS.values():
        rows.append(_plugin_row(plugin.name, plugin.source, plugin.description))
    for key, ep in sorted(entry_points().items()):
        if key not in PLUGINS:
            dist = getattr(ep, "dist", None)
            origin = f"{dist.name} {dist.version}" if dist is not None else "?"
            rows.append(_plugin_row(key, f"entry point {ep.value} (package {origin})", ""))
    rows.append(_plugin_row(f"{TIMM_PREFIX}<model>", "built-in adapter (timm.create_model, pooled features)",
                            "any timm image model; image-only: pair with --text-encoder or --text onehot",
                            weights="hub (or random, file:<path>)"))
    return rows


def _plugin_row(name: str, source: str, description: str, weights: str = "(the factory's)") -> dict[str, Any]:
    return {"name": name, "aliases": [], "kind": "plug-in", "backbone": "", "weights": weights,
            "available": True, "uses_mask": None, "text_depends_on_frames": None, "description": description,
            "source": source}

