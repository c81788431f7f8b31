"""``kitchen --augment SPEC`` (``data.views``): the spec's parsing and errors, the K augmented views of the demo
frames (deterministic for a seed), their place in the feature cache's key, what BC and the LIV head train on, the
run id (unchanged by the default), a tiny run end to end and the CLI, in-process.

Fast: the fake encoder and synthetic demos of fakes.py / conftest.py (no rendering).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rclip_policy.cli import app
from rclip_policy.common.errors import UnknownNameError
from rclip_policy.data.views import AUGMENT_PRESETS, DemoAugment, DemoViews, augment_label
from rclip_policy.pipeline import KitchenRunConfig, planned_runs, run_kitchen
from rclip_policy.pipeline.grid import axes_from_text, expand_grid
from rclip_policy.pipeline.training import training_episodes
from rclip_policy.rollouts.feature_cache import cache_key, cached_features

from fakes import FakeEncoder
from fakes import episode as _episode
from fakes import episode_features as _features
from fakes import tiny_run_config as _tiny

runner = CliRunner()


# ------------------------------------------------------------------------------------------------ the spec
def test_presets_and_pairs_parse_to_one_canonical_label() -> None:
    assert DemoAugment.parse("none") == DemoAugment() and not DemoAugment().active
    assert DemoAugment().label == "none" and augment_label("") == "none"
    drq = DemoAugment.parse("drq")
    assert drq == DemoAugment.parse("shift=4,views=4") == DemoAugment(shift=4.0) and drq.label == "shift=4"
    both = DemoAugment.parse("drq, color, views=8, per=episode, clean=0")  # presets compose left to right
    assert (both.shift, both.brightness, both.gain, both.views, both.per, both.clean, both.liv) == \
        (4.0, 0.3, 0.1, 8, "episode", False, True)
    assert both.label == "shift=4,brightness=0.3,contrast=0.2,saturation=0.2,gain=0.1,views=8,per=episode,clean=0"
    assert DemoAugment.parse(both.label) == both  # the label reads back as the same spec
    assert DemoAugment.parse("drq,none,brightness=0.2").label == "brightness=0.2"  # 'none' starts over
    assert KitchenRunConfig(augment="drq").augment == "shift=4" == KitchenRunConfig(augment=drq).augment
    assert KitchenRunConfig(augment="drq").specs().training.augment == drq
    assert KitchenRunConfig().specs().training.augment == DemoAugment()


@pytest.mark.parametrize("text, error, match", [
    ("bogus=1", UnknownNameError, "unknown key 'bogus'; valid keys: shift, scale, rotate, brightness"),
    ("dqr", UnknownNameError, "unknown preset 'dqr'; presets: none, drq, color; or key=value with keys: shift"),
    ("shift=four", ValueError, "shift='four': shift must be a number"),
    ("drq,views=0", ValueError, "views must be >= 1"),
    ("shift=-2", ValueError, "shift must be >= 0"),
    ("blur=1.5", ValueError, "blur is a probability"),
    ("drq,per=step", ValueError, "per must be one of frame, episode"),
    ("drq,clean=yes", ValueError, "clean must be 0 or 1"),
    ("views=8", ValueError, "augments nothing: give a range"),
])
def test_bad_specs_say_what_is_valid(text: str, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        DemoAugment.parse(text)
    with pytest.raises(error, match=match):  # the config canonicalises at construction
        KitchenRunConfig(augment=text)


def test_every_preset_is_a_valid_spec() -> None:
    for name in AUGMENT_PRESETS:
        spec = DemoAugment.parse(name)
        assert spec.active == (name != "none")


# ----------------------------------------------------------------------------------------------- the views
def _mid_grey_episode(seed: int, t: int = 4, size: int = 16):
    """An episode whose frames stay inside (50, 150): brightness changes are not clipped."""
    ep = _episode(seed, t=t, size=size)
    return dataclasses.replace(ep, rgb=(50 + ep.rgb.astype(np.int32) * 100 // 255).astype(np.uint8))


def test_k_views_per_frame_are_made_and_are_deterministic_for_a_seed() -> None:
    eps = [_episode(0), _episode(1, t=3)]
    spec = DemoAugment.parse("drq,color,views=3")
    views = DemoViews(eps, spec)
    assert len(views) == 6
    made = [views[i] for i in range(len(views))]
    assert [(v.seed, len(v.rgb)) for v in made] == [(0, 6), (1, 4)] * 3  # view-major
    for v, ep in zip(made, eps * 3):
        assert v.rgb.shape == ep.rgb.shape and v.rgb.dtype == np.uint8 and not np.array_equal(v.rgb, ep.rgb)
        assert set(np.unique(v.mask)) <= {0, 1} and v.mask.dtype == ep.mask.dtype  # masks moved, still binary
        np.testing.assert_array_equal(v.actions, ep.actions)  # only the frames change
        np.testing.assert_array_equal(v.proprio, ep.proprio)
    assert not np.array_equal(made[0].rgb, made[2].rgb)  # view 0 and view 1 of one demo differ
    again = DemoViews([eps[1]], spec)  # another list, another order: the same views of the same demo
    np.testing.assert_array_equal(again[1].rgb, views[3].rgb)
    other = DemoViews(eps, dataclasses.replace(spec, seed=1))
    assert not np.array_equal(other[0].rgb, views[0].rgb)
    with pytest.raises(IndexError):
        views[6]
    with pytest.raises(ValueError, match="augments nothing"):
        DemoViews(eps, DemoAugment())


def test_per_episode_holds_one_draw_for_all_frames_of_a_view() -> None:
    ep = _mid_grey_episode(2)
    gain = lambda v: (v.rgb.astype(float).sum((1, 2, 3)) / ep.rgb.astype(float).sum((1, 2, 3)))  # noqa: E731
    held = gain(DemoViews([ep], DemoAugment.parse("brightness=0.3,per=episode,views=1"))[0])
    drawn = gain(DemoViews([ep], DemoAugment.parse("brightness=0.3,views=1"))[0])
    assert np.ptp(held) < 0.01 and abs(held[0] - 1) > 0.01  # one brightness factor, away from 1
    assert np.ptp(drawn) > 0.05  # a factor per frame


# ---------------------------------------------------------------------------------------- the feature cache
def test_the_cache_key_changes_with_the_spec_and_not_otherwise() -> None:
    enc = FakeEncoder()
    plain = cache_key(enc, "d", 16)
    assert cache_key(enc, "d", 16, views=None) == plain == cache_key(enc, "d", 16, DemoAugment().feature_identity())
    # the keys the code before --augment gave (computed at 219ce67): no feature file on disk is orphaned
    assert plain == "c4c0fa2f6f8439580ef009638d41be5bcf5c6d8c"
    assert cache_key(FakeEncoder(frame_text=True), "d", 16) == "9949e43f8facc48856dee98b671bbefda6b6d0c5"
    drq = DemoAugment.parse("drq").feature_identity()
    keys = {name: cache_key(enc, "d", 16, DemoAugment.parse(text).feature_identity())
            for name, text in [("drq", "drq"), ("views", "drq,views=8"), ("seed", "drq,seed=1"),
                               ("episode", "drq,per=episode"), ("color", "color")]}
    assert plain not in keys.values() and len(set(keys.values())) == len(keys)
    same = DemoAugment(shift=4.0).feature_identity()
    assert cache_key(enc, "d", 16, drq) == keys["drq"] == cache_key(enc, "d", 16, same)
    # what only chooses the training data shares the views' features
    for text in ("drq,clean=0", "drq,liv=0"):
        assert cache_key(enc, "d", 16, DemoAugment.parse(text).feature_identity()) == keys["drq"]


def test_views_are_cached_apart_from_the_frames_features(tmp_path: Path) -> None:
    eps, spec = [_episode(0), _episode(1)], DemoAugment.parse("drq,views=2")
    plain = cached_features(FakeEncoder(), eps, tmp_path, "d", image_size=16)
    first = cached_features(FakeEncoder(), lambda: DemoViews(eps, spec), tmp_path, "d", image_size=16,
                            views=spec.feature_identity())
    assert not first.hit and first.path != plain.path and len(first.features) == 4
    second = cached_features(FakeEncoder(), lambda: DemoViews(eps, spec), tmp_path, "d", image_size=16,
                             views=spec.feature_identity())
    assert second.hit
    for a, b in zip(first.features, second.features):
        np.testing.assert_array_equal(a.image, b.image)
    assert not np.allclose(first.features[0].image, plain.features[0].image)  # the views change the features


# ------------------------------------------------------------------------------------- what is trained on
def test_bc_trains_on_every_view_and_the_head_as_the_spec_says() -> None:
    feats, views = _features(n=2), _features(n=4)
    spec = KitchenRunConfig(augment="drq,views=2").specs().training
    assert training_episodes(feats, [], spec) == (feats, feats)  # no views: today's training
    bc, head = training_episodes(feats, views, spec)
    assert bc == feats + views and head is bc
    only_views = dataclasses.replace(spec, augment=DemoAugment.parse("drq,clean=0,liv=0"))
    bc, head = training_episodes(feats, views, only_views)
    assert bc == views and head == feats


# ------------------------------------------------------------------------------------------------ run ids
def test_the_default_keeps_the_run_ids_and_a_spec_changes_them() -> None:
    ids = lambda **kw: planned_runs(KitchenRunConfig(encoder="random", **kw))[0].run_ids  # noqa: E731
    assert ids() == ids(augment="none")
    assert ids(augment="drq") != ids() and ids(augment="drq") == ids(augment="shift=4")
    assert ids(augment="drq") != ids(augment="drq,clean=0")  # what BC trains on is part of the run
    floor = lambda **kw: planned_runs(KitchenRunConfig(encoder="proprio", **kw))[0].run_ids  # noqa: E731
    assert floor(augment="drq") == floor()  # the proprio floor has no frames: its row is shared


def test_a_tiny_augmented_run_end_to_end(tmp_path: Path, fake_demos, saved_run, monkeypatch) -> None:
    """The conftest saved run (no augmentation) and the same config with ``--augment``: a new run id holding the
    spec, one more cache file (the views of the 2 demos; the frames' features are the saved run's file)."""
    import json

    import rclip_policy.encoders as encoders

    monkeypatch.setattr(encoders, "build_target", lambda *a, **k: FakeEncoder(frame_text=True))
    shared = dict(encoder="random", cache_dir=tmp_path / "cache", data_dir=tmp_path / "demos")
    before = sorted((tmp_path / "cache").glob("*.npz"))
    (rec,) = run_kitchen(_tiny(tmp_path / "b", augment="drq,views=2", **shared), progress=False)
    assert rec.run_id != saved_run.record.run_id and rec.config["augment"] == "shift=4,views=2"
    assert "augment" not in saved_run.record.config
    assert rec.config["details"]["feature_cache_hit"] == {"switch_on_light": False}  # the views were encoded
    views = sorted(set((tmp_path / "cache").glob("*.npz")) - set(before))
    assert len(before) == 1 and len(views) == 1 and "-views-" in views[0].name
    with np.load(views[0]) as z:
        assert len(json.loads(str(z["meta"]))["episodes"]) == 2 * 2  # K = 2 views of each of the 2 demos


# -------------------------------------------------------------------------------------------- the commands
@pytest.mark.parametrize("option, given, label, bad, says, grid", [
    ("augment", "drq,views=2", "shift=4,views=2", "shift=4,bogus=1", "unknown key 'bogus'; valid keys: shift",
     "none;drq"),
    ("demo_shift", "light=0.2,camera=0.005", "camera=0.005,light=0.2,views=2", "kettle=0.1", "'kettle' is refused",
     "none;camera=0.005"),  # --demo-shift (data.demo_shift, tests/test_demo_shift.py)
])
def test_kitchen_and_sweep_take_the_view_options(option: str, given: str, label: str, bad: str, says: str,
                                                 grid: str, monkeypatch, tmp_path: Path) -> None:
    from rclip_policy import pipeline

    seen = []
    monkeypatch.setattr(pipeline, "run_kitchen",
                        lambda run: seen.append(getattr(run.specs.training, option)) or [])
    monkeypatch.setattr(pipeline, "print_summary", lambda records, **kw: "")
    flag = "--" + option.replace("_", "-")
    res = runner.invoke(app, ["kitchen", "--encoder", "proprio", flag, given, "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert seen[0].label == label
    res = runner.invoke(app, ["kitchen", flag, bad], env={"COLUMNS": "200"})
    assert res.exit_code == 2 and says in res.output

    axes = axes_from_text({option: f"none; {given}", "encoder": "random"})
    assert axes[option] == ["none", label]
    points = expand_grid(axes, KitchenRunConfig(tasks=("switch_on_light",)))
    assert [getattr(p.config, option) for p in points] == ["none", label]
    assert points[1].label() == f"{option}={label}"
    args = ["sweep", "--encoder", "random", "--task", "switch_on_light", flag, grid,
            "--out", str(tmp_path / "runs"), "--dry-run"]
    res = runner.invoke(app, args, env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    for value in grid.split(";"):
        (rid,) = planned_runs(KitchenRunConfig(encoder="random", tasks=("switch_on_light",), **{option: value},
                                               out=tmp_path / "runs"))[0].run_ids.values()
        assert rid in res.output
