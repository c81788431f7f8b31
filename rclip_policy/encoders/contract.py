"""The encoder contract: exactly what rclip-bench calls on a frozen encoder, and nothing more.

Any object with these members can be benchmarked (``--encoder my_pkg.module:factory``, a registered plug-in, or
an object passed to the pipeline); nothing downstream checks the concrete class. The shipped CLIP / Alpha-CLIP /
Robotic-CLIP (:class:`~rclip_policy.encoders.base.FrozenEncoder`) implement it, and so do the adapters of
:mod:`rclip_policy.encoders.adapters` (timm models, plain ``torch.nn.Module``\\ s) and the text sources of
:mod:`rclip_policy.encoders.text` (one-hot, another encoder's text tower).

Required (every encoder)::

    name: str                      # registry / display name
    embed_dim: int                 # D of encode_image
    uses_mask: bool                # whether encode_image reads the mask (else it gets None)
    has_text: bool                 # False for image-only models (DINOv2, R3M, VC-1, ...)
    text_depends_on_frames: bool   # Robotic-CLIP: text from (episode's first frame, current frame)
    device: torch.device           # where it runs; inputs may be numpy, outputs are tensors there
    fingerprint: str               # stable id of weights + preprocessing: feature-cache keys and run ids use it
    encode_image(rgb: uint8 (B,H,W,3), mask: uint8 (B,H,W) | None) -> (B, D) float32

With a text tower (``has_text``)::

    text_dim: int                  # D' of encode_text (the shipped encoders: == embed_dim)
    encode_text(texts: list[str]) -> (B, D') float32

Frame-dependent text (``text_depends_on_frames``)::

    encode_text_with_frames(texts, rgb_first, mask_first, rgb, mask) -> (B, D') float32

Optional speed-up for frame-dependent encoders (Robotic-CLIP caches its adapter output of the first frame)::

    first_frame_state(rgb, mask) -> tensor (B, ...)          # computed once per episode
    encode_text_from_state(texts, state, rgb, mask) -> (B, D')

Optional declarations (absent: the default in brackets)::

    normalized: bool               # outputs are unit vectors [False] (the shipped ones are; wrappers: [-1, 1])
    text_in_image_space: bool      # text and image features share one space, as CLIP's towers do [False]: what
                                   # LIV's image-text terms and the LIV reward need; declared, never inferred
    needs_mask: bool               # masks needed at all, image or text side [uses_mask]
    text_source: str               # where the text comes from: own / onehot / another encoder's name [own]

:func:`declared` reads all of it in one place into an :class:`EncoderSpec`; the rest of the benchmark asks that
object, not the encoder's attributes. :func:`check_encoder` probes a candidate on a small batch before any work
and raises :class:`EncoderContractError` naming what is wrong.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from rclip_policy.common.errors import EncoderContractError

__all__ = ["Encoder", "TextEncoder", "FrameTextEncoder", "REQUIRED_ATTRIBUTES", "EncoderSpec", "declared",
           "check_encoder", "has_text", "text_dim", "probe_batch"]

REQUIRED_ATTRIBUTES = ("name", "embed_dim", "uses_mask", "text_depends_on_frames", "device", "fingerprint")


@runtime_checkable
class Encoder(Protocol):
    """An image encoder (the part every encoder has). See the module docstring for each member."""

    name: str
    embed_dim: int
    uses_mask: bool
    has_text: bool
    text_depends_on_frames: bool

    @property
    def device(self) -> torch.device: ...

    @property
    def fingerprint(self) -> str: ...

    def encode_image(self, rgb: Any, mask: Any = None) -> torch.Tensor: ...


@runtime_checkable
class TextEncoder(Encoder, Protocol):
    """An encoder with a text tower."""

    text_dim: int

    def encode_text(self, texts: Sequence[str]) -> torch.Tensor: ...


@runtime_checkable
class FrameTextEncoder(TextEncoder, Protocol):
    """An encoder whose text features depend on the episode's first frame and the current frame."""

    def encode_text_with_frames(self, texts: Sequence[str], rgb_a: Any, mask_a: Any, rgb_b: Any,
                                mask_b: Any) -> torch.Tensor: ...


def has_text(encoder: Any) -> bool:
    """Whether ``encoder`` has a text tower (``has_text``; encoders that predate the flag: ``encode_text``)."""
    return bool(getattr(encoder, "has_text", callable(getattr(encoder, "encode_text", None))))


def text_dim(encoder: Any) -> int:
    """Size of the encoder's text features (``text_dim``, else ``embed_dim``)."""
    dim = getattr(encoder, "text_dim", None)
    return int(dim if dim is not None else encoder.embed_dim)


@dataclass(frozen=True)
class EncoderSpec:
    """What an encoder declares, read once by :func:`declared` (the module docstring names the members).

    Attributes:
        name: the encoder's name.
        embed_dim: size D of the image features.
        text_dim: size D' of the text features (0: no text tower).
        uses_mask: ``encode_image`` reads the mask.
        needs_mask: masks are needed at all (the image side or frame-dependent text).
        text_depends_on_frames: text from (first frame, current frame), as Robotic-CLIP's.
        text_source: ``own`` (its own tower), ``onehot``, another encoder's name, or ``none``.
        text_in_image_space: text and image features share one space (declared; default off).
        normalized: the outputs are unit vectors.
    """

    name: str
    embed_dim: int
    text_dim: int
    uses_mask: bool
    needs_mask: bool
    text_depends_on_frames: bool
    text_source: str
    text_in_image_space: bool
    normalized: bool

    @property
    def has_text(self) -> bool:
        return self.text_dim > 0


def declared(encoder: Any) -> EncoderSpec:
    """The declarations of ``encoder`` (anything following the contract), defaults filled in.

    A text tower of the image features' size is NOT taken to share their space: a plug-in says so with
    ``text_in_image_space = True`` (the shipped CLIP-family encoders do), else LIV's image-text terms stay off."""
    text = has_text(encoder)
    uses_mask = bool(getattr(encoder, "uses_mask", False))
    return EncoderSpec(
        name=str(getattr(encoder, "name", type(encoder).__name__)), embed_dim=int(encoder.embed_dim),
        text_dim=text_dim(encoder) if text else 0, uses_mask=uses_mask,
        needs_mask=bool(getattr(encoder, "needs_mask", uses_mask)),
        text_depends_on_frames=bool(getattr(encoder, "text_depends_on_frames", False)),
        text_source=str(getattr(encoder, "text_source", "own")) if text else "none",
        text_in_image_space=text and bool(getattr(encoder, "text_in_image_space", False)),
        normalized=bool(getattr(encoder, "normalized", False)))


def probe_batch(batch: int = 2, size: int = 64, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A small deterministic batch of kitchen-like inputs: (B,S,S,3) uint8 frames and (B,S,S) {0,1} masks."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, size=(batch, size, size, 3), dtype=np.uint8)
    mask = np.zeros((batch, size, size), np.uint8)
    mask[:, size // 4: size // 2, size // 4: size // 2] = 1
    return rgb, mask


def _check_output(who: str, what: str, out: Any, rows: int, dim: int) -> None:
    if not isinstance(out, (torch.Tensor, np.ndarray)):
        raise EncoderContractError(f"encoder {who!r}: {what} returned a {type(out).__name__}, not a tensor")
    t = torch.as_tensor(out)
    if tuple(t.shape) != (rows, dim):
        raise EncoderContractError(f"encoder {who!r}: {what} returned shape {tuple(t.shape)}, expected "
                                   f"({rows}, {dim}) (batch, {'embed_dim' if 'image' in what else 'text_dim'})")
    if not t.is_floating_point():
        raise EncoderContractError(f"encoder {who!r}: {what} returned dtype {t.dtype}, expected a float tensor")
    if not torch.isfinite(t.float()).all():
        raise EncoderContractError(f"encoder {who!r}: {what} returned NaN or inf values")


def _call(who: str, what: str, fn: Any, *args: Any) -> Any:
    try:
        return fn(*args)
    except EncoderContractError:
        raise
    except Exception as e:  # a plug-in may raise anything; name it and the call instead of a bare traceback
        raise EncoderContractError(f"encoder {who!r}: {what} raised {type(e).__name__}: {e}") from e


def check_encoder(encoder: Any, *, need_text: bool = False, instruction: str = "open microwave",
                  batch: int = 2, image_size: int = 64) -> None:
    """Probe ``encoder`` on a small batch; :class:`EncoderContractError` naming the encoder and the fault.

    Checks the required attributes, ``encode_image`` (with and without a mask), and when the encoder has text
    (or ``need_text``) ``encode_text`` / ``encode_text_with_frames``: output type, shape ``(B, D)``, float dtype,
    finite values. Run before any demo is encoded, so a broken plug-in writes no cache entry or record.
    """
    who = str(getattr(encoder, "name", type(encoder).__name__))
    missing = [a for a in REQUIRED_ATTRIBUTES if not hasattr(encoder, a)]
    if missing or not callable(getattr(encoder, "encode_image", None)):
        raise EncoderContractError(
            f"encoder {who!r} does not follow the encoder contract: missing {missing + (['encode_image'] if not callable(getattr(encoder, 'encode_image', None)) else [])}"
            " (see rclip_policy.encoders.contract)")
    dim = getattr(encoder, "embed_dim")
    if not isinstance(dim, int) or isinstance(dim, bool) or dim < 1:
        raise EncoderContractError(f"encoder {who!r}: embed_dim must be a positive int, got {dim!r}")
    rgb, mask = probe_batch(batch, image_size)
    m = mask if encoder.uses_mask else None
    _check_output(who, "encode_image", _call(who, "encode_image", encoder.encode_image, rgb, m), batch, dim)
    if not (has_text(encoder) or need_text):
        return
    if not has_text(encoder):
        raise EncoderContractError(f"encoder {who!r} has no text tower; pair it with one (--text-encoder NAME) "
                                   "or use a one-hot instruction code (--text onehot)")
    tdim = text_dim(encoder)
    texts = [instruction] * batch
    if encoder.text_depends_on_frames:
        fn = getattr(encoder, "encode_text_with_frames", None)
        if not callable(fn):
            raise EncoderContractError(f"encoder {who!r}: text_depends_on_frames is True but it has no "
                                       "encode_text_with_frames")
        out = _call(who, "encode_text_with_frames", fn, texts, rgb, m, rgb, m)
        _check_output(who, "encode_text_with_frames", out, batch, tdim)
    else:
        _check_output(who, "encode_text", _call(who, "encode_text", encoder.encode_text, texts), batch, tdim)
