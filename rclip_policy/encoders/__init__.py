"""Frozen vision-language encoders: CLIP, Alpha-CLIP and Robotic-CLIP on open_clip.

Everything else in rclip-bench uses :func:`build_encoder` and the :class:`FrozenEncoder` interface::

    from rclip_policy.encoders import build_encoder
    enc = build_encoder("robotic", device="cpu")            # or "clip", "alpha", "random", ...
    v = enc.encode_image(frames_uint8, masks)              # (B, D), L2-normalised
    t = enc.encode_text_with_frames(texts, f0, m0, ft, mt)  # (B, D)

Modules: ``base`` (interface), ``registry`` (names), ``weights`` (weight sources), ``configs`` (open_clip configs
RCLIP-Tiny / RCLIP-Mini, adapter config), ``clip`` / ``alpha`` / ``robotic`` (the three families), ``factory``
(kind -> class), ``query`` (action/object extraction), ``losses``, ``train_adapter``, ``checkpoint``
(safetensors + JSON), ``errors``.
"""

from .alpha import AlphaCLIPEncoder, AlphaVisionTransformer, alpha_finetune_param_groups, load_official_alpha_visual
from .base import FrozenEncoder
from .checkpoint import load_encoder, save_encoder
from .clip import CLIPEncoder
from .configs import PAPER_ADAPTER, AdapterConfig, register_model_configs
from .errors import CheckpointError, MissingWeightsError, UnknownNameError, WeightsUnavailableError
from .losses import robotic_clip_loss, triplet_loss, two_frame_contrastive_loss
from .query import Query, action_token_positions, extract_query
from .registry import ENCODERS, build_encoder, encoder_names, list_encoders, resolve_encoder
from .robotic import RoboticCLIP, robotic_from_alpha
from .train_adapter import AdapterBatch, AdapterTrainConfig, train_adapter
from .weights import SHIPPED, parse_weights, weights_available

register_model_configs()

__all__ = [
    "FrozenEncoder",
    "CLIPEncoder",
    "AlphaCLIPEncoder",
    "AlphaVisionTransformer",
    "RoboticCLIP",
    "robotic_from_alpha",
    "build_encoder",
    "list_encoders",
    "encoder_names",
    "resolve_encoder",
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
]
