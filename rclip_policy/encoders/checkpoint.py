"""Our own encoder checkpoints: ``NAME.safetensors`` (tensors) + ``NAME.json`` (everything else).

The JSON holds::

    {"format": "rclip-bench-encoder", "format_version": 1,
     "kind": "clip" | "alpha" | "robotic", "name": registry name, "backbone": open_clip config name,
     "model_cfg": the open_clip config (so the file loads even where that name is not registered),
     "adapter": AdapterConfig fields or null, "preprocess": resize/normalisation/tokenizer facts,
     "weights_source": what the weights were built from, "sha256": of the safetensors file,
     "provenance": free-form (data recipe, seeds, commit, metrics, ...)}

Every way of failing to load (no safetensors beside the JSON, corrupt or edited file, wrong kind, keys that do
not fit) raises :class:`CheckpointError` saying which; a checkpoint with neither file is ``MissingWeightsError``.

**Deduplicated (shipped) format, format_version 2.** ``save_encoder(..., base=B, storage_dtype=torch.float16)``
stores tensors in fp16 and only those that differ from the checkpoint ``B`` (compared after the same rounding);
the JSON then gains::

    "storage_dtype": "float16",
    "base": {"file": "clip-mini.safetensors", "sha256": <of that file>, "name": ..., "kind": ...}

``base.file`` is relative to the checkpoint's own folder, and a base may itself have a base (``robotic-mini`` ->
``alpha-mini`` -> ``clip-mini``). Loading reads the chain, checks every sha256, overlays each file's tensors on its
base's and loads the full state dict strictly, so ``alpha-mini`` holds only its visual tower (the text tower is
clip-mini's, frozen during the Alpha-CLIP stage) and ``robotic-mini`` only its adapter. Loading a file without
``base``/``storage_dtype`` (format_version 1) is unchanged.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from rclip_policy.common.hashing import config_hash, file_sha256
from rclip_policy.common.io import atomic_path, atomic_write_json

from .base import FrozenEncoder
from .clip import create_clip_model, is_supported_config, load_state_dict_strict
from .configs import AdapterConfig, config_registry, register_config
from .errors import CheckpointError, MissingWeightsError
from .kinds import KINDS, make_encoder

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "checkpoint_paths",
    "is_encoder_checkpoint",
    "read_checkpoint_config",
    "read_full_state_dict",
    "checkpoint_chain",
    "save_encoder",
    "load_encoder",
]

FORMAT = "rclip-bench-encoder"
FORMAT_VERSION = 1
DEDUP_FORMAT_VERSION = 2  # files with a "base" and/or a storage dtype
_MAX_BASE_CHAIN = 8


def checkpoint_paths(path: str | Path) -> tuple[Path, Path]:
    """(safetensors, json) for ``path`` given with either suffix or none."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in (".safetensors", ".json") else path
    return stem.with_name(stem.name + ".safetensors"), stem.with_name(stem.name + ".json")


def is_encoder_checkpoint(path: str | Path) -> bool:
    """Whether ``path`` names one of our checkpoints (its JSON says so)."""
    _, js = checkpoint_paths(path)
    try:
        return json.loads(js.read_text()).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def _rounded(t: torch.Tensor, dtype: torch.dtype | None) -> torch.Tensor:
    t = t.detach().to("cpu")
    return (t.to(dtype) if dtype is not None and t.is_floating_point() else t).contiguous()


def save_encoder(
    encoder: FrozenEncoder, path: str | Path, provenance: dict[str, Any] | None = None, *,
    base: str | Path | None = None, storage_dtype: torch.dtype | None = None,
) -> Path:
    """Write ``encoder`` as safetensors + JSON; returns the safetensors path.

    Args:
        provenance: free-form metadata (default: ``encoder.provenance``).
        base: an existing checkpoint; only the tensors that differ from its (full, chain-resolved) state dict
            are written, and the JSON refers to it by file name (it must stay in the same folder) and sha256.
        storage_dtype: store floating tensors in this dtype (e.g. ``torch.float16``); loading casts them back
            to the dtype asked for. The comparison with ``base`` is made after this rounding.
    """
    from safetensors.torch import save_file

    st, js = checkpoint_paths(path)
    st.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: _rounded(v, storage_dtype) for k, v in encoder.state_dict().items()}
    base_info = None
    if base is not None:
        base_st, _ = checkpoint_paths(base)
        if base_st.resolve().parent != st.resolve().parent:
            raise CheckpointError(f"base {base_st} must be in the same folder as {st} (it is referred to by name)")
        base_config = read_checkpoint_config(base_st)
        base_sd = read_full_state_dict(base_st)
        tensors = {k: v for k, v in tensors.items()
                   if k not in base_sd or base_sd[k].shape != v.shape or base_sd[k].dtype != v.dtype
                   or not torch.equal(base_sd[k], v)}
        base_info = {"file": base_st.name, "sha256": file_sha256(base_st), "name": base_config.get("name"),
                     "kind": base_config.get("kind")}
    with atomic_path(st) as tmp:  # never a half-written file under the real name (mode 0644: package data)
        save_file(tensors, str(tmp), metadata={"format": FORMAT, "kind": encoder.kind})
    adapter = getattr(encoder, "adapter_cfg", None)
    dedup = base_info is not None or storage_dtype is not None
    config = {
        "format": FORMAT,
        "format_version": DEDUP_FORMAT_VERSION if dedup else FORMAT_VERSION,
        "kind": encoder.kind,
        "name": encoder.name,
        "backbone": encoder.backbone,
        "model_cfg": encoder.model_cfg,
        "adapter": adapter.to_dict() if adapter is not None else None,
        "preprocess": encoder.preprocess_config(),
        "weights_source": encoder.weights,
        "dtype": str(encoder.dtype).replace("torch.", ""),
        "sha256": file_sha256(st),
        "provenance": dict(provenance if provenance is not None else encoder.provenance),
    }
    if dedup:
        config["storage_dtype"] = str(storage_dtype or encoder.dtype).replace("torch.", "")
        config["base"] = base_info
        config["stored_keys"] = len(tensors)
    atomic_write_json(js, config)
    return st


def read_checkpoint_config(path: str | Path) -> dict[str, Any]:
    """The JSON half of a checkpoint, validated; both files must exist."""
    st, js = checkpoint_paths(path)
    if not js.is_file() and not st.is_file():
        raise MissingWeightsError(f"no encoder checkpoint at {st} (+ {js.name})")
    if not js.is_file():
        raise CheckpointError(f"{st} has no JSON config beside it ({js.name}); it is not a complete checkpoint")
    if not st.is_file():
        raise CheckpointError(f"{js} is a checkpoint config without its weights: {st.name} is missing")
    try:
        config = json.loads(js.read_text())
    except ValueError as e:
        raise CheckpointError(f"{js} is not valid JSON ({e})") from e
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise CheckpointError(f"{js} is not an rclip-bench encoder checkpoint (format != {FORMAT!r})")
    if config.get("kind") not in KINDS:
        raise CheckpointError(f"{js}: unknown encoder kind {config.get('kind')!r}")
    return config


def _registered_backbone(name: str, model_cfg: dict[str, Any]) -> str:
    """The checkpoint's backbone name, registered with its saved config (under a new name if ours differs)."""
    cfg = {k: v for k, v in model_cfg.items() if k != "quick_gelu"}
    known = config_registry().get(name)
    if known is not None and {k: v for k, v in known.items() if k != "quick_gelu"} == cfg:
        return name
    if not is_supported_config(cfg):
        raise CheckpointError(f"checkpoint backbone {name!r} is neither a plain open_clip ViT nor a ModifiedResNet "
                              "CLIP config")
    if known is not None:
        name = f"{name}-ckpt-{config_hash(cfg, length=8, algorithm='sha1', compact=False)}"
    register_config(name, cfg)
    return name


def _read_tensors(st: Path, config: dict[str, Any]) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    if config.get("sha256") and file_sha256(st) != config["sha256"]:
        raise CheckpointError(f"{st} does not match the sha256 in its JSON: corrupt or replaced")
    try:
        return load_file(str(st))
    except Exception as e:  # safetensors raises SafetensorError / OSError / ValueError on a bad file
        raise CheckpointError(f"{st} is not a readable safetensors file ({type(e).__name__}: {e})") from e


def checkpoint_chain(path: str | Path) -> list[tuple[Path, dict[str, Any]]]:
    """[(safetensors, config)] from ``path`` down through its ``base`` references (the file itself first).

    Raises CheckpointError when a base is missing, was replaced (sha256 differs from the one recorded) or the
    chain loops."""
    st, _ = checkpoint_paths(path)
    chain = [(st, read_checkpoint_config(st))]
    while chain[-1][1].get("base"):
        ref, here = chain[-1][1]["base"], chain[-1][0]
        if len(chain) > _MAX_BASE_CHAIN:
            raise CheckpointError(f"{st}: base chain longer than {_MAX_BASE_CHAIN} (a loop?)")
        base_st = here.parent / str(ref.get("file", ""))
        if not base_st.is_file():
            raise CheckpointError(f"{here} refers to base weights {base_st.name}, which are missing beside it "
                                  "(shipped checkpoints are stored as differences from their base)")
        if ref.get("sha256") and file_sha256(base_st) != ref["sha256"]:
            raise CheckpointError(f"{here} was saved on top of a different {base_st.name} (sha256 differs): "
                                  "rebuild it, e.g. `rclip-bench encoders build --stage all`")
        chain.append((base_st, read_checkpoint_config(base_st)))
    return chain


def read_full_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """The full state dict of a checkpoint: its base chain's tensors overlaid in order (base first), stored
    dtypes kept."""
    sd: dict[str, torch.Tensor] = {}
    for st, config in reversed(checkpoint_chain(path)):
        sd.update(_read_tensors(st, config))
    return sd


def _adapter_config(config: dict[str, Any]) -> AdapterConfig | None:
    """The saved adapter config. Files written before ``AdapterConfig.substitution`` existed kept the mode in
    their provenance (``substitution`` / ``experimental_substitution``): honour it rather than silently replace."""
    if not config.get("adapter"):
        return None
    fields = dict(config["adapter"])
    prov = config.get("provenance") or {}
    if "substitution" not in fields:
        fields["substitution"] = prov.get("experimental_substitution") or prov.get("substitution") or "replace"
    try:
        return AdapterConfig(**fields)
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint {config.get('name')!r}: bad adapter config {fields} ({e})") from e


def load_encoder(
    path: str | Path, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32, *,
    kind: str | None = None, name: str | None = None,
) -> FrozenEncoder:
    """Load a checkpoint written by :func:`save_encoder` (frozen, on ``device`` in ``dtype``).

    Args:
        kind: the kind the caller needs ("clip", "alpha", "robotic"); a checkpoint of another kind is an error.
        name: registry name to give the encoder (default: the one saved).
    """
    st, _ = checkpoint_paths(path)
    config = read_checkpoint_config(path)
    if kind is not None and config["kind"] != kind:
        raise CheckpointError(f"{st} holds a {config['kind']!r} encoder, but a {kind!r} encoder was asked for")
    backbone = _registered_backbone(config["backbone"], config["model_cfg"])
    model, model_cfg = create_clip_model(backbone, quick_gelu=bool(config["model_cfg"].get("quick_gelu")))
    adapter = _adapter_config(config)
    encoder = make_encoder(config["kind"], name or config["name"], model, config["backbone"], model_cfg,
                           adapter_cfg=adapter)
    sd = read_full_state_dict(st)
    own = encoder.state_dict()
    sd = {k: (v.to(own[k].dtype) if k in own and v.is_floating_point() else v) for k, v in sd.items()}
    load_state_dict_strict(encoder, sd, f"checkpoint {st}")
    encoder.weights = config.get("weights_source") or f"file:{st}"
    encoder.provenance = dict(config.get("provenance") or {})
    return encoder.to(device=device, dtype=dtype).freeze()
