"""Saving and loading small modules that rebuild from a ``spec()`` dict (LIV heads, BC policies)."""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

import torch

M = TypeVar("M", bound=torch.nn.Module)


def save_module(path: str | Path, module: torch.nn.Module) -> Path:
    """``torch.save`` of the module's spec and weights (loadable with ``weights_only=True``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"spec": module.spec(), "state_dict": module.state_dict()}, path)
    return path


def load_module(path: str | Path, cls: type[M], device: torch.device | str) -> M:
    """Rebuild ``cls(**spec)`` from a file written by ``save_module``, on ``device``, in eval mode."""
    blob = torch.load(Path(path), map_location=device, weights_only=True)
    module = cls(**blob["spec"]).to(device)
    module.load_state_dict(blob["state_dict"])
    return module.eval()
