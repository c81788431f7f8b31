"""Robotic-CLIP: text features from substituted token embeddings, frame-dependent text, and adapter training
(resume, refused setting changes, restart, the no-triplet variant).

RCLIP-Tiny with random (seeded) weights: no network, no shipped files.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rclip_policy.encoders import build_encoder
from rclip_policy.pretrain.adapter_training import AdapterBatch, AdapterTrainConfig, train_adapter
from rclip_policy.pretrain.loop import TrainingStateError
from rclip_policy.encoders.robotic import substitute_action_tokens, text_features_from_embeddings

from fakes import TEXTS, TINY, frames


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


def _with_clean(batches):
    """Each batch paired with a 'clean' version of itself whose later frame is another image (a stand-in for the
    unaugmented pair): the consistency term then has something to pull towards."""
    for i, b in enumerate(batches):
        rgb, m = frames(len(b.instructions), 32, 32, seed=100 + i)
        yield AdapterBatch(b.rgb_t1, b.mask_t1, b.rgb_t2, b.mask_t2, b.instructions,
                           clean=AdapterBatch(b.rgb_t1, b.mask_t1, rgb, m, b.instructions))


def test_consistency_term_pulls_the_text_towards_the_clean_pairs():
    """Trained on the consistency term alone (no contrastive, no triplet term) on one batch, the adapter moves the
    pairs' text towards their clean pairs' text; without the term the loss has no such part."""
    batch = next(_with_clean(adapter_batches(1)))
    enc = build_encoder("robotic", weights=TINY)
    cfg = AdapterTrainConfig(steps=15, lr=1e-2, lam=0.0, use_triplet=False, consistency=1.0, log_every=1,
                             progress=False)
    metrics = train_adapter(enc, [batch] * 15, cfg)
    cons = [row["loss_cons"] for row in metrics["history"]]
    assert cons[0] > 0 and cons[-1] < 0.5 * cons[0]
    assert "loss_cons" not in train_adapter(build_encoder("robotic", weights=TINY), [batch],
                                            AdapterTrainConfig(steps=1, progress=False))
    with pytest.raises(ValueError, match="clean pairs"):
        train_adapter(enc, adapter_batches(1), AdapterTrainConfig(steps=1, consistency=1.0, progress=False))
