"""Bring-your-own-encoder: the contract probe, the three plug-in routes, the adapters and the text sources.

All on CPU without network: timm models with random weights (``test_vit``, 0.3 M parameters), plain modules, and a
throwaway installed package (a ``.dist-info`` with ``entry_points.txt`` on ``sys.path``) found through the real
``importlib.metadata`` machinery.
"""

from __future__ import annotations

import importlib
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from rclip_policy.encoders import (
    ENTRY_POINT_GROUP,
    EncoderContractError,
    ImagePreprocess,
    ModuleEncoder,
    OneHotText,
    PairedEncoder,
    UnknownNameError,
    WeightsUnavailableError,
    build_encoder,
    check_encoder,
    list_encoders,
    register_encoder,
    unregister_encoder,
    with_text_source,
)
from rclip_policy.encoders.contract import Encoder, FrameTextEncoder, probe_batch
from rclip_policy.encoders.contract import declared

TINY = "random:RCLIP-Tiny"


def tiny_module_encoder(name: str = "tiny-module", dim: int = 6) -> ModuleEncoder:
    """A plain module: mean colour of a 16 px frame through a seeded linear map."""
    torch.manual_seed(0)
    model = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(3, dim))
    return ModuleEncoder(model, ImagePreprocess(size=16), name=name)


# ------------------------------------------------------------------------------------------------ the probe
class BrokenEncoder:
    """A contract-shaped encoder whose encode_image can be made to misbehave in one way at a time."""

    name, embed_dim, uses_mask, has_text, text_depends_on_frames = "broken", 4, False, False, False
    device, fingerprint = torch.device("cpu"), "broken-v0"

    def __init__(self, fault: str) -> None:
        self.fault = fault

    def encode_image(self, rgb, mask=None):
        b = len(rgb)
        if self.fault == "raises":
            raise RuntimeError("CUDA out of memory (pretend)")
        if self.fault == "shape":
            return torch.zeros(b, 4, 2)
        if self.fault == "size":
            return torch.zeros(b, 5)
        if self.fault == "dtype":
            return torch.zeros(b, 4, dtype=torch.int64)
        if self.fault == "nan":
            return torch.full((b, 4), float("nan"))
        if self.fault == "list":
            return [[0.0] * 4] * b
        return torch.zeros(b, 4)


@pytest.mark.parametrize("fault, words", [
    ("raises", "raised RuntimeError: CUDA out of memory"), ("shape", "shape (2, 4, 2), expected (2, 4)"),
    ("size", "shape (2, 5), expected (2, 4)"), ("dtype", "dtype torch.int64"), ("nan", "NaN"),
    ("list", "returned a list, not a tensor"),
])
def test_probe_names_the_encoder_and_the_fault(fault, words):
    with pytest.raises(EncoderContractError) as err:
        check_encoder(BrokenEncoder(fault))
    assert "'broken'" in str(err.value) and words in str(err.value)


def test_probe_passes_a_good_encoder_and_checks_text_when_asked():
    check_encoder(BrokenEncoder("none"))  # image-only: fine on its own
    with pytest.raises(EncoderContractError, match="no text tower.*--text-encoder.*--text onehot"):
        check_encoder(BrokenEncoder("none"), need_text=True)


def test_probe_rejects_missing_members():
    class NoFingerprint:
        name, embed_dim, uses_mask, text_depends_on_frames, device = "nofp", 4, False, False, "cpu"

        def encode_image(self, rgb, mask=None):
            return torch.zeros(len(rgb), 4)

    with pytest.raises(EncoderContractError, match=r"'nofp'.*missing \['fingerprint'\]"):
        check_encoder(NoFingerprint())


def test_shipped_encoders_follow_the_contract():
    for name in ("clip", "alpha", "robotic"):
        enc = build_encoder(name, weights=TINY)
        check_encoder(enc)
        assert isinstance(enc, Encoder) and enc.has_text and declared(enc).text_in_image_space
    assert isinstance(build_encoder("robotic", weights=TINY), FrameTextEncoder)


def test_fingerprint_tracks_weights_and_preprocessing():
    a, b = build_encoder("clip", weights=TINY, seed=0), build_encoder("clip", weights=TINY, seed=1)
    assert a.fingerprint == build_encoder("clip", weights=TINY, seed=0).fingerprint != b.fingerprint
    m1, m2 = tiny_module_encoder(), tiny_module_encoder()
    m2.preprocess = ImagePreprocess(size=32)
    assert m1.fingerprint != m2.fingerprint


# ---------------------------------------------------------------------------------------- the three routes
def test_register_encoder_decorator_route():
    @register_encoder("my-test-enc", description="a tiny test module")
    def make(device="cpu", seed=0):
        assert device == "cpu"
        return tiny_module_encoder("my-test-enc")

    try:
        enc = build_encoder("my-test-enc")
        check_encoder(enc)
        row = {r["name"]: r for r in list_encoders()}["my-test-enc"]
        assert row["source"] == f"register_encoder in {__name__}" and row["description"] == "a tiny test module"
        with pytest.raises(UnknownNameError, match="plug-ins: .*my-test-enc"):
            build_encoder("my-test-enx")
        with pytest.raises(EncoderContractError, match="takes no weights argument"):
            build_encoder("my-test-enc", weights="file:x.pt")
    finally:
        unregister_encoder("my-test-enc")
    with pytest.raises(ValueError, match="built-in encoder name"):
        register_encoder("clip")(make)


def _write_plugin_package(root: Path, module: str, body: str) -> None:
    (root / f"{module}.py").write_text(textwrap.dedent(body))


PLUGIN_BODY = """
    import torch
    from torch import nn
    from rclip_policy.encoders import ImagePreprocess, ModuleEncoder

    def make(device="cpu", weights=None, seed=0):
        torch.manual_seed(seed)
        model = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(3, 5))
        return ModuleEncoder(model, ImagePreprocess(size=16), name="ep-enc", weights=weights or "none",
                             device=device)

    def broken(device="cpu"):
        raise RuntimeError("no such checkpoint: /models/x.pt")
"""


def test_entry_point_route_through_importlib_metadata(tmp_path, monkeypatch):
    _write_plugin_package(tmp_path, "rclip_test_plugin_pkg", PLUGIN_BODY)
    dist = tmp_path / "rclip_test_plugin_pkg-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: rclip-test-plugin-pkg\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\nep-enc = rclip_test_plugin_pkg:make\nep-broken = rclip_test_plugin_pkg:broken\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    rows = {r["name"]: r for r in list_encoders()}
    assert "rclip_test_plugin_pkg:make" in rows["ep-enc"]["source"]
    assert "rclip-test-plugin-pkg 0.1" in rows["ep-enc"]["source"]
    assert "rclip_test_plugin_pkg" not in sys.modules  # listing does not import plug-ins
    enc = build_encoder("ep-enc", weights="file:local.pt", seed=3)
    check_encoder(enc)
    assert enc.embed_dim == 5 and enc.weights == "file:local.pt"
    with pytest.raises(EncoderContractError, match="'ep-broken'.*raised while being built.*no such checkpoint"):
        build_encoder("ep-broken")


def test_module_factory_route(tmp_path, monkeypatch):
    _write_plugin_package(tmp_path, "rclip_test_factory_mod", PLUGIN_BODY)
    monkeypatch.syspath_prepend(str(tmp_path))
    enc = build_encoder("rclip_test_factory_mod:make")
    check_encoder(enc)
    with pytest.raises(UnknownNameError, match="cannot import module 'rclip_no_such_mod'"):
        build_encoder("rclip_no_such_mod:make")
    with pytest.raises(UnknownNameError, match="has no attribute 'nope'"):
        build_encoder("rclip_test_factory_mod:nope")


def test_unknown_name_lists_names_and_syntaxes():
    with pytest.raises(UnknownNameError) as err:
        build_encoder("dinov9")
    msg = str(err.value)
    for part in ("clip", "alpha", "robotic", "timm:<timm model name>", "package.module:factory"):
        assert part in msg


# ------------------------------------------------------------------------------------------------ adapters
def test_timm_random_weights_and_its_data_config():
    enc = build_encoder("timm:test_vit", weights="random")
    check_encoder(enc)
    assert enc.name == "timm:test_vit" and enc.embed_dim == 64 and not enc.has_text
    assert enc.preprocess.size == 160 and enc.preprocess.mean == (0.5, 0.5, 0.5)  # the model's own data config
    small = build_encoder("timm:test_vit@64", weights="random")
    assert small.preprocess.size == 64 and small.embed_dim == 64
    rgb, _ = probe_batch(3, 48)
    torch.testing.assert_close(enc.encode_image(rgb), build_encoder("timm:test_vit", weights="random").encode_image(rgb))
    assert enc.fingerprint != build_encoder("timm:test_vit", weights="random", seed=1).fingerprint


def test_timm_local_file_and_offline_hub(tmp_path, monkeypatch):
    import timm
    from safetensors.torch import save_file

    torch.manual_seed(7)
    model = timm.create_model("test_vit", num_classes=0)
    save_file(model.state_dict(), str(tmp_path / "vit.safetensors"))
    enc = build_encoder("timm:test_vit", weights=f"file:{tmp_path / 'vit.safetensors'}")
    rgb, _ = probe_batch(2, 32)
    ref = torch.nn.functional.normalize(model.eval()(enc.preprocess(rgb, torch.device("cpu"), torch.float32)), dim=-1)
    torch.testing.assert_close(enc.encode_image(rgb), ref)
    monkeypatch.setenv("RCLIP_OFFLINE", "1")
    with pytest.raises(WeightsUnavailableError, match="need the network.*--weights random"):
        build_encoder("timm:test_vit")
    with pytest.raises(UnknownNameError, match="timm has no model"):
        build_encoder("timm:no_such_model_xyz", weights="random")
    with pytest.raises(UnknownNameError, match="timm:<model>@<size>"):
        build_encoder("timm:test_vit@big")


def test_module_encoder_with_a_plain_callable():
    w = torch.arange(6, dtype=torch.float32).reshape(3, 2)
    enc = ModuleEncoder(lambda x: x.mean(dim=(2, 3)) @ w, ImagePreprocess(size=8, mean=(0, 0, 0), std=(1, 1, 1)),
                        name="callable", normalize=False)
    assert enc.embed_dim == 2
    rgb = np.full((1, 8, 8, 3), 255, np.uint8)  # every channel 1.0 after scaling
    torch.testing.assert_close(enc.encode_image(rgb), torch.tensor([[6.0, 9.0]]))  # (1,1,1) @ w


# -------------------------------------------------------------------------------------------- text sources
def test_onehot_codes_and_unknown_instruction():
    text = OneHotText(["open microwave", "slide cabinet"])
    torch.testing.assert_close(text.encode_text(["slide cabinet", "open microwave"]),
                               torch.tensor([[0.0, 1.0], [1.0, 0.0]]))
    with pytest.raises(UnknownNameError, match="no code for.*known instructions: open microwave, slide cabinet"):
        text.encode_text(["close door"])
    assert OneHotText().text_dim == 5  # the five benchmark tasks


def test_image_only_encoders_need_a_text_source():
    image = tiny_module_encoder()
    with pytest.raises(EncoderContractError, match="no text tower.*--text-encoder clip.*--text onehot"):
        with_text_source(image)
    onehot = with_text_source(image, text="onehot")
    check_encoder(onehot)
    assert onehot.name == "tiny-module+text:onehot" and onehot.text_dim == 5 and not declared(onehot).text_in_image_space
    clip = build_encoder("clip", weights=TINY)
    paired = with_text_source(image, text_encoder=clip, text_encoder_name="clip")
    check_encoder(paired)
    torch.testing.assert_close(paired.encode_text(["open microwave"]), clip.encode_text(["open microwave"]))
    assert paired.embed_dim == 6 and paired.text_dim == clip.embed_dim and not declared(paired).needs_mask
    with pytest.raises(UnknownNameError, match="unknown text source 'bag-of-words'"):
        with_text_source(image, text="bag-of-words")


def test_pairing_with_robotic_text_keeps_frames_and_masks():
    robotic = build_encoder("robotic", weights=TINY)
    paired = PairedEncoder(tiny_module_encoder(), robotic, "robotic")
    check_encoder(paired)
    assert paired.text_depends_on_frames and declared(paired).needs_mask and not paired.uses_mask
    rgb, mask = probe_batch(2, 32)
    torch.testing.assert_close(paired.encode_text_with_frames(["open microwave"] * 2, rgb, mask, rgb[::-1], mask),
                               robotic.encode_text_with_frames(["open microwave"] * 2, rgb, mask, rgb[::-1], mask))


def test_liv_reward_refuses_text_outside_the_image_space():
    from rclip_policy.baselines.reward import LIVReward

    paired = with_text_source(tiny_module_encoder(), text="onehot")
    with pytest.raises(ValueError, match="needs text features in the image features' space.*'onehot'"):
        LIVReward(None, paired)  # type: ignore[arg-type] - refused before the env is touched


# ----------------------------------------------------------------------------------------- encoder layers
def test_importing_encoders_pulls_in_no_simulator():
    code = ("import sys, rclip_policy.encoders; "
            "bad = [m for m in ('mujoco', 'rclip_policy.envs', 'rclip_policy.gl') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


LAYERS = ["contract", "digest", "configs", "augment", "query", "base", "clip", "alpha", "robotic", "kinds",
          "checkpoint", "versions", "weights", "registry", "plugins", "names", "adapters", "text", "featurize",
          "factory"]


def test_encoder_modules_import_one_way():
    """Each module of rclip_policy.encoders imports only modules listed before it in LAYERS (no circles)."""
    import ast

    folder = Path(importlib.import_module("rclip_policy.encoders").__file__).parent
    modules = {p.stem for p in folder.glob("*.py")} - {"__init__", "errors"}
    assert modules <= set(LAYERS), f"add {sorted(modules - set(LAYERS))} to LAYERS"
    for name in modules:
        tree = ast.parse((folder / f"{name}.py").read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
                dep = node.module.split(".")[0]
                if dep != "errors":
                    assert LAYERS.index(dep) < LAYERS.index(name), f"{name} imports .{dep} (a later layer)"


# ----------------------------------------------------------------------------------- the declared contract
def test_declared_reads_the_contract_once_with_defaults():
    from rclip_policy.encoders.contract import EncoderSpec

    clip = build_encoder("clip", weights=TINY)
    spec = declared(clip)
    assert isinstance(spec, EncoderSpec) and spec.text_in_image_space and spec.text_source == "own"
    assert spec.text_dim == spec.embed_dim and spec.normalized and not spec.needs_mask
    robotic = declared(build_encoder("robotic", weights=TINY))
    assert robotic.uses_mask and robotic.needs_mask and robotic.text_depends_on_frames
    paired = declared(with_text_source(clip, text="onehot"))
    assert paired.text_source == "onehot" and not paired.text_in_image_space


def test_a_plugin_with_equal_text_and_image_sizes_does_not_share_a_space_unless_it_says_so():
    """Same-size towers are not taken to share one space: LIV's image-text terms stay off for an undeclared
    plug-in and come on when it declares ``text_in_image_space = True``."""
    from rclip_policy.pipeline.encoder_source import text_terms_note

    from fakes import FakeEncoder

    class Undeclared:  # a plug-in with a text tower of the image size that declares nothing more
        name, embed_dim, text_dim, uses_mask, has_text, text_depends_on_frames = "plain", 4, 4, False, True, False
        device, fingerprint = torch.device("cpu"), "plain-0"

        def encode_image(self, rgb, mask=None):
            return torch.ones(len(rgb), 4)

        def encode_text(self, texts):
            return torch.ones(len(texts), 4)

    undeclared = Undeclared()
    check_encoder(undeclared, need_text=True)
    assert not declared(undeclared).text_in_image_space and text_terms_note(undeclared).startswith("off")
    assert declared(FakeEncoder()).text_in_image_space and text_terms_note(FakeEncoder()) == "on"


def test_module_encoder_is_the_front_door():
    """docs/plugins.md section 0: ``ModuleEncoder(model, preprocess, name)`` follows the contract as it is."""
    from rclip_policy.encoders import ImagePreprocess, ModuleEncoder

    model = torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(3 * 16 * 16, 5))
    enc = ModuleEncoder(model, ImagePreprocess(size=16), "my-model")
    check_encoder(enc)
    spec = declared(enc)
    assert (spec.name, spec.embed_dim, spec.has_text, spec.uses_mask, spec.text_in_image_space) == \
        ("my-model", 5, False, False, False)
    assert declared(with_text_source(enc, text="onehot")).text_source == "onehot"
