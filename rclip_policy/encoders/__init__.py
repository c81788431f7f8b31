"""Frozen encoders behind one contract: CLIP, Alpha-CLIP and Robotic-CLIP on open_clip, plug-ins, timm models.

Everything else in rclip-bench uses :func:`build_encoder` and the encoder contract (:mod:`.contract`)::

    from rclip_policy.encoders import build_encoder
    enc = build_encoder("robotic", device="cpu")         # or "clip", "alpha", "timm:resnet50", "pkg.mod:make", ...
    v = enc.encode_image(frames_uint8, masks)           # (B, D)
    t = enc.encode_text_with_frames(texts, f0, m0, ft, mt)  # (B, D') for frame-dependent text (Robotic-CLIP)

What a frozen encoder needs at run time, and nothing of its training (the build's loop, losses and adapter
training are in :mod:`rclip_policy.pretrain`). Modules, in import order (each imports only modules before it;
``tests/test_plugins.py`` checks it): ``contract`` (what the benchmark calls, ``declared``: what an encoder
declares, read in one place; the probe), ``digest`` (``state_digest``, weights hashing without open_clip),
``configs`` (open_clip configs RCLIP-Tiny / RCLIP-Mini, adapter config), ``augment`` (batched image augmentation of
encoder inputs: the build's training views and ``kitchen --augment``'s demo views), ``query`` (action/object extraction),
``base`` (the shipped encoders' base class), ``clip`` / ``alpha`` / ``robotic`` (the three families), ``kinds``
(kind -> class), ``checkpoint`` (safetensors + JSON), ``versions`` (the shipped builds by version,
``shipped:clip-mini@v2``), ``weights`` (weight sources), ``registry`` (built-in names), ``plugins`` (register_encoder, entry points, ``module:factory``), ``names`` (what a name means; no
torch), ``adapters`` (``ModuleEncoder``: the front door for your own model; timm), ``text`` (text sources for
image-only encoders), ``featurize`` (the one frame-to-feature rule), ``factory`` (name -> encoder).
Errors live in :mod:`rclip_policy.common.errors`.

The names below are imported from their submodule on first use (PEP 562), so ``import rclip_policy.encoders``
and the name checks of :mod:`.names` load neither torch nor open_clip; building an encoder does.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rclip_policy.common.lazy import lazy_exports

_EXPORTS = {
    "Encoder": "contract",
    "TextEncoder": "contract",
    "FrameTextEncoder": "contract",
    "check_encoder": "contract",
    "EncoderSpec": "contract",
    "declared": "contract",
    "FrozenEncoder": "base",
    "CLIPEncoder": "clip",
    "AlphaCLIPEncoder": "alpha",
    "AlphaVisionTransformer": "alpha",
    "RoboticCLIP": "robotic",
    "robotic_from_alpha": "robotic",
    "ModuleEncoder": "adapters",
    "ImagePreprocess": "adapters",
    "timm_encoder": "adapters",
    "OneHotText": "text",
    "PairedEncoder": "text",
    "with_text_source": "text",
    "build_encoder": "factory",
    "build_target": "factory",
    "list_encoders": "factory",
    "resolve_any": "names",
    "encoder_names": "registry",
    "resolve_encoder": "registry",
    "register_encoder": "plugins",
    "unregister_encoder": "plugins",
    "ENTRY_POINT_GROUP": "plugins",
    "ENCODERS": "registry",
    "SHIPPED": "weights",
    "parse_weights": "weights",
    "weights_available": "weights",
    "load_encoder": "checkpoint",
    "save_encoder": "checkpoint",
    "load_official_alpha_visual": "alpha",
    "alpha_finetune_param_groups": "alpha",
    "AdapterConfig": "configs",
    "PAPER_ADAPTER": "configs",
    "register_model_configs": "configs",
    "Query": "query",
    "extract_query": "query",
    "action_token_positions": "query",
    "UnknownNameError": "errors",
    "MissingWeightsError": "errors",
    "WeightsUnavailableError": "errors",
    "CheckpointError": "errors",
    "EncoderContractError": "errors",
}
__all__ = list(_EXPORTS)

if TYPE_CHECKING:  # for type checkers and IDEs; at run time __getattr__ imports on first use
    from .alpha import AlphaCLIPEncoder, AlphaVisionTransformer, alpha_finetune_param_groups, load_official_alpha_visual
    from .adapters import ImagePreprocess, ModuleEncoder, timm_encoder
    from .base import FrozenEncoder
    from .checkpoint import load_encoder, save_encoder
    from .clip import CLIPEncoder
    from .configs import PAPER_ADAPTER, AdapterConfig, register_model_configs
    from .contract import Encoder, EncoderSpec, FrameTextEncoder, TextEncoder, check_encoder, declared
    from .errors import CheckpointError, EncoderContractError, MissingWeightsError, UnknownNameError, WeightsUnavailableError
    from .factory import build_encoder, build_target, list_encoders, resolve_any
    from .plugins import ENTRY_POINT_GROUP, register_encoder, unregister_encoder
    from .query import Query, action_token_positions, extract_query
    from .registry import ENCODERS, encoder_names, resolve_encoder
    from .robotic import RoboticCLIP, robotic_from_alpha
    from .text import OneHotText, PairedEncoder, with_text_source
    from .weights import SHIPPED, parse_weights, weights_available

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
