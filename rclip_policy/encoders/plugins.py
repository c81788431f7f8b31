"""Plug-in encoders: three ways to bring your own encoder, none of which edits rclip-bench.

1. ``@register_encoder("name")`` on a factory in your own code (imported before the run)::

       from rclip_policy.encoders import register_encoder

       @register_encoder("my-dino", description="DINOv2 ViT-S/14, local weights")
       def make(device="cpu", weights=None, seed=0):
           return timm_encoder("vit_small_patch14_dinov2", weights=weights or "file:dino.pth", device=device)

2. A Python entry point in the group ``rclip_bench.encoders`` of your installed package
   (``[project.entry-points."rclip_bench.encoders"] my-encoder = "my_pkg.enc:make"``): after
   ``pip install my-encoder-package``, ``--encoder my-encoder`` works.
3. ``--encoder package.module:factory`` on the command line (and the same string in ``KitchenRunConfig``).

A factory takes any subset of the keyword arguments ``device``, ``dtype``, ``weights`` and ``seed`` and returns
an object that follows the encoder contract (:mod:`.contract`); it is probed with
:func:`~.contract.check_encoder` before any work. Names of built-in encoders cannot be taken.
"""

from __future__ import annotations

import importlib
import importlib.metadata as metadata
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rclip_policy.common.errors import (
    CheckpointError,
    EncoderContractError,
    MissingWeightsError,
    UnknownNameError,
    WeightsUnavailableError,
)
from rclip_policy.common.rows import KITCHEN_BASELINES

from .registry import encoder_names

__all__ = ["ENTRY_POINT_GROUP", "PluginSpec", "PLUGINS", "register_encoder", "unregister_encoder",
           "entry_points", "find_plugin", "import_factory", "call_factory", "is_import_path"]

ENTRY_POINT_GROUP = "rclip_bench.encoders"
FACTORY_KWARGS = ("device", "dtype", "weights", "seed")


@dataclass(frozen=True)
class PluginSpec:
    """A plug-in encoder: its name, factory and where it came from (shown by ``rclip-bench encoders``)."""

    name: str
    factory: Callable[..., Any]
    source: str
    description: str = ""


PLUGINS: dict[str, PluginSpec] = {}


def _builtin_names() -> set[str]:
    return set(encoder_names(include_aliases=True)) | set(KITCHEN_BASELINES)


def register_encoder(name: str, *, description: str = "", overwrite: bool = False) -> Callable:
    """Decorator: register ``factory`` under ``name`` (lower-cased). Re-registering needs ``overwrite=True``."""
    key = name.strip().lower()
    if not key or ":" in key:
        raise ValueError(f"plug-in encoder names must be non-empty and have no ':', got {name!r}")
    if key in _builtin_names():
        raise ValueError(f"{name!r} is a built-in encoder name; choose another name for the plug-in")

    def decorate(factory: Callable[..., Any]) -> Callable[..., Any]:
        if key in PLUGINS and not overwrite and PLUGINS[key].factory is not factory:
            raise ValueError(f"plug-in encoder {key!r} is already registered ({PLUGINS[key].source}); "
                             "pass overwrite=True to replace it")
        module = getattr(factory, "__module__", "?")
        PLUGINS[key] = PluginSpec(key, factory, f"register_encoder in {module}",
                                  description or (inspect.getdoc(factory) or "").split("\n")[0])
        return factory

    return decorate


def unregister_encoder(name: str) -> None:
    """Remove a registered plug-in (tests, notebooks)."""
    PLUGINS.pop(name.strip().lower(), None)


def entry_points() -> dict[str, metadata.EntryPoint]:
    """The installed packages' encoder entry points by (lower-cased) name; not loaded (listing stays cheap)."""
    return {ep.name.lower(): ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _entry_point_spec(ep: metadata.EntryPoint) -> PluginSpec:
    dist = getattr(ep, "dist", None)
    origin = f"{dist.name} {dist.version}" if dist is not None else ep.value
    try:
        factory = ep.load()
    except Exception as e:  # a broken plug-in package: name it instead of a bare traceback
        raise EncoderContractError(f"encoder entry point {ep.name!r} ({ep.value}, from {origin}) cannot be "
                                   f"loaded: {type(e).__name__}: {e}") from e
    return PluginSpec(ep.name.lower(), factory, f"entry point {ep.value} (package {origin})")


def is_import_path(name: str) -> bool:
    """``package.module:factory`` (a module path, one colon, an attribute path)."""
    module, sep, attr = name.partition(":")
    return bool(sep) and bool(module) and bool(attr) and all(p.isidentifier() for p in module.split(".")) \
        and all(p.isidentifier() for p in attr.split("."))


def import_factory(target: str) -> PluginSpec:
    """``package.module:factory`` -> its PluginSpec; errors name what could not be imported."""
    module_name, _, attr = target.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as e:
        raise UnknownNameError(f"--encoder {target!r}: cannot import module {module_name!r} ({e})") from e
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise UnknownNameError(f"--encoder {target!r}: module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise UnknownNameError(f"--encoder {target!r}: {attr!r} is not callable (a factory returning an encoder)")
    return PluginSpec(target, obj, f"import {target}")


def find_plugin(name: str) -> PluginSpec | None:
    """A registered plug-in, an entry point, or a ``module:factory`` path; None when ``name`` is none of them."""
    key = name.strip().lower()
    if key in PLUGINS:
        return PLUGINS[key]
    eps = entry_points()
    if key in eps:
        return _entry_point_spec(eps[key])
    if is_import_path(name.strip()):
        return import_factory(name.strip())
    return None


def call_factory(spec: PluginSpec, **kwargs: Any) -> Any:
    """Call a plug-in factory with the keyword arguments it accepts (of device, dtype, weights, seed).

    A ``torch.nn.Module`` result is frozen (``eval()``, ``requires_grad_(False)``): encoders stay frozen.
    """
    try:
        params = inspect.signature(spec.factory).parameters
        takes_all = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    except (TypeError, ValueError):  # builtins / C callables without a signature
        params, takes_all = {}, False
    passed = {k: v for k, v in kwargs.items() if k in FACTORY_KWARGS and (takes_all or k in params)}
    if kwargs.get("weights") is not None and "weights" not in passed:
        raise EncoderContractError(f"plug-in encoder {spec.name!r} takes no weights argument, but weights "
                                   f"{kwargs['weights']!r} were given")
    try:
        encoder = spec.factory(**passed)
    except (UnknownNameError, EncoderContractError, MissingWeightsError, WeightsUnavailableError, CheckpointError):
        raise  # already says what is wrong
    except Exception as e:  # a plug-in may raise anything: name the plug-in and where it came from
        raise EncoderContractError(f"plug-in encoder {spec.name!r} ({spec.source}) raised while being built: "
                                   f"{type(e).__name__}: {e}") from e
    if hasattr(encoder, "requires_grad_") and hasattr(encoder, "eval"):
        encoder.eval()
        encoder.requires_grad_(False)
    if not getattr(encoder, "name", None):
        try:
            encoder.name = spec.name
        except AttributeError:
            pass
    return encoder
