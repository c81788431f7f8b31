"""Alpha-CLIP on open_clip: a ViT whose patch embedding adds a convolution over the mask channel (or a ResNet
whose first stem convolution does).

``AlphaVisionTransformer`` is a subclass of open_clip's ``VisionTransformer`` that *adopts* an existing tower
(same submodules and parameters, so state-dict keys stay open_clip's) and adds
``conv1_alpha = Conv2d(1, width, kernel=patch, stride=patch, bias=False)``, zero-initialised. The patch tokens
become ``conv1(rgb) + conv1_alpha(alpha)`` before the class token and positional embedding (as in SunzeY/AlphaCLIP),
so a zero ``conv1_alpha`` reproduces CLIP exactly. Nothing in open_clip is patched: only our instance changes.

``AlphaModifiedResNet`` does the same for open_clip's ``ModifiedResNet`` (CLIP's RN family, build v5's tower):
``conv1_alpha = Conv2d(1, width // 2, 3, stride 2, padding 1, bias=False)`` beside the stem's first convolution,
zero-initialised, added before its batch norm. The official Alpha-CLIP releases ViTs only, so this is our
extension by the same rule (the mask enters where the pixels first meet a learnt filter); official checkpoints
still load into ViTs only.

Mask preprocessing follows the official transform (binary mask -> 0..1 -> resize -> Normalize(0.5, 0.26); no mask =
whole-image mask); see :meth:`FrozenEncoder.preprocess_mask`. Official checkpoints (visual tower only, OpenAI key
names, ``attn.in_proj.weight`` instead of ``attn.in_proj_weight``) load with :func:`load_official_alpha_visual`.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from open_clip.model import CLIP
from open_clip.modified_resnet import ModifiedResNet
from open_clip.transformer import VisionTransformer, _expand_token
from torch import nn

from .base import FrozenEncoder
from .clip import load_state_dict_strict
from .errors import CheckpointError

__all__ = [
    "AlphaVisionTransformer",
    "AlphaModifiedResNet",
    "AlphaCLIPEncoder",
    "add_alpha_channel",
    "convert_official_alpha_keys",
    "is_official_alpha_visual",
    "load_official_alpha_visual",
    "alpha_finetune_param_groups",
    "ALPHA_LR",
    "ALPHA_REST_LR_SCALE",
]

# Alpha-CLIP's fine-tuning recipe: lr 4e-5 for conv1_alpha, 0.01x that for the rest of the visual tower.
ALPHA_LR = 4e-5
ALPHA_REST_LR_SCALE = 0.01


def _adopt(cls: type, tower: nn.Module) -> Any:
    """A ``cls`` instance sharing ``tower``'s attributes, parameters, buffers and submodules (so state-dict keys
    stay open_clip's), plus a zero ``conv1_alpha`` shaped like ``tower.conv1`` but over one channel."""
    obj = cls.__new__(cls)
    nn.Module.__init__(obj)
    for key, value in tower.__dict__.items():  # plain attributes: image_size, grid_size, pool_type, ...
        if not key.startswith("_") and key != "training":  # "_*": nn.Module's own bookkeeping
            obj.__dict__[key] = value
    for name, p in tower._parameters.items():
        obj.register_parameter(name, p)
    for name, b in tower._buffers.items():
        obj.register_buffer(name, b, persistent=name not in tower._non_persistent_buffers_set)
    for name, m in tower._modules.items():
        obj.add_module(name, m)
    conv = tower.conv1
    obj.conv1_alpha = nn.Conv2d(1, conv.out_channels, kernel_size=conv.kernel_size, stride=conv.stride,
                                padding=conv.padding, bias=False, device=conv.weight.device, dtype=conv.weight.dtype)
    nn.init.zeros_(obj.conv1_alpha.weight)
    obj.train(tower.training)
    return obj


class _AlphaTower:
    """``adopt``: wrap an existing open_clip tower of exactly ``_base``'s type, sharing its modules/parameters,
    and add a zero ``conv1_alpha``."""

    _base: ClassVar[type]

    @classmethod
    def adopt(cls, tower: nn.Module) -> Any:
        if type(tower) is not cls._base:
            raise TypeError(f"expected an open_clip {cls._base.__name__}, got {type(tower).__name__}")
        return _adopt(cls, tower)


class AlphaVisionTransformer(_AlphaTower, VisionTransformer):
    """open_clip ViT + ``conv1_alpha``; ``forward(x, alpha=None)`` (None: plain CLIP)."""

    _base = VisionTransformer

    def _embeds(self, x: torch.Tensor, alpha: torch.Tensor | None = None) -> torch.Tensor:
        # Same as open_clip's VisionTransformer._embeds, plus the alpha conv on the patch tokens.
        x = self.conv1(x)
        if alpha is not None:
            x = x + self.conv1_alpha(alpha.to(x.dtype))
        x = x.reshape(x.shape[0], x.shape[1], -1).permute(0, 2, 1)
        x = torch.cat([_expand_token(self.class_embedding, x.shape[0]).to(x.dtype), x], dim=1)
        x = x + self.positional_embedding.to(x.dtype)
        x = self.patch_dropout(x)
        return self.ln_pre(x)

    def forward(self, x: torch.Tensor, alpha: torch.Tensor | None = None) -> torch.Tensor:
        x = self.transformer(self._embeds(x, alpha))
        pooled, tokens = self._pool(x)
        if self.proj is not None:
            pooled = pooled @ self.proj
        return (pooled, tokens) if self.output_tokens else pooled


class AlphaModifiedResNet(_AlphaTower, ModifiedResNet):
    """open_clip ModifiedResNet + ``conv1_alpha`` beside the stem's first convolution; ``forward(x, alpha=None)``."""

    _base = ModifiedResNet

    def forward(self, x: torch.Tensor, alpha: torch.Tensor | None = None) -> torch.Tensor:
        x = self.conv1(x)  # ModifiedResNet.stem, with the alpha conv added before the first batch norm
        if alpha is not None:
            x = x + self.conv1_alpha(alpha.to(x.dtype))
        x = self.act1(self.bn1(x))
        x = self.act2(self.bn2(self.conv2(x)))
        x = self.act3(self.bn3(self.conv3(x)))
        x = self.avgpool(x)
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return self.attnpool(x)


_ALPHA_TOWERS: dict[type, type] = {VisionTransformer: AlphaVisionTransformer, ModifiedResNet: AlphaModifiedResNet}


def add_alpha_channel(model: CLIP) -> CLIP:
    """Give a CLIP model an Alpha-CLIP visual tower (in place; idempotent): ViT or ModifiedResNet."""
    if isinstance(model.visual, tuple(_ALPHA_TOWERS.values())):
        return model
    alpha_cls = _ALPHA_TOWERS.get(type(model.visual))
    if alpha_cls is None:
        raise TypeError(f"no Alpha-CLIP form of a {type(model.visual).__name__} image tower; supported: "
                        + ", ".join(t.__name__ for t in _ALPHA_TOWERS))
    model.visual = alpha_cls.adopt(model.visual)
    return model


class AlphaCLIPEncoder(FrozenEncoder):
    """Alpha-CLIP: the mask (None = whole image) enters the image tower through ``conv1_alpha``."""

    kind = "alpha"
    uses_mask = True

    def __init__(self, name: str, model: CLIP, backbone: str, model_cfg: dict[str, Any]) -> None:
        super().__init__(name, add_alpha_channel(model), backbone, model_cfg)

    def _image_features(self, pixels: torch.Tensor, alpha: torch.Tensor | None) -> torch.Tensor:
        return self.model.visual(pixels, alpha)


# ------------------------------------------------------------------------------------------ official weights
def is_official_alpha_visual(sd: dict[str, torch.Tensor]) -> bool:
    """A visual-tower-only Alpha-CLIP state dict (official release layout, with or without ``visual.``)."""
    keys = {k[len("visual."):] if k.startswith("visual.") else k for k in sd}
    return "conv1_alpha.weight" in keys and "token_embedding.weight" not in keys and "proj" in keys


def convert_official_alpha_keys(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Official (OpenAI-named) Alpha-CLIP visual keys -> open_clip ``VisionTransformer`` keys.

    The only renames: ``attn.in_proj.weight|bias`` -> ``attn.in_proj_weight|bias`` (the official code splits
    nn.MultiheadAttention's packed projection into a Linear), plus dropping ``visual.``/``module.`` prefixes.
    """
    out = {}
    for key, value in sd.items():
        for prefix in ("module.", "visual."):
            key = key[len(prefix):] if key.startswith(prefix) else key
        key = key.replace(".attn.in_proj.weight", ".attn.in_proj_weight").replace(".attn.in_proj.bias",
                                                                                  ".attn.in_proj_bias")
        out[key] = value
    return out


def load_official_alpha_visual(model: CLIP, sd: dict[str, torch.Tensor], what: str = "Alpha-CLIP checkpoint") -> None:
    """Load an official Alpha-CLIP visual-tower checkpoint into ``model.visual`` (strict; names bad keys)."""
    add_alpha_channel(model)
    converted = convert_official_alpha_keys(sd)
    if "conv1_alpha.weight" not in converted:
        raise CheckpointError(f"{what}: no conv1_alpha.weight, so not an Alpha-CLIP visual checkpoint")
    load_state_dict_strict(model.visual, converted, what)


def alpha_finetune_param_groups(
    encoder_or_model: FrozenEncoder | CLIP, lr: float = ALPHA_LR, rest_scale: float = ALPHA_REST_LR_SCALE
) -> list[dict[str, Any]]:
    """Optimizer param groups for Alpha-CLIP's recipe: ``conv1_alpha`` at ``lr``, the rest of the visual tower
    at ``lr * rest_scale``. The text tower is not included (it stays frozen). Sets ``requires_grad`` on them."""
    model = encoder_or_model.model if isinstance(encoder_or_model, FrozenEncoder) else encoder_or_model
    visual = add_alpha_channel(model).visual
    alpha = [visual.conv1_alpha.weight]
    rest = [p for n, p in visual.named_parameters() if not n.startswith("conv1_alpha.")]
    for p in alpha + rest:
        p.requires_grad_(True)
    return [
        {"params": alpha, "lr": lr, "name": "conv1_alpha"},
        {"params": rest, "lr": lr * rest_scale, "name": "visual_rest"},
    ]
