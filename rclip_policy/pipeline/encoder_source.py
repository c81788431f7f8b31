"""Which frozen encoder a run uses (``EncoderChoice``, the encoder part of a kitchen or plan run's settings),
resolved once (``resolve_encoder_choice`` -> ``ResolvedEncoder``: each name looked up in the registries one time);
its label (records, tables), its identity (run ids), its weight-file check, its dtype and its build all read
that one resolution.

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

__all__ = ["EncoderChoice", "ResolvedName", "ResolvedEncoder", "resolve_encoder_choice", "encoder_label",
           "encoder_identity", "check_local_weights", "build_run_encoder", "encoder_dtype", "text_terms_note"]


@dataclass(frozen=True)
class EncoderChoice:
    """The encoder part of a run's settings, shared by ``kitchen`` (``KitchenRunConfig.encoder_choice()``),
    ``evaluate`` and ``plan`` (``PlanConfig.encoder_choice()``): what the functions below read, and nothing more.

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

    def name(self) -> str:
        """``encoder`` as text: the name given, or an encoder object's ``name`` (what a saved policy stores)."""
        return self.encoder if isinstance(self.encoder, str) else str(getattr(self.encoder, "name", "encoder"))


@dataclass(frozen=True)
class ResolvedName:
    """One encoder name looked up once in the registries (``encoders.names.resolve_any``).

    Attributes:
        label: the canonical name (``names.label_of``): records, tables, run ids.
        target: what the name means, which the build reads (``encoders.factory.build_target``): a built-in's
            ``EncoderSpec``, a plug-in's ``PluginSpec`` or the model part of ``timm:<model>[@size]``; None for a
            baseline (``proprio`` / ``expert``), which has no encoder.
        weights: the weight spec it is built with (``names.weights_of``: the one given, else a built-in's default).
    """

    label: str
    target: Any
    weights: str | None


@dataclass(frozen=True)
class ResolvedEncoder:
    """An ``EncoderChoice`` resolved once (``resolve_encoder_choice``): its label, its identity (``encoder_identity``),
    its weight-file check (``check_local_weights``) and its build (``build_run_encoder``) all read this.

    Attributes:
        choice: the choice as given.
        label: the run's encoder label: ``clip``, ``timm:resnet50+text:onehot``, ``proprio``, an object's name.
        image: the image encoder's name resolved (None for an encoder object).
        text: ``--text-encoder``'s name resolved (None without one).
    """

    choice: EncoderChoice
    label: str
    image: ResolvedName | None
    text: ResolvedName | None = None


def _resolve_name(encoder: str, weights: str | None = None, baselines: bool = True) -> ResolvedName:
    key = encoder.strip().lower()
    if baselines and key in KITCHEN_BASELINES:
        return ResolvedName(key, None, None)
    from rclip_policy.encoders.names import label_of, resolve_any, weights_of  # noqa: PLC0415 - no torch: names only

    try:
        target = resolve_any(encoder)
    except UnknownNameError as err:
        if not baselines:
            raise
        raise UnknownNameError(f"{err}; or the baselines {', '.join(KITCHEN_BASELINES)}") from None
    return ResolvedName(label_of(encoder, target), target, weights_of(target, weights))


def resolve_encoder_choice(cfg: EncoderChoice | ResolvedEncoder, baselines: bool = True) -> ResolvedEncoder:
    """Resolve (and validate) ``cfg``'s encoder names once; a ``ResolvedEncoder`` is returned as it is.

    ``UnknownNameError`` for an unknown encoder or text source (``baselines=False``: ``proprio`` / ``expert`` are
    unknown too, as in planning), ``ValueError`` for text options that do not go together (they apply to
    encoders, not to a baseline; ``--text onehot`` or ``--text-encoder``, not both)."""
    if isinstance(cfg, ResolvedEncoder):
        return cfg
    from rclip_policy.encoders.names import TEXT_SOURCES  # noqa: PLC0415

    if isinstance(cfg.encoder, str):
        image = _resolve_name(cfg.encoder, cfg.weights, baselines)
        base = image.label
    else:  # an object: its name is its label
        image, base = None, str(getattr(cfg.encoder, "name", type(cfg.encoder).__name__))
    if cfg.text not in TEXT_SOURCES:
        raise UnknownNameError(f"unknown text source {cfg.text!r}; valid: {', '.join(TEXT_SOURCES)} "
                               "(or --text-encoder NAME for another encoder's text tower)")
    if cfg.text_encoder is None and cfg.text == "encoder":
        return ResolvedEncoder(cfg, base, image)
    if base in KITCHEN_BASELINES:
        raise ValueError(f"--text-encoder / --text apply to encoders, not to the {base!r} baseline")
    if cfg.text_encoder is not None and cfg.text == "onehot":
        raise ValueError("give either --text onehot or --text-encoder NAME, not both")
    if cfg.text == "onehot":
        return ResolvedEncoder(cfg, f"{base}+text:onehot", image)
    text = _resolve_name(cfg.text_encoder)
    if text.label in KITCHEN_BASELINES:
        raise ValueError(f"--text-encoder must name an encoder with a text tower, not {text.label!r}")
    return ResolvedEncoder(cfg, f"{base}+text:{text.label}", image, text)


def encoder_label(cfg: EncoderChoice | ResolvedEncoder) -> str:
    """The run's encoder label (validated): ``clip``, ``timm:resnet50+text:onehot``, ``proprio``, ..."""
    return resolve_encoder_choice(cfg).label


def _weights_identity(weights: str | None) -> dict[str, Any]:
    from rclip_policy.encoders.versions import unversioned  # noqa: PLC0415
    from rclip_policy.encoders.weights import weights_fingerprint  # noqa: PLC0415

    # the files' content, not just their name: a rebuilt or replaced checkpoint gets new run ids; a versioned
    # shipped name (shipped:clip-mini@v2) is identified like the default it was, so the committed ids stay valid
    return {"weights": unversioned(weights), "weights_fingerprint": weights_fingerprint(weights)}


def encoder_identity(cfg: EncoderChoice | ResolvedEncoder) -> dict[str, Any]:
    """The encoder's part of the run settings (hashed into the run id)."""
    r = resolve_encoder_choice(cfg)
    if r.image is not None:
        out = _weights_identity(r.image.weights)
    else:  # an object: its contract fingerprint (weights + preprocessing) is what identifies it
        out = {"weights": r.choice.weights, "weights_fingerprint": None,
               "encoder_fingerprint": r.choice.encoder.fingerprint}
    if r.choice.text == "onehot":
        out["text"] = "onehot"
    elif r.text is not None:
        text = _weights_identity(r.text.weights)
        out |= {"text_encoder": r.text.label, "text_weights": text["weights"],
                "text_weights_fingerprint": text["weights_fingerprint"]}
    return out


def check_local_weights(cfg: EncoderChoice | ResolvedEncoder) -> None:
    """``MissingWeightsError`` when a ``shipped:`` or ``file:`` weight source of the run's encoders is not on disk.

    File checks only (no model library loaded), so a sweep refuses such a grid before starting any worker; hub
    sources (``openclip:``, timm's ``hub``) are left to the build, which knows whether a network is there."""
    from rclip_policy.common.errors import MissingWeightsError  # noqa: PLC0415
    from rclip_policy.encoders.weights import parse_weights, shipped_chain_complete, shipped_path  # noqa: PLC0415

    r = resolve_encoder_choice(cfg)
    for given, name in ((r.choice.encoder, r.image), (r.choice.text_encoder, r.text)):
        if name is None or name.target is None or not name.weights:  # none, an object, a baseline, no weights
            continue
        try:
            parts = parse_weights(name.weights)
        except UnknownNameError:  # a plug-in's own weight string: the plug-in checks it
            continue
        for part in parts:
            if part.scheme == "shipped" and not shipped_chain_complete(shipped_path(part.target, must_exist=False)):
                raise MissingWeightsError(f"encoder {given!r}: shipped weights {part.target!r} (or a base they are "
                                          "stored on) are missing; `rclip-bench encoders build` creates them")
            if part.scheme == "file" and not Path(part.target).is_file():
                raise MissingWeightsError(f"encoder {given!r}: weight file {part.target} does not exist")


def encoder_dtype(device: str) -> str:
    """The frozen encoder's dtype on ``device``: bfloat16 on CUDA (tensor cores; ``benchmarks/gpu_check.sh``
    measures both), float32 elsewhere (so cpu runs keep their results). Its outputs are cast to float32."""
    return "bfloat16" if str(device).startswith("cuda") else "float32"


def build_run_encoder(cfg: EncoderChoice | ResolvedEncoder) -> Any:
    """Build (or take) the run's encoder from its resolved names, pair it with its text source and probe it on a
    small batch.

    Built on the choice's device in ``encoder_dtype(device)`` (bfloat16 on CUDA); an encoder object is taken
    as it is.

    Raises ``EncoderContractError`` naming the encoder and the fault (it raised; wrong shape, dtype or size;
    NaN), ``MissingWeightsError`` / ``WeightsUnavailableError`` / ``CheckpointError`` for weights, all before
    any demo is encoded or record written.
    """
    import torch  # noqa: PLC0415

    from rclip_policy.encoders import build_target, check_encoder, with_text_source  # noqa: PLC0415

    r = resolve_encoder_choice(cfg)
    device = r.choice.device
    dtype = getattr(torch, encoder_dtype(device))  # bfloat16 on CUDA, float32 elsewhere
    # the weights given (None: the built-in's default), as build_encoder takes them
    image = r.choice.encoder if r.image is None else \
        build_target(r.image.target, weights=r.choice.weights, device=device, dtype=dtype, seed=0)
    text_encoder = None
    if r.text is not None:
        text_encoder = build_target(r.text.target, device=device, dtype=dtype, seed=0)
    encoder = with_text_source(image, text_encoder=text_encoder, text=r.choice.text,
                               text_encoder_name=r.text.label if r.text is not None else None)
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
