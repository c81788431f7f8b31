"""What an encoder name means, without building anything (no torch, no open_clip): built-in, plug-in, timm.

The CLI and ``KitchenRunConfig`` check names here first, so a typo is refused in about a second instead of after
the model libraries have loaded. Building is :mod:`.factory`'s.
"""

from __future__ import annotations

from rclip_policy.common.errors import UnknownNameError

from .plugins import PLUGINS, PluginSpec, entry_points, find_plugin
from .registry import ENCODERS, EncoderSpec, resolve_encoder

__all__ = ["TIMM_PREFIX", "TEXT_SOURCES", "parse_timm_name", "resolve_any", "label_of", "weights_of", "canonical_name",
           "weight_spec"]

TIMM_PREFIX = "timm:"
TEXT_SOURCES = ("encoder", "onehot")  # --text: the encoder's own text tower (or --text-encoder's), or one-hot


def parse_timm_name(target: str) -> tuple[str, int | None]:
    """``<model>`` or ``<model>@<size>`` -> (model name, input size or None)."""
    model, sep, size = target.partition("@")
    if not model or (sep and not size.isdigit()) or (sep and int(size) < 8):
        raise UnknownNameError(f"timm encoders are named timm:<model> or timm:<model>@<size> (size in pixels, "
                               f"e.g. timm:vit_small_patch14_dinov2@224), got timm:{target}")
    return model, int(size) if sep else None


def _unknown(name: str) -> UnknownNameError:
    builtin = ", ".join(f"{s.name}" + (f" ({', '.join(s.aliases)})" if s.aliases else "") for s in ENCODERS.values())
    plugins = sorted(set(PLUGINS) | set(entry_points()))
    return UnknownNameError(
        f"unknown encoder {name!r}; valid encoders: {builtin}"
        + (f"; plug-ins: {', '.join(plugins)}" if plugins else "")
        + f"; or '{TIMM_PREFIX}<timm model name>' (e.g. {TIMM_PREFIX}vit_small_patch14_dinov2), or "
        "'package.module:factory' (a function returning an encoder; see rclip_policy.encoders.contract)")


def resolve_any(name: str) -> EncoderSpec | PluginSpec | str:
    """What an encoder name means, without building it: a built-in :class:`EncoderSpec`, a plug-in
    :class:`PluginSpec` (registered, entry point or ``module:factory``: that module is imported), or the model
    part of ``timm:<model>[@size]``. Unknown names raise UnknownNameError listing the valid names and syntaxes."""
    try:
        return resolve_encoder(name)
    except UnknownNameError:
        pass
    if name.strip().lower().startswith(TIMM_PREFIX):
        target = name.strip()[len(TIMM_PREFIX):]
        parse_timm_name(target)  # a malformed name fails here, before any work
        return target
    plugin = find_plugin(name)
    if plugin is None:
        raise _unknown(name)
    return plugin


def label_of(name: str, target: EncoderSpec | PluginSpec | str) -> str:
    """The canonical form of ``name``, which resolved to ``target`` (``resolve_any``): a built-in's registry name
    (aliases resolved), otherwise the name as given (lower-cased unless it holds a ``:``, as ``timm:`` models and
    ``module:factory`` paths do)."""
    if isinstance(target, EncoderSpec):
        return target.name
    return name.strip() if ":" in name else name.strip().lower()


def weights_of(target: EncoderSpec | PluginSpec | str, weights: str | None = None) -> str | None:
    """The weight spec a resolved name is built with: ``weights`` when given, else a built-in's default (plug-ins
    and timm models have none of ours: None)."""
    if weights:
        return weights
    return target.weights if isinstance(target, EncoderSpec) else None


def canonical_name(name: str) -> str:
    """The canonical form of an encoder name (validated; ``label_of``)."""
    return label_of(name, resolve_any(name))


def weight_spec(name: str, weights: str | None = None) -> str | None:
    """The weight spec an encoder name is built with (``weights_of``; ``weights`` given: no look-up)."""
    return weights if weights else weights_of(resolve_any(name))
