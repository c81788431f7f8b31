"""CLIP weight files from elsewhere: OpenAI state dicts and TorchScript archives (QuickGELU), open_clip
safetensors, a cached open_clip tag, corrupt files, and architectures read from the file's shapes.

Each file is written from an RCLIP-Tiny model with random (seeded) weights: no network, no shipped files.
"""

from __future__ import annotations

import pytest
import torch
from open_clip.transformer import QuickGELU

from rclip_policy.encoders import CheckpointError, build_encoder, load_encoder, save_encoder
from rclip_policy.encoders import weights as weights_mod
from rclip_policy.encoders.clip import create_clip_model

from fakes import TEXTS, frames


# -------------------------------------------------------------------------------------------- CLIP weight files
def test_openai_state_dict_import_uses_quickgelu(tmp_path):
    source, _ = create_clip_model("RCLIP-Tiny", seed=5, quick_gelu=True)
    source = source.half()  # OpenAI files are fp16
    sd = dict(source.state_dict())
    sd.update(input_resolution=torch.tensor(32), context_length=torch.tensor(16), vocab_size=torch.tensor(49408))
    path = tmp_path / "ViT-tiny.pt"
    torch.save(sd, path)
    enc = build_encoder("clip", weights=f"file:{path}")
    assert enc.backbone == "RCLIP-Tiny" and enc.model_cfg["quick_gelu"]
    assert isinstance(enc.model.visual.transformer.resblocks[0].mlp.gelu, QuickGELU)
    source = source.float()
    rgb, _ = frames(2)
    pixels = enc.preprocess_rgb(rgb)
    with torch.no_grad():
        ref = torch.nn.functional.normalize(source.encode_image(pixels), dim=-1)
        ref_t = torch.nn.functional.normalize(source.encode_text(enc.tokenize(TEXTS)), dim=-1)
    torch.testing.assert_close(enc.encode_image(rgb), ref, atol=1e-5, rtol=0)
    torch.testing.assert_close(enc.encode_text(TEXTS), ref_t, atol=1e-5, rtol=0)


@pytest.mark.filterwarnings("ignore")  # tracer warnings from nn.MultiheadAttention
def test_openai_torchscript_import(tmp_path):
    source, _ = create_clip_model("RCLIP-Tiny", seed=6, quick_gelu=True)
    path = tmp_path / "ViT-tiny-jit.pt"
    # OpenAI ships TorchScript archives (open_clip's trace_model trips over tuple image sizes; trace directly).
    images, text = torch.ones(1, 3, 32, 32), torch.zeros(1, 16, dtype=torch.long)
    traced = torch.jit.trace_module(source, {"encode_image": (images,), "encode_text": (text,)}, check_trace=False)
    torch.jit.save(traced, str(path))
    enc = build_encoder("clip", weights=f"file:{path}")
    assert enc.model_cfg["quick_gelu"]
    rgb, _ = frames(2)
    with torch.no_grad():
        ref = torch.nn.functional.normalize(source.encode_image(enc.preprocess_rgb(rgb)), dim=-1)
    torch.testing.assert_close(enc.encode_image(rgb), ref, atol=1e-5, rtol=0)


def test_open_clip_safetensors_import(tmp_path):
    from safetensors.torch import save_file

    source, _ = create_clip_model("RCLIP-Tiny", seed=8)
    path = tmp_path / "tiny.safetensors"
    save_file({k: v.contiguous() for k, v in source.state_dict().items()}, str(path))
    enc = build_encoder("alpha", weights=f"file:{path}")
    assert not enc.model_cfg["quick_gelu"]
    with torch.no_grad():
        ref = torch.nn.functional.normalize(source.encode_text(enc.tokenize(TEXTS)), dim=-1)
    torch.testing.assert_close(enc.encode_text(TEXTS), ref, atol=1e-6, rtol=0)


def test_corrupt_weight_file(tmp_path):
    path = tmp_path / "broken.pt"
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot be read"):
        build_encoder("clip", weights=f"file:{path}")


def test_openclip_tag_from_local_cache(monkeypatch, tmp_path):
    """A cached open_clip tag loads without the network; OpenAI tags get QuickGELU and OpenAI mean/std."""
    from safetensors.torch import save_file

    source, _ = create_clip_model("RCLIP-Tiny", seed=9, quick_gelu=True)
    path = tmp_path / "open_clip_model.safetensors"
    save_file({k: v.contiguous() for k, v in source.state_dict().items()}, str(path))
    monkeypatch.setattr(weights_mod, "cached_openclip_file", lambda pcfg: str(path))
    monkeypatch.setattr(weights_mod, "network_available", lambda *a, **k: pytest.fail("network probed"))
    enc = build_encoder("clip", weights="openclip:ViT-B-32/openai")
    assert enc.model_cfg["quick_gelu"] and enc.weights == "openclip:ViT-B-32/openai"
    assert enc.image_mean == pytest.approx((0.48145466, 0.4578275, 0.40821073))
    with torch.no_grad():
        ref = torch.nn.functional.normalize(source.encode_text(enc.tokenize(TEXTS)), dim=-1)
    torch.testing.assert_close(enc.encode_text(TEXTS), ref, atol=1e-6, rtol=0)


def test_vit_b_backbone_config_is_usable():
    from rclip_policy.encoders.clip import arch_from_config
    from rclip_policy.encoders.configs import get_model_config

    for name in ("ViT-B-16", "ViT-B/32"):
        arch = arch_from_config(get_model_config(name))
        assert arch is not None and arch["vision_width"] == 768 and arch["image_size"] == 224


def test_unregistered_architecture_is_inferred_from_shapes(tmp_path):
    from open_clip.model import CLIP

    cfg = {"embed_dim": 16,
           "vision_cfg": {"image_size": 16, "layers": 1, "width": 64, "head_width": 64, "patch_size": 8},
           "text_cfg": {"context_length": 8, "vocab_size": 49408, "width": 64, "heads": 1, "layers": 1}}
    torch.manual_seed(0)
    source = CLIP(**cfg).eval()
    path = tmp_path / "odd.pt"
    torch.save({"state_dict": {f"module.{k}": v for k, v in source.state_dict().items()}}, path)
    enc = build_encoder("clip", weights=f"file:{path}")
    assert enc.backbone.startswith("inferred-ViT-i16-p8-w64-l1") and enc.image_size == 16
    rgb, _ = frames(2)
    with torch.no_grad():
        ref = torch.nn.functional.normalize(source.encode_image(enc.preprocess_rgb(rgb)), dim=-1)
    torch.testing.assert_close(enc.encode_image(rgb), ref, atol=1e-6, rtol=0)
    loaded = load_encoder(save_encoder(enc, tmp_path / "odd-ckpt"))
    torch.testing.assert_close(loaded.encode_image(rgb), enc.encode_image(rgb), atol=0, rtol=0)
