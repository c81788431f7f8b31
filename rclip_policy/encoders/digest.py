"""``state_digest``: the SHA-1 of a module's weights, memoised per module object.

Its own module, importing nothing but torch, so that its users outside the shipped encoders (the feature cache,
the adapters, the pipeline through them) do not import ``base`` and with it open_clip's package (its models,
torchvision and torch._dynamo: ~3 s) just to hash weights. ``base`` re-exports it.
"""

from __future__ import annotations

import hashlib
import weakref

import torch
from torch import nn

__all__ = ["state_digest"]

_DIGESTS: "weakref.WeakKeyDictionary[nn.Module, str]" = weakref.WeakKeyDictionary()


def state_digest(module: nn.Module) -> str:
    """SHA-1 over a module's ``state_dict`` (names, dtypes, shapes, bytes); memoised per module object.

    Frozen encoders never change after building, so memoising on the object is safe (and saves ~0.2 s of
    hashing ~70 MB per look-up).
    """
    if module in _DIGESTS:
        return _DIGESTS[module]
    h = hashlib.sha1()
    for name, tensor in sorted(module.state_dict().items()):
        t = tensor.detach().to("cpu").contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        # view as bytes: numpy has no bfloat16, and the raw bytes are what we want to compare anyway
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    _DIGESTS[module] = h.hexdigest()
    return _DIGESTS[module]
