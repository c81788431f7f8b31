"""Alpha-CLIP: the zero-initialised mask channel reproduces CLIP, the mask matters once trained, the official
mask transform, importing the official checkpoint layout, and the fine-tuning parameter groups.

RCLIP-Tiny with random (seeded) weights: no network, no shipped files.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rclip_policy.encoders import (
    CheckpointError,
    alpha_finetune_param_groups,
    build_encoder,
    load_official_alpha_visual,
)

from fakes import TINY, frames, randomize_alpha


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
