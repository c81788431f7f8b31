"""The built-in encoder registry: names -> (kind, backbone, default weights); :mod:`.factory` builds them.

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

Other names (plug-ins, ``timm:<model>``, ``package.module:factory``) are resolved by :mod:`.factory`.
"""

from __future__ import annotations

from dataclasses import dataclass

from rclip_policy.common.errors import UnknownNameError

__all__ = ["EncoderSpec", "ENCODERS", "resolve_encoder", "encoder_names"]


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
