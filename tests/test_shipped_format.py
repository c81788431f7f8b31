"""The shipped checkpoint format: fp16 storage, each stage stored as its difference to the base it was built
on (round trip and sizes), and the errors of a changed or missing base.

RCLIP-Tiny with random weights: no shipped files are read.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from rclip_policy.encoders import CheckpointError, build_encoder, load_encoder, save_encoder
from rclip_policy.encoders import weights as weights_mod
from rclip_policy.encoders.checkpoint import read_full_state_dict

from fakes import TINY


# ------------------------------------------------------------------------------------------ shipped format
def _rounded_copy(enc):
    """The encoder with its weights rounded to fp16 and back (what the shipped format stores)."""
    import copy

    out = copy.deepcopy(enc)
    with torch.no_grad():
        for t in out.state_dict().values():
            if t.is_floating_point():
                t.copy_(t.half().float())
    return out


def _trained_chain():
    from rclip_policy.encoders import robotic_from_alpha
    from rclip_policy.encoders.factory import make_encoder

    clip = build_encoder("clip", weights=TINY, seed=3)
    alpha = make_encoder("alpha", "alpha", _rounded_copy(clip).model, clip.backbone, clip.model_cfg)
    with torch.no_grad():
        g = torch.Generator().manual_seed(1)
        for p in alpha.model.visual.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.01)
    alpha.freeze()
    robotic = robotic_from_alpha(_rounded_copy(alpha), seed=5)
    with torch.no_grad():
        robotic.adapter.vit.proj.add_(0.05)
    return clip, alpha, robotic


def test_shipped_format_round_trip_and_dedup(tmp_path):
    clip, alpha, robotic = _trained_chain()
    c = save_encoder(clip, tmp_path / "clip-mini", storage_dtype=torch.float16)
    a = save_encoder(alpha, tmp_path / "alpha-mini", base=c, storage_dtype=torch.float16)
    r = save_encoder(robotic, tmp_path / "robotic-mini", base=a, storage_dtype=torch.float16)
    from safetensors import safe_open

    keys = {p.stem: list(safe_open(str(p), "pt").keys()) for p in (c, a, r)}
    assert all(k.startswith("model.visual.") for k in keys["alpha-mini"]) and "model.visual.conv1_alpha.weight" in keys["alpha-mini"]
    assert all(k.startswith("adapter.") for k in keys["robotic-mini"])
    assert a.stat().st_size < c.stat().st_size / 2 and r.stat().st_size < c.stat().st_size / 2
    cfg = json.loads(r.with_suffix(".json").read_text())
    assert cfg["base"]["file"] == "alpha-mini.safetensors" and cfg["storage_dtype"] == "float16"
    rgb = np.random.default_rng(0).integers(0, 255, (3, 40, 40, 3), dtype=np.uint8)
    mask = np.zeros((3, 40, 40), np.uint8)
    mask[:, 5:20, 10:30] = 1
    texts = ["open microwave", "switch on light", "turn on stove"]
    for name, src, path in (("clip", clip, c), ("alpha", alpha, a), ("robotic", robotic, r)):
        ref = _rounded_copy(src)
        loaded = build_encoder(name, weights=f"file:{path}")
        assert loaded.dtype == torch.float32
        torch.testing.assert_close(loaded.encode_image(rgb, mask), ref.encode_image(rgb, mask), rtol=0, atol=0)
        torch.testing.assert_close(loaded.encode_text_with_frames(texts, rgb, mask, rgb[::-1].copy(), mask),
                                   ref.encode_text_with_frames(texts, rgb, mask, rgb[::-1].copy(), mask),
                                   rtol=0, atol=0)
    full = read_full_state_dict(r)
    assert set(full) == set(robotic.state_dict())


def test_shipped_format_base_errors(tmp_path, monkeypatch):
    clip, alpha, _ = _trained_chain()
    c = save_encoder(clip, tmp_path / "clip-mini", storage_dtype=torch.float16)
    a = save_encoder(alpha, tmp_path / "alpha-mini", base=c, storage_dtype=torch.float16)
    monkeypatch.setattr(weights_mod, "WEIGHTS_DIR", tmp_path)
    assert weights_mod.weights_available("shipped:alpha-mini")
    assert build_encoder("alpha").kind == "alpha"  # through the registry's shipped: path
    # a retrained base invalidates the file built on it
    save_encoder(build_encoder("clip", weights=TINY, seed=9), c, storage_dtype=torch.float16)
    with pytest.raises(CheckpointError, match="different clip-mini"):
        load_encoder(a)
    for p in (c, c.with_suffix(".json")):
        p.unlink()
    assert not weights_mod.weights_available("shipped:alpha-mini")
    with pytest.raises(CheckpointError, match="missing beside it"):
        load_encoder(a)
    other = tmp_path / "elsewhere"
    other.mkdir()
    with pytest.raises(CheckpointError, match="same folder"):
        save_encoder(alpha, other / "x", base=a)
