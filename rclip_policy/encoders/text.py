"""Instruction features for image-only encoders: another encoder's text tower, or a one-hot task code.

Most visual representations for robotics (DINOv2, R3M, VC-1, MVP) have no text tower. The benchmark's policies are
language-conditioned, so such an encoder is paired with a text source (:func:`with_text_source`):

* ``--text-encoder NAME``: the text tower of any registered encoder (``clip``, ``robotic``, a plug-in, ...);
  :class:`PairedEncoder` takes image features from one model and instruction features from the other
  (Robotic-CLIP's text keeps its (first frame, current frame) dependence, with its own mask handling).
* ``--text onehot``: :class:`OneHotText`, a one-hot code of the task's instruction (LIV's Table 5 "one-hot" row).

Neither text source lives in the image features' space, so the similarity-based parts of LIV (the image-text
InfoNCE and the LIV reward ``cos(image, text)``) are off for such pairs (``text_in_image_space = False``); the
head's VIP value loss on images and the text-conditioned BC still run. The record states which.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from rclip_policy.common.errors import EncoderContractError, UnknownNameError
from rclip_policy.common.hashing import config_hash

from .contract import has_text, text_dim
from .names import TEXT_SOURCES

__all__ = ["TEXT_SOURCES", "OneHotText", "PairedEncoder", "with_text_source"]



def _digest(obj: Any) -> str:
    return config_hash(obj, length=16, algorithm="sha1", compact=False)


class OneHotText:
    """A one-hot code of the instruction over a fixed vocabulary (default: every benchmark task's instruction).

    It is a text source only (``encode_text``); unknown instructions raise ``UnknownNameError`` naming the known
    ones. Its codes have no similarity to any image, by construction.
    """

    name = "onehot"
    has_text = True
    text_depends_on_frames = False
    text_in_image_space = False
    text_source = "onehot"
    uses_mask = False
    normalized = True  # one-hot rows are unit vectors

    def __init__(self, instructions: Sequence[str] | None = None, device: str | torch.device = "cpu") -> None:
        if instructions is None:
            from rclip_policy.envs.tasks import TASKS  # noqa: PLC0415 - numpy-only module, no mujoco

            instructions = [t.instruction for t in TASKS.values()]
        self.instructions = list(dict.fromkeys(instructions))
        self.index = {t: i for i, t in enumerate(self.instructions)}
        self.text_dim = len(self.instructions)
        self._device = torch.device(device)

    @property
    def device(self) -> torch.device:
        return self._device

    @property
    def fingerprint(self) -> str:
        return _digest({"onehot": self.instructions})

    def encode_text(self, texts: Sequence[str]) -> torch.Tensor:
        """(B, K) one-hot rows; K = the vocabulary size."""
        unknown = [t for t in texts if t not in self.index]
        if unknown:
            raise UnknownNameError(f"one-hot text has no code for {unknown}; known instructions: "
                                   f"{', '.join(self.instructions)}")
        out = torch.zeros(len(texts), self.text_dim, device=self._device)
        out[torch.arange(len(texts)), torch.tensor([self.index[t] for t in texts], dtype=torch.long)] = 1.0
        return out


class PairedEncoder:
    """Image features from ``image``, instruction features from ``text`` (an encoder's text tower or one-hot).

    Follows the encoder contract. ``embed_dim`` is the image encoder's, ``text_dim`` the text source's; the masks
    reach the image encoder only when it uses them, and a frame-dependent text source (Robotic-CLIP) always gets
    the frames and masks it needs.
    """

    has_text = True
    text_in_image_space = False

    def __init__(self, image: Any, text: Any, label: str) -> None:
        if not has_text(text):
            raise EncoderContractError(f"text source {label!r} has no text tower (has_text is False)")
        self.image, self.text, self.text_label = image, text, label
        self.text_source = label  # the contract's declaration (contract.declared)
        self.name = f"{image.name}+text:{label}"
        self.embed_dim = int(image.embed_dim)
        self.text_dim = text_dim(text)
        self.uses_mask = bool(image.uses_mask)
        self.text_depends_on_frames = bool(getattr(text, "text_depends_on_frames", False))
        self.image_normalized = bool(getattr(image, "normalized", False))
        self.text_normalized = bool(getattr(text, "normalized", False))
        self.needs_mask = self.uses_mask or (self.text_depends_on_frames and bool(getattr(text, "uses_mask", False)))
        if hasattr(text, "first_frame_state") and hasattr(text, "encode_text_from_state"):
            self.first_frame_state = text.first_frame_state
            self.encode_text_from_state = self._text_from_state

    @property
    def device(self) -> torch.device:
        return torch.device(self.image.device)

    @property
    def fingerprint(self) -> str:
        return _digest({"image": self.image.fingerprint, "text": self.text.fingerprint, "label": self.text_label})

    def _here(self, x: Any) -> torch.Tensor:
        return torch.as_tensor(x).float().to(self.device)

    def encode_image(self, rgb: Any, mask: Any = None) -> torch.Tensor:
        return self._here(self.image.encode_image(rgb, mask if self.uses_mask else None))

    def encode_text(self, texts: Sequence[str]) -> torch.Tensor:
        return self._here(self.text.encode_text(list(texts)))

    def encode_text_with_frames(self, texts: Sequence[str], rgb_a: Any, mask_a: Any, rgb_b: Any,
                                mask_b: Any) -> torch.Tensor:
        return self._here(self.text.encode_text_with_frames(list(texts), rgb_a, mask_a, rgb_b, mask_b))

    def _text_from_state(self, texts: Sequence[str], state: Any, rgb: Any, mask: Any) -> torch.Tensor:
        return self._here(self.text.encode_text_from_state(list(texts), state, rgb, mask))


def with_text_source(image: Any, *, text_encoder: Any | None = None, text_encoder_name: str | None = None,
                     text: str = "encoder") -> Any:
    """``image`` itself when it has a text tower and no other source is asked for; else a :class:`PairedEncoder`.

    Args:
        image: the (image) encoder.
        text_encoder: an encoder object whose text tower gives the instruction features.
        text_encoder_name: its name, for the label (default: ``text_encoder.name``).
        text: ``"encoder"`` (the image encoder's own tower, or ``text_encoder``'s) or ``"onehot"``.
    """
    if text not in TEXT_SOURCES:
        raise UnknownNameError(f"unknown text source {text!r}; valid: {', '.join(TEXT_SOURCES)} "
                               "(or --text-encoder NAME for another encoder's text tower)")
    if text == "onehot":
        if text_encoder is not None:
            raise ValueError("give either --text onehot or --text-encoder, not both")
        return PairedEncoder(image, OneHotText(device=image.device), "onehot")
    if text_encoder is not None:
        return PairedEncoder(image, text_encoder, text_encoder_name or str(text_encoder.name))
    if not has_text(image):
        raise EncoderContractError(
            f"encoder {image.name!r} has no text tower, and the policy is language-conditioned: pair it with "
            "another encoder's text tower (--text-encoder clip) or a one-hot task code (--text onehot)")
    return image
