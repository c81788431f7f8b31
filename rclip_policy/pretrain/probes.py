"""Linear probes of object states: is a state in the pixels, in an encoder's features, or in neither?

Used by the encoder-build experiments (``experiments/state_probe``, ``stage1_continue``, ``watch_stage1``):
:func:`ridge_probe` fits ridge regression on +-1 labels (dual form, standardised inputs); :func:`resized_pixels`
gives the pixels an encoder sees; :func:`vit_block_tokens` the image tower's tokens after each block;
:func:`text_state_report` how far apart the text tower puts an object's two state captions.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from rclip_policy.encoders.base import FrozenEncoder
from rclip_policy.pretrain.gates import encode_images
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.scenes import state_caption

__all__ = ["ridge_probe", "resized_pixels", "vit_block_tokens", "state_caption_cosines", "text_state_report"]


def ridge_probe(x_tr: np.ndarray, y_tr: np.ndarray, x_te: np.ndarray, lam: float) -> np.ndarray:
    """Predicted {0,1} labels of ``x_te`` from ridge regression on +-1 targets (dual form: an n x n system).

    Inputs are standardised with the training set's mean and std; ``lam`` is the penalty per input dimension."""
    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-6
    a, b = (x_tr - mu) / sd, (x_te - mu) / sd
    t = 2.0 * y_tr.astype(np.float64) - 1.0
    k = a @ a.T
    alpha = np.linalg.solve(k + lam * a.shape[1] * np.eye(len(a)), t - t.mean())
    return ((b @ a.T) @ alpha + t.mean()) > 0


def resized_pixels(rgb: np.ndarray, size: int) -> np.ndarray:
    """(N,H,W,3) uint8 frames resized as the encoders do (bicubic, antialiased), in [0, 1], flattened to float64."""
    x = torch.from_numpy(rgb).permute(0, 3, 1, 2).float() / 255.0
    if x.shape[-1] != size:
        x = F.interpolate(x, size=(size, size), mode="bicubic", antialias=True, align_corners=False).clamp(0, 1)
    return x.flatten(1).numpy().astype(np.float64)


def vit_block_tokens(encoder: FrozenEncoder, rgb: np.ndarray, batch: int = 100) -> dict[str, np.ndarray]:
    """The image tower's tokens after each transformer block, via forward hooks: ``"patch tokens after block j"``
    (N, patches x width) and, after the last block, ``"class token after block j"`` (N, width; before ``ln_post``
    and the projection)."""
    visual = encoder.model.visual
    out: dict[int, list[torch.Tensor]] = {}
    hooks = [blk.register_forward_hook(lambda m, i, o, j=j: out.setdefault(j, []).append(o.detach()))
             for j, blk in enumerate(visual.transformer.resblocks)]
    try:
        encode_images(encoder, rgb, batch=batch)
    finally:
        for h in hooks:
            h.remove()
    rows: dict[str, np.ndarray] = {}
    for j, parts in out.items():
        x = torch.cat(parts if getattr(visual.transformer, "batch_first", True)
                      else [p.transpose(0, 1) for p in parts])  # (N, 1 + patches, width)
        rows[f"patch tokens after block {j + 1}"] = x[:, 1:].flatten(1).numpy()
        if j == len(out) - 1:
            rows[f"class token after block {j + 1}"] = x[:, 0].numpy()
    return rows


def state_caption_cosines(encoder: FrozenEncoder) -> dict[str, float]:
    """Per object: cos(text of ``state_caption(k, True)``, text of ``state_caption(k, False)``)."""
    out = {}
    for k, o in enumerate(OBJECTS):
        t = encoder.encode_text([state_caption(k, True), state_caption(k, False)])
        out[o.name] = float(t[0] @ t[1])
    return out


def text_state_report(encoder: FrozenEncoder, names: tuple[str, ...] = ("light", "stove", "microwave")) -> str:
    """Markdown: :func:`state_caption_cosines`, and the cosines between the name prompts ("a photo of the X",
    Gate 2's) of ``names``."""
    cos = state_caption_cosines(encoder)
    rows = ["| text tower | " + " | ".join(cos) + " |", "|---|" + "---|" * len(cos),
            "| cos(state_caption(k, True), state_caption(k, False)) | " + " | ".join(f"{c:+.4f}" for c in cos.values())
            + " |"]
    t = encoder.encode_text([f"a photo of the {n}" for n in names])
    pairs = ", ".join(f"{names[i]}-{names[j]} {float(t[i] @ t[j]):+.4f}"
                      for i in range(len(names)) for j in range(i + 1, len(names)))
    return "\n".join(rows) + f"\n\ncos between name prompts \"a photo of the X\": {pairs}"
