"""Adapters that turn models which are not open_clip CLIPs into contract-following encoders.

* :class:`ModuleEncoder`: any ``torch.nn.Module`` (or callable) mapping a normalised ``(B, 3, S, S)`` float batch to
  ``(B, D)`` features, with the preprocessing given by the user (:class:`ImagePreprocess`). Image-only.
* :func:`timm_encoder`: any ``timm.create_model`` image model (DINOv2 ViT-S/14, ResNet-50, ...) with its own data
  config (input size, mean / std, interpolation) for preprocessing; ``--encoder timm:<model name>``, or
  ``timm:<model name>@<size>`` for another input size (ViTs are built at that size, their position embeddings
  resampled by timm; e.g. DINOv2's 518 px default costs ~5x more than 224 px on a CPU).

Weights of a timm model: ``hub`` (default: the model's pretrained weights; needs the network, and offline fails at
once with :class:`WeightsUnavailableError`), ``file:<path>`` (a local state dict / safetensors file, checked
strictly), or ``random`` (seeded random initialisation: what the tests use).

Both are frozen (``eval()``, no grad, ``inference_mode``) and run on the device they are built on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from rclip_policy.common.errors import CheckpointError, UnknownNameError, WeightsUnavailableError
from rclip_policy.common.hashing import config_hash

from .digest import state_digest
from .names import TIMM_PREFIX, parse_timm_name

__all__ = ["ImagePreprocess", "ModuleEncoder", "timm_encoder", "parse_timm_name", "TIMM_PREFIX"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class ImagePreprocess:
    """How raw uint8 frames become a model's input: resize straight to ``size`` x ``size`` (no crop: the kitchen
    camera frames the whole scene), scale to [0, 1], normalise with ``mean`` / ``std``.

    Attributes:
        size: input resolution.
        mean / std: per-channel normalisation (ImageNet's by default).
        interpolation: ``bicubic``, ``bilinear`` or ``nearest`` (torch ``interpolate`` modes; antialiased).
    """

    size: int = 224
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD
    interpolation: str = "bicubic"

    def __call__(self, rgb: Any, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
        """(B,H,W,3) uint8 -> (B,3,S,S) normalised, in ``dtype`` on ``device``."""
        x = torch.as_tensor(np.ascontiguousarray(rgb) if not isinstance(rgb, torch.Tensor) else rgb, device=device)
        if x.ndim == 3:
            x = x.unsqueeze(0)
        if x.ndim != 4 or x.shape[-1] != 3:
            raise ValueError(f"rgb must be (B,H,W,3) uint8, got shape {tuple(x.shape)}")
        x = x.permute(0, 3, 1, 2).float() / 255.0
        if x.shape[-2:] != (self.size, self.size):
            mode = self.interpolation if self.interpolation in ("bicubic", "bilinear", "nearest") else "bicubic"
            x = F.interpolate(x, size=(self.size, self.size), mode=mode,
                              antialias=mode != "nearest", align_corners=False if mode != "nearest" else None)
            x = x.clamp_(0.0, 1.0)
        mean = torch.tensor(self.mean, device=device).view(1, 3, 1, 1)
        std = torch.tensor(self.std, device=device).view(1, 3, 1, 1)
        return ((x - mean) / std).to(dtype)


class ModuleEncoder(nn.Module):
    """An image-only encoder around a plain module or callable: ``features = model(preprocess(rgb))``.

    The front door for your own model: ``ModuleEncoder(model, ImagePreprocess(size=224), "my-model")`` follows the
    encoder contract (docs/plugins.md); pair it with a text source (``text_encoder`` / ``text="onehot"``).

    Args:
        model: maps a normalised (B, 3, S, S) batch to (B, D) features (a tuple/list output: its first element).
        preprocess: the frame preprocessing (resize, normalisation).
        name: the display / registry name.
        embed_dim: D; probed with one dummy frame when not given.
        weights: a description of where the weights came from (shown in records).
        normalize: L2-normalise the features (as the CLIP-family encoders do).
        device / dtype: where the model runs (it is moved there).
    """

    uses_mask = False
    has_text = False
    text_depends_on_frames = False

    def __init__(self, model: nn.Module | Callable[[torch.Tensor], Any], preprocess: ImagePreprocess,
                 name: str = "module", *, embed_dim: int | None = None, weights: str = "user",
                 normalize: bool = True, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32) -> None:
        super().__init__()
        self.name, self.preprocess, self.weights, self.normalize = name, preprocess, weights, normalize
        self.normalized = normalize  # the contract's flag: outputs are unit vectors
        self._device, self._dtype = torch.device(device), dtype
        if isinstance(model, nn.Module):
            self.model = model.to(device=self._device, dtype=dtype).eval().requires_grad_(False)
        else:
            self._callable = model
        self.embed_dim = int(embed_dim) if embed_dim is not None else self._probe_dim()

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        fn = self.model if "model" in self._modules else self._callable
        out = fn(x)
        return out[0] if isinstance(out, (tuple, list)) else out

    def _probe_dim(self) -> int:
        out = self.encode_image(np.zeros((1, self.preprocess.size, self.preprocess.size, 3), np.uint8))
        if out.ndim != 2:
            raise ValueError(f"encoder {self.name!r}: the model returned shape {tuple(out.shape)}, expected (B, D);"
                             " pool its output to one vector per image (e.g. timm's num_classes=0)")
        return int(out.shape[1])

    @property
    def device(self) -> torch.device:
        return self._device

    @property
    def fingerprint(self) -> str:
        """Weights (a digest of the module's state, or the callable's name) + preprocessing."""
        state = (state_digest(self.model) if "model" in self._modules
                 else f"{getattr(self._callable, '__module__', '')}.{getattr(self._callable, '__qualname__', '')}")
        parts = {"name": self.name, "state": state, "preprocess": asdict(self.preprocess), "normalize": self.normalize}
        return config_hash(parts, length=16, algorithm="sha1", compact=False)

    def encode_image(self, rgb: Any, mask: Any = None) -> torch.Tensor:
        """(B,H,W,3) uint8 -> (B, D) float32 features (the mask is ignored: an image-only model)."""
        with torch.inference_mode():
            feats = self._forward(self.preprocess(rgb, self._device, self._dtype)).float()
            return F.normalize(feats, dim=-1) if self.normalize else feats

    def __repr__(self) -> str:  # not the whole module tree
        return f"ModuleEncoder(name={self.name!r}, embed_dim={self.embed_dim}, weights={self.weights!r})"


# ---------------------------------------------------------------------------------------------------- timm
def _timm() -> Any:
    try:
        import timm  # noqa: PLC0415 - optional heavy import, only for timm: encoders
    except ImportError as e:  # pragma: no cover - timm is a dependency; a broken install lands here
        raise UnknownNameError(f"timm encoders need the timm package ({e}); pip install timm") from e
    return timm


def _create(timm: Any, model_name: str, size: int | None, **kwargs: Any) -> nn.Module:
    if size is None:
        return timm.create_model(model_name, num_classes=0, **kwargs)
    try:  # ViTs take img_size (and resample pretrained position embeddings)
        return timm.create_model(model_name, num_classes=0, img_size=size, **kwargs)
    except TypeError:  # convnets have no img_size: they take any input size
        return timm.create_model(model_name, num_classes=0, **kwargs)


def _timm_model(model_name: str, weights: str, seed: int, size: int | None = None) -> nn.Module:
    timm = _timm()
    if not timm.is_model(model_name):
        close = timm.list_models(f"*{model_name.split('_')[0]}*")[:12]
        raise UnknownNameError(f"timm has no model {model_name!r}; e.g. {', '.join(close) or 'see timm.list_models()'}")
    if weights == "hub":
        from .weights import _offline_env, network_available  # noqa: PLC0415

        if _offline_env() or not network_available():
            raise WeightsUnavailableError(
                f"timm:{model_name} pretrained weights need the network (model hub), which is not reachable. "
                "Pass a local file (--weights file:PATH.safetensors|.pth) or --weights random.")
        return _create(timm, model_name, size, pretrained=True)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = _create(timm, model_name, size, pretrained=False)
    if weights.startswith("file:"):
        from .clip import load_state_dict_strict, read_state_dict  # noqa: PLC0415

        sd, _ = read_state_dict(weights[len("file:"):])
        # a checkpoint saved with its classifier: the pooled-feature model has no head, so drop it
        sd = {k: v for k, v in sd.items() if not k.startswith(("head.", "fc.", "classifier."))
              or k in model.state_dict()}
        load_state_dict_strict(model, sd, f"timm weights {weights}")
    elif weights != "random":
        raise CheckpointError(f"timm weights must be 'hub', 'random' or 'file:<path>', got {weights!r}")
    return model


def timm_encoder(model_name: str, *, weights: str | None = None, device: str | torch.device = "cpu",
                 dtype: torch.dtype = torch.float32, seed: int = 0, image_size: int | None = None) -> ModuleEncoder:
    """A frozen image-only encoder from ``timm.create_model(model_name, num_classes=0)`` (pooled features).

    Preprocessing follows the model's own data config (``timm.data.resolve_data_config``): input size, mean /
    std, interpolation; ``image_size`` (or a ``@<size>`` suffix of ``model_name``) overrides the size.
    ``weights``: ``hub`` (default), ``random`` or ``file:<path>``.
    """
    timm = _timm()
    weights = weights or "hub"
    model_name, suffix_size = parse_timm_name(model_name)
    image_size = image_size or suffix_size
    model = _timm_model(model_name, weights, seed, image_size)
    cfg = timm.data.resolve_data_config({}, model=model)
    size = int(image_size or cfg["input_size"][-1])
    pre = ImagePreprocess(size=size, mean=tuple(float(m) for m in cfg["mean"]),
                          std=tuple(float(s) for s in cfg["std"]), interpolation=str(cfg.get("interpolation", "bicubic")))
    name = f"{TIMM_PREFIX}{model_name}" + (f"@{image_size}" if image_size else "")
    return ModuleEncoder(model, pre, name=name, embed_dim=int(model.num_features),
                         weights=weights, device=device, dtype=dtype)
