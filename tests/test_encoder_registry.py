"""Frozen encoders through the registry: names, aliases and listing, weight specs (shipped, random, open_clip
offline), and the interface every built-in encoder keeps (shapes, unit norm, frozen, dtype, frame-free text).

Everything runs on the RCLIP-Tiny config with random (seeded) weights: no network, no shipped files.
"""

from __future__ import annotations

import time

import pytest
import torch

from rclip_policy.encoders import (
    MissingWeightsError,
    UnknownNameError,
    WeightsUnavailableError,
    build_encoder,
    list_encoders,
    save_encoder,
)
from rclip_policy.encoders import weights as weights_mod

from fakes import TEXTS, TINY, frames


# ------------------------------------------------------------------------------------------------------ registry
def test_unknown_name_lists_valid_ones():
    with pytest.raises(UnknownNameError) as err:
        build_encoder("dino")
    for name in ("clip", "alpha", "robotic", "random", "robotic-notriplet"):
        assert name in str(err.value)


def test_aliases_resolve():
    enc = build_encoder("alpha-clip", weights=TINY)
    assert enc.name == "alpha" and enc.uses_mask and not enc.text_depends_on_frames
    enc = build_encoder("Robotic-CLIP", weights=TINY)
    assert enc.name == "robotic" and enc.uses_mask and enc.text_depends_on_frames


def test_list_encoders_rows():
    rows = {r["name"]: r for r in list_encoders()}
    builtin = {n for n, r in rows.items() if r["source"] == "built-in"}
    assert builtin == {"clip", "alpha", "robotic", "robotic-notriplet", "random"}
    assert "timm:<model>" in rows and "timm" in rows["timm:<model>"]["source"]
    assert rows["random"]["available"] is True
    assert rows["alpha"]["aliases"] == ["alpha-clip"] and rows["robotic"]["aliases"] == ["robotic-clip"]
    for row in rows.values():
        assert {"name", "aliases", "backbone", "weights", "available", "kind", "source"} <= set(row)
    assert all(rows[n]["backbone"] == "RCLIP-Mini" for n in builtin)


def test_missing_shipped_weights_says_how_to_build(monkeypatch, tmp_path):
    monkeypatch.setattr(weights_mod, "WEIGHTS_DIR", tmp_path)
    with pytest.raises(MissingWeightsError, match="rclip-bench encoders build") as err:
        build_encoder("robotic-notriplet")
    assert "robotic-mini-notriplet" in str(err.value)
    assert not [r for r in list_encoders() if r["name"] == "clip"][0]["available"]


def test_shipped_weights_load_when_present(monkeypatch, tmp_path, encoders):
    save_encoder(encoders["clip"], tmp_path / "clip-mini")
    monkeypatch.setattr(weights_mod, "WEIGHTS_DIR", tmp_path)
    enc = build_encoder("clip")
    rgb, _ = frames()
    torch.testing.assert_close(enc.encode_image(rgb), encoders["clip"].encode_image(rgb), rtol=0, atol=0)
    assert [r for r in list_encoders() if r["name"] == "clip"][0]["available"]


def test_random_is_seeded_and_always_available():
    rgb, _ = frames(2)
    a, b = build_encoder("random"), build_encoder("random")
    c = build_encoder("random", seed=1)
    assert a.backbone == "RCLIP-Mini" and a.image_size == 96
    torch.testing.assert_close(a.encode_image(rgb), b.encode_image(rgb), rtol=0, atol=0)
    assert not torch.allclose(a.encode_image(rgb), c.encode_image(rgb))


def test_openclip_offline_fails_fast(monkeypatch):
    monkeypatch.setattr(weights_mod, "cached_openclip_file", lambda pcfg: None)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    t0 = time.perf_counter()
    with pytest.raises(WeightsUnavailableError, match="HF_HUB_OFFLINE"):
        build_encoder("clip", weights="openclip:ViT-B-32/openai")
    monkeypatch.delenv("HF_HUB_OFFLINE")
    monkeypatch.delenv("RCLIP_OFFLINE", raising=False)
    monkeypatch.delenv("TRANSFORMERS_OFFLINE", raising=False)

    def no_network(*args, **kwargs):
        raise OSError("simulated: network unreachable")

    monkeypatch.setattr(weights_mod.socket, "create_connection", no_network)
    with pytest.raises(WeightsUnavailableError, match="no network"):
        build_encoder("clip", weights="openclip:ViT-B-16/openai")
    assert time.perf_counter() - t0 < 5.0


def test_openclip_unknown_tag_lists_valid_tags():
    with pytest.raises(UnknownNameError, match="openai"):
        build_encoder("clip", weights="openclip:ViT-B-32/no-such-tag")


def test_unknown_weight_spec():
    with pytest.raises(UnknownNameError, match="shipped:"):
        build_encoder("clip", weights="huggingface-thing")


# ------------------------------------------------------------------------------------------------ interface
def test_encode_image_contract(encoders):
    rgb, mask = frames(3, 40, 48)
    for enc in encoders.values():
        f = enc.encode_image(rgb, mask)
        assert f.shape == (3, enc.embed_dim) and f.dtype == torch.float32 and f.device == enc.device
        torch.testing.assert_close(f.norm(dim=-1), torch.ones(3))
        # tensor input, other resolution, and per-item == batched
        torch.testing.assert_close(enc.encode_image(torch.from_numpy(rgb), torch.from_numpy(mask)), f)
        single = torch.cat([enc.encode_image(rgb[i:i + 1], mask[i:i + 1]) for i in range(3)])
        torch.testing.assert_close(single, f, atol=1e-5, rtol=1e-5)
        assert enc.encode_image(frames(2, 17, 90)[0]).shape == (2, enc.embed_dim)
        t = enc.encode_text(TEXTS)
        assert t.shape == (3, enc.embed_dim)
        torch.testing.assert_close(t.norm(dim=-1), torch.ones(3))


def test_encoders_are_frozen(encoders):
    for enc in encoders.values():
        assert not enc.training and not any(p.requires_grad for p in enc.parameters())
        assert enc.encode_image(frames(1)[0]).requires_grad is False


def test_dtype_is_passed_in():
    enc = build_encoder("alpha", weights=TINY, dtype=torch.bfloat16)
    assert enc.dtype == torch.bfloat16
    rgb, mask = frames(2)
    f = enc.encode_image(rgb, mask)
    assert f.dtype == torch.float32
    ref = build_encoder("alpha", weights=TINY).encode_image(rgb, mask)
    assert torch.nn.functional.cosine_similarity(f, ref).min() > 0.95


def test_clip_and_alpha_ignore_frames_in_text(encoders):
    rgb, mask = frames(3)
    for kind in ("clip", "alpha"):
        enc = encoders[kind]
        torch.testing.assert_close(enc.encode_text_with_frames(TEXTS, rgb, mask, rgb, mask), enc.encode_text(TEXTS))
