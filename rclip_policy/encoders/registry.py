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

