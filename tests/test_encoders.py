"""Frozen encoders: registry, weights, CLIP/Alpha-CLIP/Robotic-CLIP behaviour, imports and checkpoints.

Everything runs on the RCLIP-Tiny config with random (seeded) weights: no network, no shipped files.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import torch
from open_clip.transformer import QuickGELU

from rclip_policy.encoders import (
    AdapterBatch,
    AdapterTrainConfig,
    CheckpointError,
    MissingWeightsError,
    UnknownNameError,
    WeightsUnavailableError,
    alpha_finetune_param_groups,
    build_encoder,
    list_encoders,
    load_encoder,
    load_official_alpha_visual,
    save_encoder,
    train_adapter,
)
from rclip_policy.encoders import weights as weights_mod
from rclip_policy.encoders.clip import create_clip_model
from rclip_policy.encoders.robotic import substitute_action_tokens, text_features_from_embeddings
from rclip_policy.encoders.loop import TrainingStateError

TINY = "random:RCLIP-Tiny"
TEXTS = ["open microwave", "switch on light", "microwave"]


def frames(b: int = 3, h: int = 40, w: int = 48, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (b, h, w, 3), dtype=np.uint8)
    mask = np.zeros((b, h, w), np.uint8)
    for i in range(b):
        y, x = rng.integers(0, h // 2), rng.integers(0, w // 2)
        mask[i, y:y + h // 3, x:x + w // 3] = 1
    return rgb, mask


@pytest.fixture(scope="module")
def encoders():
    return {k: build_encoder(k, weights=TINY) for k in ("clip", "alpha", "robotic")}


def randomize_alpha(encoder, seed: int = 1) -> None:
    with torch.no_grad():
        g = torch.Generator().manual_seed(seed)
        w = encoder.model.visual.conv1_alpha.weight
        w.copy_(torch.randn(w.shape, generator=g) * 0.05)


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


# --------------------------------------------------------------------------------------------------- Alpha-CLIP
def test_zero_init_alpha_reproduces_clip(encoders):
    rgb, mask = frames(4)
    clip_f = encoders["clip"].encode_image(rgb)
    assert torch.count_nonzero(encoders["alpha"].model.visual.conv1_alpha.weight) == 0
    torch.testing.assert_close(encoders["alpha"].encode_image(rgb, mask), clip_f, atol=1e-6, rtol=0)
    torch.testing.assert_close(encoders["alpha"].encode_image(rgb), clip_f, atol=1e-6, rtol=0)


def test_alpha_mask_matters_once_trained():
    enc = build_encoder("alpha", weights=TINY)
    randomize_alpha(enc)
    rgb, mask = frames(2)
    whole = np.ones_like(mask)
    assert not torch.allclose(enc.encode_image(rgb, mask), enc.encode_image(rgb, whole))
    # None = the whole-image mask
    torch.testing.assert_close(enc.encode_image(rgb, None), enc.encode_image(rgb, whole))


def test_mask_preprocessing_matches_official_transform(encoders):
    from torchvision import transforms

    official = transforms.Compose([transforms.ToTensor(), transforms.Resize((32, 32)),
                                   transforms.Normalize(0.5, 0.26)])
    _, mask = frames(2, 40, 48)
    ours = encoders["alpha"].preprocess_mask(mask, 2)
    theirs = torch.stack([official((m * 255).astype(np.uint8)) for m in mask])
    torch.testing.assert_close(ours, theirs, atol=1e-5, rtol=0)


def official_alpha_state_dict(encoder) -> dict[str, torch.Tensor]:
    """The encoder's visual tower in the official Alpha-CLIP release layout (OpenAI names, attn.in_proj.*)."""
    out = {}
    for k, v in encoder.model.visual.state_dict().items():
        k = k.replace("attn.in_proj_weight", "attn.in_proj.weight").replace("attn.in_proj_bias", "attn.in_proj.bias")
        out[k] = v
    return out


def test_official_alpha_checkpoint_import(tmp_path):
    source = build_encoder("alpha", weights=TINY, seed=7)
    randomize_alpha(source, seed=3)
    sd = official_alpha_state_dict(source)
    assert "transformer.resblocks.0.attn.in_proj.weight" in sd and "conv1_alpha.weight" in sd
    path = tmp_path / "clip_tiny_alpha.pth"
    torch.save(sd, path)
    rgb, mask = frames(3)
    enc = build_encoder("alpha", weights=f"{TINY}+file:{path}")  # text tower from the (seed 0) base
    torch.testing.assert_close(enc.encode_image(rgb, mask), source.encode_image(rgb, mask), atol=1e-6, rtol=0)
    with pytest.raises(CheckpointError, match=r"\+file:"):
        build_encoder("alpha", weights=f"file:{path}")
    with pytest.raises(CheckpointError, match="mask channel"):
        build_encoder("clip", weights=f"{TINY}+file:{path}")


def test_official_alpha_checkpoint_bad_keys_are_named():
    enc = build_encoder("alpha", weights=TINY)
    sd = official_alpha_state_dict(enc)
    del sd["ln_post.weight"]
    sd["transformer.resblocks.0.attn.lora_A"] = torch.zeros(1)
    with pytest.raises(CheckpointError) as err:
        load_official_alpha_visual(enc.model, sd)
    assert "ln_post.weight" in str(err.value) and "lora_A" in str(err.value)
    assert "missing" in str(err.value) and "unexpected" in str(err.value)


def test_alpha_finetune_param_groups(encoders):
    enc = build_encoder("alpha", weights=TINY)
    groups = alpha_finetune_param_groups(enc)
    assert [g["lr"] for g in groups] == [pytest.approx(4e-5), pytest.approx(4e-7)]
    assert groups[0]["params"][0] is enc.model.visual.conv1_alpha.weight
    text_params = {id(p) for p in enc.model.transformer.parameters()}
    assert not any(id(p) in text_params for g in groups for p in g["params"])
    torch.optim.AdamW(groups)  # a valid optimizer spec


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


# -------------------------------------------------------------------------------------------------- Robotic-CLIP
def test_text_from_embeddings_equals_encode_text(encoders):
    model = encoders["robotic"].model
    tokens = encoders["robotic"].tokenize(TEXTS)
    with torch.no_grad():
        ours = text_features_from_embeddings(model, model.token_embedding(tokens), tokens)
        torch.testing.assert_close(ours, model.encode_text(tokens), atol=1e-6, rtol=0)


def test_action_substitution_changes_only_action_positions(encoders):
    enc = encoders["robotic"]
    tokens, mask = enc.tokenize_with_actions(["switch on light", "microwave"])
    assert mask[0].nonzero().flatten().tolist() == [1, 2] and mask[1].sum() == 0
    with torch.no_grad():
        e = enc.model.token_embedding(tokens)
        e_action = torch.randn(2, e.shape[-1])
        e2 = substitute_action_tokens(e, e_action, mask)
    changed = (e2 != e).any(dim=-1)
    assert changed[0].nonzero().flatten().tolist() == [1, 2] and not changed[1].any()
    torch.testing.assert_close(e2[0, 1], e_action[0])
    torch.testing.assert_close(e2[0, 2], e_action[0])


def test_robotic_text_depends_on_frames(encoders):
    enc = encoders["robotic"]
    rgb, mask = frames(3)
    rgb2, mask2 = frames(3, seed=1)
    plain = enc.encode_text(TEXTS)
    a = enc.encode_text_with_frames(TEXTS, rgb, mask, rgb, mask)
    b = enc.encode_text_with_frames(TEXTS, rgb, mask, rgb2, mask2)
    assert not torch.allclose(a[:2], plain[:2]) and not torch.allclose(a[:2], b[:2])
    # "microwave" has no action word: nothing is substituted
    torch.testing.assert_close(a[2], plain[2], atol=1e-6, rtol=0)
    # the cached-adapter path the wrapper uses gives the same features
    s_a, s_b = enc.encode_frame_embedding(rgb, mask), enc.encode_frame_embedding(rgb2, mask2)
    torch.testing.assert_close(enc.encode_text_with_frame_embeddings(TEXTS, s_a, s_b), b)


def adapter_batches(n: int, b: int = 4):
    for i in range(n):
        rgb1, m1 = frames(b, 32, 32, seed=2 * i)
        rgb2, m2 = frames(b, 32, 32, seed=2 * i + 1)
        yield AdapterBatch(rgb1, m1, rgb2, m2, ["open microwave", "turn on stove", "slide cabinet", "switch on light"])


def test_train_adapter_and_resume(tmp_path):
    enc = build_encoder("robotic", weights=TINY)
    before = {k: v.clone() for k, v in enc.state_dict().items()}
    cfg = AdapterTrainConfig(steps=3, lr=1e-3, log_every=1, ckpt_every=2, progress=False)
    ckpt = tmp_path / "robotic-tiny"
    metrics = train_adapter(enc, adapter_batches(3), cfg, device="cpu", checkpoint_path=ckpt)
    assert metrics["steps"] == 3 and metrics["resumed_from"] == 0 and len(metrics["history"]) == 3
    assert np.isfinite(metrics["loss"]) and metrics["loss_tri"] >= 0
    after = enc.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("adapter."))
    assert all(torch.equal(before[k], after[k]) for k in before if not k.startswith("adapter."))
    assert not enc.training and not any(p.requires_grad for p in enc.parameters())
    loaded = build_encoder("robotic", weights=f"file:{ckpt}.safetensors")
    assert loaded.provenance["adapter_training"]["step"] == 3
    rgb, mask = frames(2)
    torch.testing.assert_close(loaded.encode_text_with_frames(TEXTS[:2], rgb, mask, rgb, mask),
                               enc.encode_text_with_frames(TEXTS[:2], rgb, mask, rgb, mask))
    # resuming with another learning rate would silently mix two runs: refused, naming the change and the way out
    with pytest.raises(TrainingStateError, match=r"lr: 0\.001 -> 0\.0001.*delete .*robotic-tiny\.train\.pt"):
        train_adapter(enc, adapter_batches(5), AdapterTrainConfig(steps=5, progress=False), checkpoint_path=ckpt)
    # more steps (and other logging periods) with the same settings continue the run
    more = train_adapter(enc, adapter_batches(5), AdapterTrainConfig(steps=5, lr=1e-3, progress=False),
                         checkpoint_path=ckpt)
    assert more["resumed_from"] == 3 and more["steps"] == 5 and [r["step"] for r in more["history"]] == [1, 2, 3, 5]
    # ... and so does the same run uninterrupted, to the same adapter
    whole = build_encoder("robotic", weights=TINY)
    train_adapter(whole, adapter_batches(5), AdapterTrainConfig(steps=5, lr=1e-3, log_every=1, progress=False))
    for k, v in whole.state_dict().items():
        torch.testing.assert_close(v, enc.state_dict()[k], rtol=0, atol=0)
    fresh = train_adapter(build_encoder("robotic", weights=TINY), adapter_batches(2),
                          AdapterTrainConfig(steps=2, progress=False), checkpoint_path=ckpt, restart=True)
    assert fresh["resumed_from"] == 0 and fresh["steps"] == 2


def test_train_adapter_without_triplet():
    enc = build_encoder("robotic-notriplet", weights=TINY)
    metrics = train_adapter(enc, adapter_batches(1), AdapterTrainConfig(steps=1, use_triplet=False, progress=False))
    assert metrics["loss"] == pytest.approx(0.1 * metrics["loss_con"], rel=1e-5)


# --------------------------------------------------------------------------------------------------- checkpoints
@pytest.mark.parametrize("kind", ["clip", "alpha", "robotic"])
def test_checkpoint_round_trip(kind, tmp_path, encoders):
    enc = encoders[kind]
    if kind != "clip":
        enc = build_encoder(kind, weights=TINY)
        randomize_alpha(enc)
    st = save_encoder(enc, tmp_path / kind, provenance={"recipe": "test", "seed": 0})
    config = json.loads(st.with_suffix(".json").read_text())
    assert config["kind"] == kind and config["backbone"] == "RCLIP-Tiny" and config["provenance"]["recipe"] == "test"
    loaded = load_encoder(st, device="cpu", dtype=torch.float32)
    assert type(loaded) is type(enc) and loaded.provenance == {"recipe": "test", "seed": 0}
    rgb, mask = frames(3)
    torch.testing.assert_close(loaded.encode_image(rgb, mask), enc.encode_image(rgb, mask), rtol=0, atol=0)
    torch.testing.assert_close(loaded.encode_text_with_frames(TEXTS, rgb, mask, rgb, mask),
                               enc.encode_text_with_frames(TEXTS, rgb, mask, rgb, mask), rtol=0, atol=0)


def test_checkpoint_errors(tmp_path, encoders):
    st = save_encoder(encoders["clip"], tmp_path / "clip")
    with pytest.raises(CheckpointError, match="'clip' encoder, but a 'robotic'"):
        build_encoder("robotic", weights=f"file:{st}")
    with pytest.raises(CheckpointError, match="'clip' encoder"):
        load_encoder(st, kind="alpha")
    # corrupt weights: caught by the sha256, and without it by safetensors itself
    st.write_bytes(b"\x00" * 64)
    with pytest.raises(CheckpointError, match="sha256"):
        load_encoder(st)
    js = st.with_suffix(".json")
    config = json.loads(js.read_text())
    config.pop("sha256")
    js.write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match="not a readable safetensors"):
        load_encoder(st)
    st.unlink()
    with pytest.raises(CheckpointError, match="without its weights"):
        load_encoder(js)
    js.write_text("{not json")
    (tmp_path / "clip.safetensors").write_bytes(b"")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_encoder(st)
    js.unlink()
    with pytest.raises(CheckpointError, match="no JSON config"):
        load_encoder(st)
    with pytest.raises(MissingWeightsError):
        load_encoder(tmp_path / "nothing-here")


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


def test_robotic_from_alpha_keeps_alpha_features():
    from rclip_policy.encoders import robotic_from_alpha

    alpha = build_encoder("alpha", weights=TINY)
    randomize_alpha(alpha)
    robotic = robotic_from_alpha(alpha, seed=2)
    rgb, mask = frames(2)
    torch.testing.assert_close(robotic.encode_image(rgb, mask), alpha.encode_image(rgb, mask), atol=0, rtol=0)
    assert robotic.model is not alpha.model and robotic.kind == "robotic"
    assert not any(p.requires_grad for p in robotic.parameters())


# ------------------------------------------------------------------------------------ substitution modes
def test_additive_substitution_is_saved_and_honoured_through_the_registry(tmp_path):
    """An ``add`` checkpoint loads through ``build_encoder`` in ``add`` mode (it used to run as ``replace``)."""
    from rclip_policy.encoders import AdapterConfig, robotic_from_alpha
    from rclip_policy.encoders.configs import default_adapter_config

    alpha = build_encoder("alpha", weights=TINY)
    randomize_alpha(alpha)
    cfg = AdapterConfig(**{**default_adapter_config("RCLIP-Tiny").to_dict(), "substitution": "add"})
    enc = robotic_from_alpha(alpha, adapter_cfg=cfg, seed=3)
    with torch.no_grad():  # a visibly non-zero adapter output, so the two modes differ
        enc.adapter.vit.proj.mul_(50.0)
    st = save_encoder(enc, tmp_path / "robotic-add")
    assert json.loads(st.with_suffix(".json").read_text())["adapter"]["substitution"] == "add"
    loaded = build_encoder("robotic", weights=f"file:{st}")
    assert loaded.adapter_cfg.substitution == "add"
    rgb, mask = frames(3)
    text = loaded.encode_text_with_frames(TEXTS, rgb, mask, rgb[::-1], mask[::-1])
    torch.testing.assert_close(text, enc.encode_text_with_frames(TEXTS, rgb, mask, rgb[::-1], mask[::-1]))
    # the additive formula by hand: e' = e + m * (s_a + s_b) / 2
    tokens, m = loaded.tokenize_with_actions(TEXTS)
    with torch.no_grad():
        s = (loaded.frame_embedding(rgb, mask) + loaded.frame_embedding(rgb[::-1], mask[::-1])) / 2
        e = loaded.model.token_embedding(tokens) + s[:, None] * m[..., None]
        by_hand = torch.nn.functional.normalize(text_features_from_embeddings(loaded.model, e, tokens), dim=-1)
        replaced = substitute_action_tokens(loaded.model.token_embedding(tokens), s, m, "replace")
        as_replace = torch.nn.functional.normalize(text_features_from_embeddings(loaded.model, replaced, tokens), dim=-1)
    torch.testing.assert_close(text, by_hand)
    assert (text[:2] - as_replace[:2]).abs().max() > 1e-3  # rows with an action word differ between the modes


def test_old_checkpoint_with_provenance_only_substitution_loads_as_add(tmp_path):
    """Files written before AdapterConfig.substitution kept the mode in their provenance: honoured, not dropped."""
    enc = build_encoder("robotic", weights=TINY)
    st = save_encoder(enc, tmp_path / "old", provenance={"substitution": "replace",
                                                          "experimental_substitution": "add"})
    js = st.with_suffix(".json")
    config = json.loads(js.read_text())
    config["adapter"].pop("substitution")
    js.write_text(json.dumps(config))
    assert load_encoder(st).adapter_cfg.substitution == "add"
    with pytest.raises(ValueError, match="substitution must be one of replace, add"):
        from rclip_policy.encoders import AdapterConfig

        AdapterConfig(substitution="multiply")
