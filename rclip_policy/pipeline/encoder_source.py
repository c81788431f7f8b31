"""Which frozen encoder a run uses (``EncoderChoice``, the encoder part of a kitchen or plan run's settings): its
label (records, tables), its identity (run ids), its dtype and how it is built.

``KitchenRunConfig.encoder`` is a built-in name or alias, a plug-in name, ``timm:<model>[@size]``,
``package.module:factory`` or an encoder object (the encoder contract); ``text_encoder`` / ``text`` choose where the
instruction features come from for image-only encoders (``rclip_policy.encoders.text``). The label is the
canonical name plus ``+text:<source>`` when a text source is set, e.g. ``timm:vit_small_patch14_dinov2+text:clip``,
so the text source shows in the tables and is part of the run id.

Built-in encoders keep the identity they always had (weight spec + the shipped files' content), so the run ids
of published tables are unchanged; text-source and plug-in keys are added only when used.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclip_policy.common.errors import UnknownNameError
from rclip_policy.common.rows import KITCHEN_BASELINES

__all__ = ["EncoderChoice", "encoder_label", "encoder_identity", "check_local_weights", "build_run_encoder",
           "encoder_dtype", "text_terms_note"]



@dataclass(frozen=True)
class EncoderChoice:
    """The encoder part of a run's settings, shared by ``kitchen`` (``KitchenRunConfig.encoder_choice()``),
    ``evaluate`` and ``plan`` (``PlanConfig.encoder_choice()``): what the functions below read, and nothing more
    (a ``KitchenRunConfig`` has these attributes too, so scripts may pass one as it is).

    Attributes:
        encoder: a name (built-in, plug-in, ``timm:...``, ``module:factory``, a baseline) or an encoder object.
        text_encoder: take the instruction features from this encoder's text tower (image-only encoders).
        text: ``encoder`` (the encoder's own tower, or ``text_encoder``'s) or ``onehot``.
        weights: weight source overriding the encoder's default.
        device: torch device to build it on.
    """

    encoder: Any = "robotic"
    text_encoder: str | None = None
    text: str = "encoder"
    weights: str | None = None
    device: str = "cpu"


def _base_label(encoder: Any) -> str:
    if not isinstance(encoder, str):
        return str(getattr(encoder, "name", type(encoder).__name__))
    key = encoder.strip().lower()
    if key in KITCHEN_BASELINES:
        return key
    from rclip_policy.encoders.names import canonical_name  # noqa: PLC0415 - no torch: names only

    try:
        return canonical_name(encoder)
    except UnknownNameError as err:
        raise UnknownNameError(f"{err}; or the baselines {', '.join(KITCHEN_BASELINES)}") from None


def encoder_label(cfg: EncoderChoice) -> str:
    """The run's encoder label (validated): ``clip``, ``timm:resnet50+text:onehot``, ``proprio``, ..."""
    from rclip_policy.encoders.names import TEXT_SOURCES  # noqa: PLC0415

    base = _base_label(cfg.encoder)
    if cfg.text not in TEXT_SOURCES:
        raise UnknownNameError(f"unknown text source {cfg.text!r}; valid: {', '.join(TEXT_SOURCES)} "
                               "(or --text-encoder NAME for another encoder's text tower)")
    if cfg.text_encoder is None and cfg.text == "encoder":
        return base
    if base in KITCHEN_BASELINES:
        raise ValueError(f"--text-encoder / --text apply to encoders, not to the {base!r} baseline")
    if cfg.text_encoder is not None and cfg.text == "onehot":
        raise ValueError("give either --text onehot or --text-encoder NAME, not both")
    if cfg.text == "onehot":
        return f"{base}+text:onehot"
    text = _base_label(cfg.text_encoder)
    if text in KITCHEN_BASELINES:
        raise ValueError(f"--text-encoder must name an encoder with a text tower, not {text!r}")
    return f"{base}+text:{text}"


def _weights_identity(name: str, weights: str | None) -> dict[str, Any]:
    from rclip_policy.encoders.names import weight_spec  # noqa: PLC0415
    from rclip_policy.encoders.weights import weights_fingerprint  # noqa: PLC0415

    from rclip_policy.encoders.versions import unversioned  # noqa: PLC0415

    spec = weight_spec(name, weights)
    # the files' content, not just their name: a rebuilt or replaced checkpoint gets new run ids; a versioned
    # shipped name (shipped:clip-mini@v2) is identified like the default it was, so the committed ids stay valid
    return {"weights": unversioned(spec), "weights_fingerprint": weights_fingerprint(spec)}


def encoder_identity(cfg: EncoderChoice) -> dict[str, Any]:
    """The encoder's part of the run settings (hashed into the run id)."""
    if isinstance(cfg.encoder, str):
        out = _weights_identity(cfg.encoder, cfg.weights)
    else:  # an object: its contract fingerprint (weights + preprocessing) is what identifies it
        out = {"weights": cfg.weights, "weights_fingerprint": None, "encoder_fingerprint": cfg.encoder.fingerprint}
    if cfg.text == "onehot":
        out["text"] = "onehot"
    elif cfg.text_encoder is not None:
        text = _weights_identity(cfg.text_encoder, None)
        out |= {"text_encoder": _base_label(cfg.text_encoder), "text_weights": text["weights"],
                "text_weights_fingerprint": text["weights_fingerprint"]}
    return out


def check_local_weights(cfg: EncoderChoice) -> None:
    """``MissingWeightsError`` when a ``shipped:`` or ``file:`` weight source of the run's encoders is not on disk.

    File checks only (no model library loaded), so a sweep refuses such a grid before starting any worker; hub
    sources (``openclip:``, timm's ``hub``) are left to the build, which knows whether a network is there."""
    from rclip_policy.common.errors import MissingWeightsError  # noqa: PLC0415
    from rclip_policy.encoders.names import weight_spec  # noqa: PLC0415
    from rclip_policy.encoders.weights import parse_weights, shipped_chain_complete, shipped_path  # noqa: PLC0415

    pairs = [(cfg.encoder, cfg.weights), (cfg.text_encoder, None)]
    for name, weights in pairs:
        if not isinstance(name, str) or name.strip().lower() in KITCHEN_BASELINES:
            continue
        spec = weight_spec(name, weights)
        if not spec:
            continue
        try:
            parts = parse_weights(spec)
        except UnknownNameError:  # a plug-in's own weight string: the plug-in checks it
            continue
        for part in parts:
            if part.scheme == "shipped" and not shipped_chain_complete(shipped_path(part.target, must_exist=False)):
                raise MissingWeightsError(f"encoder {name!r}: shipped weights {part.target!r} (or a base they are "
                                          "stored on) are missing; `rclip-bench encoders build` creates them")
            if part.scheme == "file" and not Path(part.target).is_file():
                raise MissingWeightsError(f"encoder {name!r}: weight file {part.target} does not exist")


def encoder_dtype(device: str) -> str:
    """The frozen encoder's dtype on ``device``: bfloat16 on CUDA (tensor cores; ``benchmarks/gpu_check.sh``
    measures both), float32 elsewhere (so cpu runs keep their results). Its outputs are cast to float32."""
    return "bfloat16" if str(device).startswith("cuda") else "float32"


def build_run_encoder(cfg: EncoderChoice) -> Any:
    """Build (or take) the run's encoder, pair it with its text source and probe it on a small batch.

    Built on ``cfg.device`` in ``encoder_dtype(cfg.device)`` (bfloat16 on CUDA); an encoder object is taken
    as it is.

    Raises ``EncoderContractError`` naming the encoder and the fault (it raised; wrong shape, dtype or size;
    NaN), ``MissingWeightsError`` / ``WeightsUnavailableError`` / ``CheckpointError`` for weights, all before
    any demo is encoded or record written.
    """
    import torch  # noqa: PLC0415

    from rclip_policy.encoders import build_encoder, check_encoder, with_text_source  # noqa: PLC0415

    dtype = getattr(torch, encoder_dtype(cfg.device))  # bfloat16 on CUDA, float32 elsewhere
    if isinstance(cfg.encoder, str):
        image = build_encoder(cfg.encoder, weights=cfg.weights, device=cfg.device, dtype=dtype, seed=0)
    else:
        image = cfg.encoder
    text_encoder = None
    if cfg.text_encoder is not None:
        text_encoder = build_encoder(cfg.text_encoder, device=cfg.device, dtype=dtype, seed=0)
    encoder = with_text_source(image, text_encoder=text_encoder, text=cfg.text,
                               text_encoder_name=_base_label(cfg.text_encoder) if cfg.text_encoder else None)
    check_encoder(encoder, need_text=True)
    return encoder


def text_terms_note(encoder: Any) -> str:
    """What the record says about LIV's image-text terms (InfoNCE, language-goal VIP) for this encoder."""
    from rclip_policy.encoders.contract import declared  # noqa: PLC0415

    spec = declared(encoder)
    if spec.text_in_image_space:
        return "on"
    return (f"off: the instruction features come from {spec.text_source!r}, not from the image encoder's own "
            "text tower, so they have no similarity to the image features (image-only VIP term kept)")
