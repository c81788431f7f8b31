"""CLIP on open_clip: seeded model creation from a registered config, and import of raw weight files.

Weight files (``file:<path>``) may be an open_clip state dict (``.pt``/``.pth``/``.bin``, optionally wrapped in
``{"state_dict": ...}`` with DDP ``module.`` prefixes), a ``.safetensors`` file, or an OpenAI CLIP file (the
TorchScript archive or its state dict). OpenAI weights are recognised by their TorchScript container or their
``input_resolution``/``context_length``/``vocab_size`` entries and get QuickGELU (they were trained with it; open_clip
defaults to nn.GELU). The architecture is read off the tensor shapes the way open_clip's
``build_model_from_openai_state_dict`` does, then matched against the registered configs (the requested backbone
first, so its head count is kept); a shape set that matches no config is registered as an inferred config with
OpenAI's convention of 64-wide heads.
"""

from __future__ import annotations

import logging
import re
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import open_clip
import torch
from open_clip.model import CLIP, CLIPTextCfg, CLIPVisionCfg

from .base import FrozenEncoder
from .configs import config_registry, get_model_config, register_config, register_model_configs
from .errors import CheckpointError

__all__ = [
    "CLIPEncoder",
    "create_clip_model",
    "read_state_dict",
    "load_state_dict_strict",
    "clip_model_from_state_dict",
    "arch_from_state_dict",
    "arch_from_config",
    "is_resnet_config",
    "is_supported_config",
    "backbone_for_state_dict",
    "OPENAI_EXTRA_KEYS",
]

# Non-tensor entries of OpenAI's TorchScript state dicts (open_clip drops them too).
OPENAI_EXTRA_KEYS = ("input_resolution", "context_length", "vocab_size")
_PLAIN_VISION_KEYS = {"image_size", "layers", "width", "patch_size", "head_width", "mlp_ratio"}
_PLAIN_TEXT_KEYS = {"context_length", "vocab_size", "width", "heads", "layers", "mlp_ratio"}


class CLIPEncoder(FrozenEncoder):
    """Plain CLIP: image features ignore the mask; text features ignore frames."""

    kind = "clip"


@contextmanager
def _quiet_open_clip() -> Iterator[None]:
    """Hide open_clip's 'No pretrained weights loaded' warning: we load weights ourselves right after."""
    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)
    try:
        yield
    finally:
        logging.disable(previous)


def create_clip_model(backbone: str, *, seed: int = 0, quick_gelu: bool = False) -> tuple[CLIP, dict[str, Any]]:
    """A randomly initialised open_clip CLIP from a registered config, seeded without touching the global RNG.

    Returns the model (fp32, CPU, eval) and the model config dict it was built from (``quick_gelu`` folded in).
    """
    register_model_configs()
    cfg = get_model_config(backbone)
    if not is_supported_config(cfg):
        raise ValueError(f"backbone {backbone!r} is neither a plain open_clip ViT CLIP nor a plain ModifiedResNet "
                         "CLIP (the 'RN' family); only those are supported")
    quick_gelu = bool(quick_gelu or cfg.get("quick_gelu", False))
    with torch.random.fork_rng(devices=[]), _quiet_open_clip():
        torch.manual_seed(seed)
        model = open_clip.create_model(backbone, pretrained=None, force_quick_gelu=quick_gelu)
    cfg["quick_gelu"] = quick_gelu
    return model.eval(), cfg


# ------------------------------------------------------------------------------------------------ reading files
def _is_torchscript(path: Path) -> bool:
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as zf:
        return any(n.endswith("constants.pkl") or "/code/" in n for n in zf.namelist())


def _load_any(path: Path) -> tuple[dict[str, torch.Tensor], bool]:
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path)), False
    if _is_torchscript(path):
        return dict(torch.jit.load(str(path), map_location="cpu").state_dict()), True
    obj = torch.load(str(path), map_location="cpu", weights_only=True)
    if isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict):
        raise CheckpointError(f"{path}: holds a {type(obj).__name__}, not a state dict")
    return obj, False


def read_state_dict(path: str | Path) -> tuple[dict[str, torch.Tensor], bool]:
    """Read a weight file -> (state dict, is_openai). Any read failure is a :class:`CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        from .errors import MissingWeightsError

        raise MissingWeightsError(f"weight file {path} does not exist")
    try:
        sd, openai = _load_any(path)
    except CheckpointError:
        raise
    except Exception as e:  # torch / safetensors / zipfile raise many types for a corrupt file
        # one line: torch's own message is a page of weights_only advice that does not apply to a corrupt file
        first = str(e).strip().splitlines()[0][:120] if str(e).strip() else ""
        detail = type(e).__name__ if "weights_only" in str(e) or not first else f"{type(e).__name__}: {first}"
        raise CheckpointError(f"{path}: cannot be read as weights: not a readable safetensors, PyTorch or "
                              f"TorchScript file ({detail}); check the file or download it again") from e
    if sd and all(k.startswith("module.") for k in sd):
        sd = {k[len("module."):]: v for k, v in sd.items()}
    openai = openai or any(k in sd for k in OPENAI_EXTRA_KEYS)
    # attn_mask: open_clip's non-persistent causal-mask buffer, which TorchScript state dicts still carry.
    sd = {k: v for k, v in sd.items() if k not in OPENAI_EXTRA_KEYS and k != "attn_mask"}
    return sd, openai


def load_state_dict_strict(module: torch.nn.Module, sd: dict[str, torch.Tensor], what: str) -> None:
    """``load_state_dict(strict)`` whose failures name every missing / unexpected / mis-shaped key."""
    own = module.state_dict()
    missing = sorted(set(own) - set(sd))
    unexpected = sorted(set(sd) - set(own))
    shapes = [f"{k}: file {tuple(sd[k].shape)} vs model {tuple(own[k].shape)}"
              for k in sorted(set(sd) & set(own)) if sd[k].shape != own[k].shape]
    if missing or unexpected or shapes:
        raise CheckpointError(
            f"{what} does not fit the model: missing keys {missing}; unexpected keys {unexpected}"
            + (f"; shape mismatches {shapes}" if shapes else "")
        )
    module.load_state_dict(sd, strict=True)


# --------------------------------------------------------------------------------------- architecture matching
def arch_from_state_dict(sd: dict[str, torch.Tensor]) -> dict[str, int]:
    """Architecture numbers of a CLIP ViT state dict (what the shapes tell; head counts they cannot)."""
    try:
        conv = sd["visual.conv1.weight"]
        blocks = {m.group(1) for k in sd if (m := re.match(r"visual\.transformer\.resblocks\.(\d+)\.", k))}
        text_blocks = {m.group(1) for k in sd if (m := re.match(r"transformer\.resblocks\.(\d+)\.", k))}
        grid = round((sd["visual.positional_embedding"].shape[0] - 1) ** 0.5)
        return {
            "embed_dim": int(sd["text_projection"].shape[1]),
            "image_size": int(conv.shape[-1] * grid),
            "patch_size": int(conv.shape[-1]),
            "vision_width": int(conv.shape[0]),
            "vision_layers": len(blocks),
            "context_length": int(sd["positional_embedding"].shape[0]),
            "vocab_size": int(sd["token_embedding.weight"].shape[0]),
            "text_width": int(sd["ln_final.weight"].shape[0]),
            "text_layers": len(text_blocks),
        }
    except KeyError as e:
        raise CheckpointError(f"not a CLIP ViT state dict: no {e.args[0]!r} entry") from None


def arch_from_config(cfg: dict[str, Any]) -> dict[str, int] | None:
    """The same numbers from a model config; None for configs that are not plain ViT CLIPs."""
    vcfg, tcfg = cfg.get("vision_cfg", {}), cfg.get("text_cfg", {})
    if set(cfg) - {"embed_dim", "vision_cfg", "text_cfg", "quick_gelu"}:
        return None
    if set(vcfg) - _PLAIN_VISION_KEYS or set(tcfg) - _PLAIN_TEXT_KEYS or not isinstance(vcfg.get("layers", 12), int):
        return None
    v, t = CLIPVisionCfg(**vcfg), CLIPTextCfg(**tcfg)
    return {
        "embed_dim": int(cfg["embed_dim"]),
        "image_size": int(v.image_size),
        "patch_size": int(v.patch_size),
        "vision_width": int(v.width),
        "vision_layers": int(v.layers),
        "context_length": int(t.context_length),
        "vocab_size": int(t.vocab_size),
        "text_width": int(t.width),
        "text_layers": int(t.layers),
    }


_RESNET_VISION_KEYS = {"image_size", "layers", "width", "head_width"}


def is_resnet_config(cfg: dict[str, Any]) -> bool:
    """A plain open_clip ModifiedResNet CLIP config (``vision_cfg.layers`` a list of 4 block counts, CLIP's RN50
    family; open_clip builds a ``ModifiedResNet`` image tower for it) with a plain text tower."""
    vcfg, tcfg = cfg.get("vision_cfg", {}), cfg.get("text_cfg", {})
    vcfg = {k: v for k, v in vcfg.items() if not (k == "patch_size" and v is None)}  # open_clip's RN50: None
    layers = vcfg.get("layers")
    return (not set(cfg) - {"embed_dim", "vision_cfg", "text_cfg", "quick_gelu"}
            and not set(vcfg) - _RESNET_VISION_KEYS and not set(tcfg) - _PLAIN_TEXT_KEYS
            and isinstance(layers, (list, tuple)) and len(layers) == 4)


def is_supported_config(cfg: dict[str, Any]) -> bool:
    """Whether our encoders build from ``cfg``: a plain ViT CLIP (:func:`arch_from_config`) or a plain
    ModifiedResNet CLIP (:func:`is_resnet_config`). Raw-file import (:func:`backbone_for_state_dict`) reads ViT
    shapes only; ResNet CLIPs load from our own checkpoints and ``random:`` / ``openclip:`` specs."""
    return arch_from_config(cfg) is not None or is_resnet_config(cfg)


def backbone_for_state_dict(sd: dict[str, torch.Tensor], preferred: str | None = None) -> str:
    """A registered config name whose architecture matches the state dict (registering one if none does)."""
    registry = config_registry()
    arch = arch_from_state_dict(sd)
    names = ([preferred] if preferred else []) + [n for n in registry if "quickgelu" not in n]
    for name in names:
        cfg = registry.get(name.replace("/", "-"))
        if cfg is not None and arch_from_config(cfg) == arch:
            return name
    a = arch
    name = (f"inferred-ViT-i{a['image_size']}-p{a['patch_size']}-w{a['vision_width']}-l{a['vision_layers']}"
            f"-t{a['text_width']}x{a['text_layers']}-c{a['context_length']}-e{a['embed_dim']}")
    register_config(name, {
        "embed_dim": a["embed_dim"],
        "vision_cfg": {"image_size": a["image_size"], "layers": a["vision_layers"], "width": a["vision_width"],
                       "patch_size": a["patch_size"], "head_width": min(64, a["vision_width"])},
        "text_cfg": {"context_length": a["context_length"], "vocab_size": a["vocab_size"], "width": a["text_width"],
                     "heads": max(1, a["text_width"] // 64), "layers": a["text_layers"]},
    })
    return name


def clip_model_from_state_dict(
    sd: dict[str, torch.Tensor], *, openai: bool, preferred: str | None = None, what: str = "state dict"
) -> tuple[CLIP, str, dict[str, Any]]:
    """Build the matching open_clip CLIP and load a full CLIP state dict into it -> (model, backbone, cfg)."""
    backbone = backbone_for_state_dict(sd, preferred)
    model, cfg = create_clip_model(backbone, quick_gelu=openai)
    sd = dict(sd)
    if "logit_scale" in sd and sd["logit_scale"].ndim != model.logit_scale.ndim:
        sd["logit_scale"] = sd["logit_scale"].reshape(model.logit_scale.shape)
    load_state_dict_strict(model, sd, what)
    return model, backbone, cfg
