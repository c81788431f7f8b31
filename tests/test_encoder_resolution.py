"""A run's encoder names are resolved once (``identity.resolve_run`` -> ``ResolvedRun.source``), and its label, its
run id's encoder part, its saved policy's identity and its build all read that one resolution: checked for an
alias, a versioned shipped name, a plug-in, a timm name with another encoder's text tower, and the baselines.

No rendering and no real encoder: the build is replaced by a recorder that returns a fake encoder.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import rclip_policy.encoders as encoders
from rclip_policy.encoders import names
from rclip_policy.encoders.plugins import register_encoder, unregister_encoder
from rclip_policy.encoders.registry import ENCODERS
from rclip_policy.pipeline import Session, resolve_run
from rclip_policy.pipeline.encoder_source import encoder_identity

from fakes import FakeEncoder
from fakes import tiny_run_config as _tiny


@pytest.fixture
def lookups(monkeypatch) -> list[str]:
    """Every name looked up in the registries (``names.resolve_any``), in order."""
    seen: list[str] = []
    real = names.resolve_any
    monkeypatch.setattr(names, "resolve_any", lambda name: seen.append(name) or real(name))
    return seen


@pytest.fixture
def builds(monkeypatch) -> list[object]:
    """The targets the runs build from (``encoders.build_target``), each giving a fake encoder."""
    seen: list[object] = []
    monkeypatch.setattr(encoders, "build_target",
                        lambda target, **kw: seen.append(target) or FakeEncoder(frame_text=True))
    return seen


@pytest.fixture
def plugin():
    register_encoder("resolved-once-enc")(lambda **kw: FakeEncoder(frame_text=True))
    yield "resolved-once-enc"
    unregister_encoder("resolved-once-enc")


@pytest.mark.parametrize("kw, label, targets", [
    ({"encoder": "alpha-clip"}, "alpha", [ENCODERS["alpha"]]),
    ({"encoder": "clip", "weights": "shipped:clip-mini@v3"}, "clip", [ENCODERS["clip"]]),
    ({"encoder": "timm:test_vit", "text_encoder": "robotic-clip"}, "timm:test_vit+text:robotic",
     ["test_vit", ENCODERS["robotic"]]),
    ({"encoder": "Robotic-CLIP", "text": "onehot"}, "robotic+text:onehot", [ENCODERS["robotic"]]),
])
def test_label_identity_and_build_read_one_resolution(tmp_path: Path, lookups, builds, kw, label, targets) -> None:
    run = resolve_run(_tiny(tmp_path, **kw))
    names_given = [kw["encoder"]] + ([kw["text_encoder"]] if "text_encoder" in kw else [])
    assert lookups == names_given  # each name looked up once: label, run id and (below) the build read the result
    assert run.encoder == run.source.label == label and all(u.run_ids for u in run.units)
    identity = encoder_identity(run.source)
    assert {k: run.settings[run.tasks[0]][k] for k in identity} == identity  # the run id hashes the one resolution's identity
    session = Session(run, progress=False)
    try:
        session.build_encoder()
    finally:
        session.close()
    assert builds == targets and lookups == names_given  # the build read the resolved targets: no second look-up


def test_a_versioned_name_resolves_to_the_weights_given(tmp_path: Path, lookups) -> None:
    """``shipped:clip-mini@v3`` is built as given and identified as the default it is (so committed run ids stay found after a rebuild)."""
    versioned = resolve_run(_tiny(tmp_path, encoder="clip", weights="shipped:clip-mini@v3"))
    default = resolve_run(_tiny(tmp_path, encoder="clip"))
    assert versioned.source.image.weights == "shipped:clip-mini@v3"
    assert default.source.image.weights == ENCODERS["clip"].weights
    assert versioned.run_ids() == default.run_ids()


def test_a_plugin_is_resolved_once_and_built_from_its_spec(tmp_path: Path, lookups, builds, plugin) -> None:
    run = resolve_run(_tiny(tmp_path, encoder=plugin.upper()))
    assert lookups == [plugin.upper()] and run.encoder == plugin
    session = Session(run, progress=False)
    try:
        session.build_encoder()
    finally:
        session.close()
    assert [getattr(t, "name", None) for t in builds] == [plugin] and lookups == [plugin.upper()]


@pytest.mark.parametrize("baseline", ["proprio", "expert"])
def test_baselines_need_no_look_up_and_no_build(tmp_path: Path, lookups, builds, baseline) -> None:
    run = resolve_run(_tiny(tmp_path, encoder=baseline.upper()))
    assert run.encoder == run.source.label == baseline and run.source.image.target is None
    session = Session(run, progress=False)
    try:
        session.build_encoder()
    finally:
        session.close()
    assert lookups == [] and builds == [] and session.encoder is None
