"""Encoder checkpoints (safetensors + JSON): round trips of every kind, the errors of broken or mismatched
files, Robotic-CLIP built on Alpha-CLIP, and the substitution mode a checkpoint stores.

RCLIP-Tiny with random (seeded) weights: no network, no shipped files.
"""

from __future__ import annotations

import json

import pytest
import torch

from rclip_policy.encoders import CheckpointError, MissingWeightsError, build_encoder, load_encoder, save_encoder
from rclip_policy.encoders.robotic import substitute_action_tokens, text_features_from_embeddings

from fakes import TEXTS, TINY, frames, randomize_alpha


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
