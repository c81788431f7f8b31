"""Frozen encoders behind one contract: CLIP, Alpha-CLIP and Robotic-CLIP on open_clip, plug-ins, timm models.

Everything else in rclip-bench uses :func:`build_encoder` and the encoder contract (:mod:`.contract`)::

    from rclip_policy.encoders import build_encoder
    enc = build_encoder("robotic", device="cpu")         # or "clip", "alpha", "timm:resnet50", "pkg.mod:make", ...
    v = enc.encode_image(frames_uint8, masks)           # (B, D)
    t = enc.encode_text_with_frames(texts, f0, m0, ft, mt)  # (B, D') for frame-dependent text (Robotic-CLIP)

Modules, in import order (each imports only those above it): ``contract`` (what the benchmark calls; the probe),
``configs`` (open_clip configs RCLIP-Tiny / RCLIP-Mini, adapter config), ``base`` (the shipped encoders' base
class), ``clip`` / ``alpha`` / ``robotic`` (the three families), ``kinds`` (kind -> class), ``checkpoint``
(safetensors + JSON), ``weights`` (weight sources), ``registry`` (built-in names), ``plugins`` (register_encoder,
entry points, ``module:factory``), ``adapters`` (timm / plain modules), ``text`` (text sources for image-only
encoders), ``factory`` (name -> encoder), ``query`` (action/object extraction), ``losses``, ``train_adapter``.
Errors live in :mod:`rclip_policy.common.errors`.
"""

from .alpha import AlphaCLIPEncoder, AlphaVisionTransformer, alpha_finetune_param_groups, load_official_alpha_visual
from .adapters import ImagePreprocess, ModuleEncoder, timm_encoder
from .base import FrozenEncoder
from .checkpoint import load_encoder, save_encoder
from .clip import CLIPEncoder
from .configs import PAPER_ADAPTER, AdapterConfig, register_model_configs
from .contract import Encoder, FrameTextEncoder, TextEncoder, check_encoder
from .errors import CheckpointError, EncoderContractError, MissingWeightsError, UnknownNameError, WeightsUnavailableError
from .factory import build_encoder, list_encoders, resolve_any
from .losses import robotic_clip_loss, triplet_loss, two_frame_contrastive_loss
from .plugins import ENTRY_POINT_GROUP, register_encoder, unregister_encoder
from .query import Query, action_token_positions, extract_query
from .registry import ENCODERS, encoder_names, resolve_encoder
from .robotic import RoboticCLIP, robotic_from_alpha
from .text import OneHotText, PairedEncoder, with_text_source
from .train_adapter import AdapterBatch, AdapterTrainConfig, train_adapter
from .weights import SHIPPED, parse_weights, weights_available

register_model_configs()

__all__ = [
    "Encoder",
    "TextEncoder",
    "FrameTextEncoder",
    "check_encoder",
    "FrozenEncoder",
    "CLIPEncoder",
    "AlphaCLIPEncoder",
    "AlphaVisionTransformer",
    "RoboticCLIP",
    "robotic_from_alpha",
    "ModuleEncoder",
    "ImagePreprocess",
    "timm_encoder",
    "OneHotText",
    "PairedEncoder",
    "with_text_source",
    "build_encoder",
    "list_encoders",
    "resolve_any",
    "encoder_names",
    "resolve_encoder",
    "register_encoder",
    "unregister_encoder",
    "ENTRY_POINT_GROUP",
    "ENCODERS",
    "SHIPPED",
    "parse_weights",
    "weights_available",
    "load_encoder",
    "save_encoder",
    "load_official_alpha_visual",
    "alpha_finetune_param_groups",
    "AdapterConfig",
    "PAPER_ADAPTER",
    "register_model_configs",
    "Query",
    "extract_query",
    "action_token_positions",
    "two_frame_contrastive_loss",
    "triplet_loss",
    "robotic_clip_loss",
    "AdapterBatch",
    "AdapterTrainConfig",
    "train_adapter",
    "UnknownNameError",
    "MissingWeightsError",
    "WeightsUnavailableError",
    "CheckpointError",
    "EncoderContractError",
]
