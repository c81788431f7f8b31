"""Plug-in and image-only encoders in the pipeline: an encoder object with one-hot instructions end to end,
text sources (checked and hashed), and encoders refused before any work (no text tower, a broken plug-in).

Fast: synthetic demos (the ``fake_demos`` fixture of conftest.py), evaluation horizons of a few steps.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from rclip_policy.envs.tasks import UnknownNameError
from rclip_policy.pipeline import planned_runs, run_kitchen

from fakes import FakeEncoder
from fakes import tiny_run_config as _tiny


# ------------------------------------------------------------------------------ plug-in and image-only encoders
def _image_only(name: str = "tiny-image", dim: int = 6):
    from rclip_policy.encoders import ImagePreprocess, ModuleEncoder

    torch.manual_seed(0)
    return ModuleEncoder(nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(3, dim)),
                         ImagePreprocess(size=16), name=name)


@pytest.mark.render
def test_encoder_object_with_onehot_text(tmp_path: Path, fake_demos) -> None:
    """An image-only encoder object runs end to end with one-hot instructions; the record says the LIV
    image-text terms were off, and the label carries the text source."""
    cfg = _tiny(tmp_path, encoder=_image_only(), text="onehot")
    (rec,) = run_kitchen(cfg, progress=False)
    assert rec.encoder == "tiny-image+text:onehot" and rec.run_id.startswith("tiny-image+text-onehot__")
    assert rec.config["text"] == "onehot" and rec.config["encoder_fingerprint"] == cfg.encoder.fingerprint
    assert rec.config["details"]["liv_text_terms"].startswith("off: the instruction features come from 'onehot'")
    assert "clip" not in rec.config["details"]["liv_final_loss"]  # only the image VIP term was trained
    (again,) = run_kitchen(cfg, progress=False)  # resumed from the record
    assert again.to_dict() == rec.to_dict() and fake_demos == ["switch_on_light"]


def test_image_only_encoder_without_text_source_fails_before_any_work(tmp_path: Path, fake_demos) -> None:
    from rclip_policy.encoders import EncoderContractError

    with pytest.raises(EncoderContractError, match="no text tower.*--text-encoder clip.*--text onehot"):
        run_kitchen(_tiny(tmp_path, encoder=_image_only()), progress=False)
    assert fake_demos == [] and not (tmp_path / "runs" / "records").exists()


def test_broken_plugin_is_refused_on_the_probe_batch(tmp_path: Path, fake_demos) -> None:
    """A plug-in returning the wrong shape fails with one clear error before any demo is collected or encoded:
    no record and no cache entry is written."""
    from rclip_policy.encoders import EncoderContractError, register_encoder, unregister_encoder

    class WrongShape(FakeEncoder):
        def image_features(self, rgb, mask):
            return super().image_features(rgb, mask)[:, :3]  # embed_dim says 8

    @register_encoder("wrong-shape-enc")
    def make():
        return WrongShape()

    try:
        with pytest.raises(EncoderContractError, match=r"'fake'.*encode_image returned shape \(2, 3\)"):
            run_kitchen(_tiny(tmp_path, encoder="wrong-shape-enc"), progress=False)
    finally:
        unregister_encoder("wrong-shape-enc")
    assert fake_demos == [] and not (tmp_path / "runs" / "records").exists() and not (tmp_path / "cache").exists()


def test_text_source_options_are_checked_and_hashed(tmp_path: Path) -> None:
    from rclip_policy.pipeline import validate_config

    base = planned_runs(_tiny(tmp_path, encoder="clip"))[0].run_ids["switch_on_light"]
    paired = planned_runs(_tiny(tmp_path, encoder="clip", text_encoder="robotic"))[0].run_ids["switch_on_light"]
    assert paired.startswith("clip+text-robotic__") and paired != base
    assert validate_config(_tiny(tmp_path, encoder="timm:test_vit", text_encoder="alpha-clip"))[0] == \
        "timm:test_vit+text:alpha"
    with pytest.raises(ValueError, match="either --text onehot or --text-encoder"):
        validate_config(_tiny(tmp_path, encoder="clip", text_encoder="clip", text="onehot"))
    with pytest.raises(ValueError, match="not to the 'proprio' baseline"):
        validate_config(_tiny(tmp_path, encoder="proprio", text="onehot"))
    with pytest.raises(UnknownNameError, match="unknown text source 'bow'"):
        validate_config(_tiny(tmp_path, encoder="clip", text="bow"))
    with pytest.raises(UnknownNameError, match="unknown encoder 'dinov9'.*timm:<timm model name>.*proprio"):
        validate_config(_tiny(tmp_path, encoder="dinov9"))
