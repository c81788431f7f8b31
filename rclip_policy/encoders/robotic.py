"""Robotic-CLIP: frozen Alpha-CLIP plus a trainable adapter that writes the action into the prompt.

The adapter ``s`` is a ViT over RGBA frames (open_clip's ``VisionTransformer`` with a 4-channel patch projection;
channels = CLIP-normalised RGB + the Alpha-CLIP-normalised mask) whose output lives in the text-token embedding
space (dimension = text width). For two frames t1 < t2 of one episode ``e_action = (s(I_t1) + s(I_t2)) / 2``
replaces the token embeddings of the action words: ``e' = e * (1 - m) + e_action * m`` (m marks the action tokens,
:mod:`.query`; ``AdapterConfig.substitution="add"``, an experiment, keeps the verb: ``e' = e + e_action * m``), and the text tower runs on ``e'`` (:func:`text_features_from_embeddings`, open_clip's
``CLIP.encode_text`` from the embedding step on, with the model's own modules). A prompt with no action word
is left unchanged. Image features are Alpha-CLIP's.
"""

from __future__ import annotations

import copy
from functools import lru_cache
from typing import Any, Sequence

import torch
import torch.nn.functional as F
from open_clip.model import CLIP
from open_clip.transformer import VisionTransformer, text_global_pool
from torch import nn

from .alpha import AlphaCLIPEncoder
from .configs import AdapterConfig, default_adapter_config
from .query import action_token_positions

__all__ = [
    "RGBAAdapter",
    "RoboticCLIP",
    "robotic_from_alpha",
    "text_features_from_embeddings",
    "substitute_action_tokens",
]

# Initial scale of the adapter output: CLIP's token embeddings are initialised with std 0.02, and starting the
# substituted token at that scale keeps the untrained model's prompts in-distribution.
_TOKEN_EMBED_STD = 0.02


class RGBAAdapter(nn.Module):
    """ViT over (B, 4, S, S) RGBA inputs -> (B, out_dim) vectors in the token-embedding space."""

    def __init__(self, cfg: AdapterConfig, out_dim: int, seed: int = 0) -> None:
        super().__init__()
        self.cfg = cfg
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            vit = VisionTransformer(
                image_size=cfg.image_size, patch_size=cfg.patch_size, width=cfg.width, layers=cfg.layers,
                heads=cfg.heads, mlp_ratio=cfg.mlp_ratio, output_dim=out_dim,
            )
            # The 4-channel patch projection (RGB + mask) in place of the 3-channel one.
            vit.conv1 = nn.Conv2d(4, cfg.width, kernel_size=cfg.patch_size, stride=cfg.patch_size, bias=False)
            nn.init.normal_(vit.proj, std=_TOKEN_EMBED_STD / cfg.width ** 0.5)
        self.vit = vit

    def forward(self, rgba: torch.Tensor) -> torch.Tensor:
        return self.vit(rgba)


def substitute_action_tokens(embeds: torch.Tensor, e_action: torch.Tensor, mask: torch.Tensor,
                             mode: str = "replace") -> torch.Tensor:
    """embeds (B,L,W), e_action (B,W), mask (B,L) in {0,1} -> the prompt's token embeddings with the action in.

    ``mode="replace"`` (the paper): ``e' = e * (1 - m) + e_action * m``; ``mode="add"``: ``e' = e + e_action * m``.
    """
    m = mask.to(embeds.dtype).unsqueeze(-1)
    e_a = e_action.to(embeds.dtype).unsqueeze(1)
    if mode == "replace":
        return embeds * (1 - m) + e_a * m
    if mode == "add":
        return embeds + e_a * m
    raise ValueError(f"unknown substitution mode {mode!r}; valid modes: replace, add")


def text_features_from_embeddings(model: CLIP, embeds: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
    """open_clip's ``CLIP.encode_text`` from the token embeddings on (unnormalised features).

    ``tokens`` is only used for pooling (argmax = end-of-text position for CLIP's tokenizer). Sequences shorter
    than the context (tokens cut after the batch's last end-of-text token, as the encoder build does for speed)
    get the first L positions of the positional embedding and causal mask: the tower is causal and pools at the
    end-of-text token, so the cut padding cannot change the features.
    """
    cast_dtype = model.transformer.get_cast_dtype()
    length = embeds.shape[1]
    x = embeds.to(cast_dtype) + model.positional_embedding[:length].to(cast_dtype)
    mask = model.attn_mask[:length, :length] if model.attn_mask is not None else None
    x = model.transformer(x, attn_mask=mask)
    x = model.ln_final(x)
    x = text_global_pool(x, tokens, model.text_pool_type, eos_token_id=getattr(model, "text_eos_id", None))
    if model.text_projection is not None:
        x = model.text_projection(x) if isinstance(model.text_projection, nn.Linear) else x @ model.text_projection
    return x


class RoboticCLIP(AlphaCLIPEncoder):
    """Alpha-CLIP + RGBA adapter; text features depend on two frames (episode's first and current frame)."""

    kind = "robotic"
    text_depends_on_frames = True

    def __init__(
        self, name: str, model: CLIP, backbone: str, model_cfg: dict[str, Any],
        adapter_cfg: AdapterConfig | None = None, seed: int = 0,
    ) -> None:
        super().__init__(name, model, backbone, model_cfg)
        self.adapter_cfg = adapter_cfg or default_adapter_config(backbone)
        self.text_width = int(model.token_embedding.weight.shape[1])
        self.adapter = RGBAAdapter(self.adapter_cfg, self.text_width, seed=seed + 1).to(self.device, self.dtype)

    # ------------------------------------------------------------------------------------- differentiable parts
    def tokenize_with_actions(self, texts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        """-> token ids (B, L) and the action-token mask (B, L) in {0, 1}, on the model's device."""
        rows = [_tokens_and_mask(t, self.context_length) for t in texts]
        tokens = torch.tensor([r[0] for r in rows], dtype=torch.long, device=self.device)
        mask = torch.tensor([r[1] for r in rows], dtype=torch.float32, device=self.device)
        return tokens, mask

    def adapter_input(self, rgb: Any, mask: Any) -> torch.Tensor:
        """(B,H,W,3) frames + (B,H,W) masks -> (B, 4, S_adapter, S_adapter)."""
        size = self.adapter_cfg.image_size
        pixels = self.preprocess_rgb(rgb, size=size)
        return torch.cat([pixels, self.preprocess_mask(mask, pixels.shape[0], size=size)], dim=1)

    def frame_embedding(self, rgb: Any, mask: Any) -> torch.Tensor:
        """Adapter output s(I) (B, text_width); differentiable w.r.t. the adapter."""
        return self.adapter(self.adapter_input(rgb, mask))

    def text_features_from_frame_embeddings(
        self, texts: Sequence[str], s_a: torch.Tensor, s_b: torch.Tensor
    ) -> torch.Tensor:
        """L2-normalised text features with (s_a + s_b) / 2 in the action tokens (``adapter_cfg.substitution``);
        differentiable."""
        tokens, mask = self.tokenize_with_actions(texts)
        embeds = self.model.token_embedding(tokens)
        embeds = substitute_action_tokens(embeds, (s_a + s_b) / 2, mask, self.adapter_cfg.substitution)
        return F.normalize(text_features_from_embeddings(self.model, embeds, tokens).float(), dim=-1)

    def training_forward(
        self, rgb_t1: Any, mask_t1: Any, rgb_t2: Any, mask_t2: Any, texts: Sequence[str]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(v1, v2, p), all L2-normalised: frozen image features of t1, t2 and the frame-conditioned text."""
        with torch.no_grad():  # the image tower is frozen: no graph needed
            v1 = self.encode_image_grad(rgb_t1, mask_t1)
            v2 = self.encode_image_grad(rgb_t2, mask_t2)
        return v1, v2, self.pair_text_features(rgb_t1, mask_t1, rgb_t2, mask_t2, texts)

    def pair_text_features(self, rgb_t1: Any, mask_t1: Any, rgb_t2: Any, mask_t2: Any,
                           texts: Sequence[str]) -> torch.Tensor:
        """The frame-conditioned text of each (t1, t2) pair (with gradients through the adapter)."""
        s1, s2 = self.frame_embedding(rgb_t1, mask_t1), self.frame_embedding(rgb_t2, mask_t2)
        return self.text_features_from_frame_embeddings(texts, s1, s2)

    def encode_image_grad(self, rgb: Any, mask: Any) -> torch.Tensor:
        """``encode_image`` without inference mode (tensors usable in autograd graphs)."""
        pixels = self.preprocess_rgb(rgb)
        return F.normalize(self._image_features(pixels, self.preprocess_mask(mask, pixels.shape[0])).float(), dim=-1)

    # ------------------------------------------------------------------------------------------- frozen API
    def encode_frame_embedding(self, rgb: Any, mask: Any) -> torch.Tensor:
        """Adapter output for frames, under inference mode (the wrapper caches the first frame's)."""
        with torch.inference_mode():
            return self.frame_embedding(rgb, mask)

    def encode_text_with_frame_embeddings(
        self, texts: Sequence[str], s_a: torch.Tensor, s_b: torch.Tensor
    ) -> torch.Tensor:
        with torch.inference_mode():
            return self.text_features_from_frame_embeddings(texts, s_a, s_b)

    # The encoder contract's optional speed-up: the first frame's adapter output, computed once per episode.
    def first_frame_state(self, rgb: Any, mask: Any) -> torch.Tensor:
        """(B, text_width) adapter output of the episodes' first frames."""
        return self.encode_frame_embedding(rgb, mask)

    def encode_text_from_state(self, texts: Sequence[str], state: torch.Tensor, rgb: Any, mask: Any) -> torch.Tensor:
        """Text features from the first frames' adapter output (``first_frame_state``) and the current frames."""
        with torch.inference_mode():
            return self.text_features_from_frame_embeddings(texts, state, self.frame_embedding(rgb, mask))

    def encode_text_with_frames(
        self, texts: Sequence[str], rgb_a: Any, mask_a: Any, rgb_b: Any, mask_b: Any
    ) -> torch.Tensor:
        """Text features with the action tokens replaced by the mean adapter output of frames a (t1) and b (t2)."""
        with torch.inference_mode():
            s_a, s_b = self.frame_embedding(rgb_a, mask_a), self.frame_embedding(rgb_b, mask_b)
            return self.text_features_from_frame_embeddings(texts, s_a, s_b)


def robotic_from_alpha(
    alpha: AlphaCLIPEncoder, *, adapter_cfg: AdapterConfig | None = None, seed: int = 0, name: str = "robotic"
) -> RoboticCLIP:
    """A Robotic-CLIP on a (copy of a) trained Alpha-CLIP, with a fresh seeded adapter: the start of adapter
    training. (``build_encoder`` refuses to load an alpha checkpoint as "robotic": it would have no trained
    adapter.)"""
    if not isinstance(alpha, AlphaCLIPEncoder) or isinstance(alpha, RoboticCLIP):
        raise TypeError(f"robotic_from_alpha needs an Alpha-CLIP encoder, got {type(alpha).__name__}")
    encoder = RoboticCLIP(name, copy.deepcopy(alpha.model), alpha.backbone, copy.deepcopy(alpha.model_cfg),
                          adapter_cfg=adapter_cfg, seed=seed)
    encoder.weights = alpha.weights
    encoder.provenance = {"alpha": {"weights": alpha.weights, **alpha.provenance}}
    return encoder.to(device=alpha.device, dtype=alpha.dtype).freeze()


@lru_cache(maxsize=4096)
def _tokens_and_mask(text: str, context_length: int) -> tuple[list[int], list[int]]:
    """Token ids and action mask of one text (cached: the wrapper asks for the same instruction every step)."""
    from .base import get_tokenizer

    tokenizer = get_tokenizer(context_length)
    ids = tokenizer([text])[0].tolist()
    mask = [0] * context_length
    for p in action_token_positions(text, tokenizer, context_length):
        mask[p] = 1
    return ids, mask
