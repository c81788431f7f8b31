"""``kitchen --demo-shift SPEC`` (``data.demo_shift``, ``data.demo_renders``): the spec's parsing, canonical label
and refusals, the training range kept below the evaluation's held-out shifts, the per-(demo, view) draws, a real
render of a tiny demo dataset (the demo's states and actions, other pixels), the run id (unchanged by the
default) and a tiny run end to end on fakes. The CLI and the sweep axis: tests/test_demo_views.py
(``test_kitchen_and_sweep_take_the_view_options``).

Fast, except the one test that renders (2 short demos at 32 px, one view: a few seconds; marked ``render``).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import types
from pathlib import Path

import numpy as np
import pytest

from rclip_policy.common.errors import UnknownNameError
from rclip_policy.data.demo_shift import (DEMO_SHIFT_LIMITS, DemoShift, SeededShiftSet, demo_shift_label,
                                          view_magnitudes, view_shift)
from rclip_policy.envs.shifts import LightShift, ShiftScene, ShiftSet
from rclip_policy.pipeline import KitchenRunConfig, planned_runs, run_kitchen

from fakes import FakeEncoder, episode
from fakes import tiny_run_config as _tiny


# ------------------------------------------------------------------------------------------------ the spec
def test_specs_parse_to_one_canonical_label() -> None:
    assert DemoShift.parse("none") == DemoShift() and not DemoShift().active and DemoShift().label == "none"
    assert demo_shift_label("") == "none"
    spec = DemoShift.parse(" light=0.2 , camera=0.005")  # any order, spaces: families in registry order
    assert (spec.camera, spec.light, spec.texture, spec.views, spec.seed) == (0.005, 0.2, 0.0, 2, 0)
    assert spec.label == "camera=0.005,light=0.2,views=2"  # views always shown, seed only when not 0
    assert DemoShift.parse(spec.label) == spec == DemoShift.parse("camera=0.005,light=0.2,views=2,seed=0")
    assert DemoShift.parse("texture=0.1,views=3,seed=4").label == "texture=0.1,views=3,seed=4"
    assert DemoShift.parse("camera=0.005,none,light=0.1").label == "light=0.1,views=2"  # 'none' starts over
    assert spec.slug == "camera0p005_light0p2_views2"  # a Minari-safe dataset name part
    assert KitchenRunConfig(demo_shift="light=0.2,camera=0.005").demo_shift == spec.label
    assert KitchenRunConfig(demo_shift=spec.label).specs().training.demo_shift == spec
    assert KitchenRunConfig().specs().training.demo_shift == DemoShift()


@pytest.mark.parametrize("text, error, match", [
    ("kettle=0.1", UnknownNameError, "'kettle' is refused .*changes? .*state.*valid: family=max with camera <= 0.01, "
                                     "light <= 0.3, texture <= 0.2"),
    ("distractor=0.05", UnknownNameError, "'distractor' is refused .held out"),
    ("bogus=1", UnknownNameError, "unknown key 'bogus'; valid: family=max with camera <= 0.01"),
    ("camera", UnknownNameError, "'camera' needs a value"),
    ("camera=0.05", ValueError, r"camera=0.05 is outside the training range \[0, 0.01\]"),
    ("light=0.5", ValueError, r"light=0.5 is outside the training range \[0, 0.3\]"),
    ("texture=0.5", ValueError, r"texture=0.5 is outside the training range \[0, 0.2\]"),
    ("camera=-0.001", ValueError, "outside the training range"),
    ("light=nan", ValueError, "outside the training range"),
    ("camera=far", ValueError, "camera='far': camera must be a number"),
    ("camera=0.005,views=0", ValueError, "views must be >= 1"),
    ("camera=0.005,views=1.5", ValueError, "views must be an integer"),
    ("views=3", ValueError, "randomises nothing: give a family"),
])
def test_bad_specs_say_what_is_valid(text: str, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        DemoShift.parse(text)
    with pytest.raises(error, match=match):  # the config canonicalises at construction
        KitchenRunConfig(demo_shift=text)


def test_the_training_range_stays_below_every_held_out_evaluation_shift() -> None:
    """The evaluation's held-out shifts (the invariance gate's and the robustness table's strong ones) are beyond
    the limits, each refused as a training maximum; the mild ones (camera=0.003, light=0.1, texture=0.15) inside."""
    from rclip_policy.pretrain.shift_ranges import heldout_views  # noqa: PLC0415

    held = [ShiftSet.parse(v).shifts[0] for v in heldout_views() + ("light=0.5",)]
    for s in held:
        if s.name in DEMO_SHIFT_LIMITS:
            assert DEMO_SHIFT_LIMITS[s.name] < s.magnitude
            with pytest.raises(ValueError, match="outside the training range"):
                DemoShift(**{s.name: s.magnitude})
        else:  # distractor: refused as a family
            with pytest.raises(UnknownNameError, match="refused"):
                DemoShift.parse(s.label)
    assert {s.name for s in held} >= set(DEMO_SHIFT_LIMITS)  # every allowed family has a held-out part
    for mild in ("camera=0.003", "light=0.1", "texture=0.15"):
        assert DemoShift.parse(mild).active


# ----------------------------------------------------------------------------------------------- the draws
def test_draws_are_deterministic_per_demo_and_view_and_within_the_range() -> None:
    spec = DemoShift.parse("camera=0.01,light=0.3,texture=0.2,views=4")
    draws = {(s, v): view_magnitudes(spec, "open_microwave", s, v) for s in range(5) for v in range(4)}
    for mags in draws.values():
        assert set(mags) == {"camera", "light", "texture"}
        assert all(0 <= mags[f] <= getattr(spec, f) for f in mags)
    assert len({tuple(m.values()) for m in draws.values()}) == len(draws)  # demos and views all differ
    assert view_magnitudes(spec, "open_microwave", 3, 2) == draws[3, 2]  # the same on every call
    assert view_magnitudes(spec, "slide_cabinet", 3, 2) != draws[3, 2]  # the task is part of the seed
    assert view_magnitudes(dataclasses.replace(spec, seed=1), "open_microwave", 3, 2) != draws[3, 2]
    cams = [draws[s, v]["camera"] for s in range(5) for v in range(4)]
    assert max(cams) > 0.5 * spec.camera  # uniform in [0, max], not squeezed at 0
    assert view_magnitudes(DemoShift.parse("light=0.3"), "open_microwave", 0, 0).keys() == {"light"}


def _light_scene() -> ShiftScene:
    model = types.SimpleNamespace(light_diffuse=np.full((2, 3), 0.5), light_specular=np.full((2, 3), 0.3),
                                  light_dir=np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]), nlight=2)
    return ShiftScene(model, np.zeros(30), None)  # type: ignore[arg-type] - the light shift reads these fields


def test_a_views_shift_draws_from_its_own_generator_not_the_evaluations() -> None:
    """Two views of one demo (one reset seed) at the same magnitude still differ; the evaluation's ShiftSet of the
    same reset seed draws other values; the same view draws the same values again."""
    def lit(shift: ShiftSet, reset_seed: int = 7) -> np.ndarray:
        scene = _light_scene()
        shift.apply(scene, reset_seed)
        return np.concatenate([scene.model.light_diffuse.ravel(), scene.model.light_dir.ravel()])

    light = (LightShift(0.2),)
    a, b = SeededShiftSet(light, entropy=(1, 2, 7, 0)), SeededShiftSet(light, entropy=(1, 2, 7, 1))
    assert not np.allclose(lit(a), lit(b))
    assert not np.allclose(lit(a), lit(ShiftSet(light)))
    np.testing.assert_array_equal(lit(a), lit(SeededShiftSet(light, entropy=(1, 2, 7, 0)), reset_seed=99))
    spec = DemoShift.parse("light=0.3")
    shift = view_shift(spec, "open_microwave", 7, 1)  # a ShiftSet: the env takes it as it is
    assert isinstance(shift, ShiftSet) and [s.name for s in shift.shifts] == ["light"]
    assert shift.shifts[0].magnitude == view_magnitudes(spec, "open_microwave", 7, 1)["light"]
    assert shift.entropy != view_shift(spec, "open_microwave", 7, 0).entropy


# ------------------------------------------------------------------------------------------------ renders
def test_a_mismatched_render_is_refused() -> None:
    from rclip_policy.data.demo_renders import RenderMismatchError, check_same_motion  # noqa: PLC0415

    ep = episode(0)
    check_same_motion(ep, ep.proprio.copy(), ep.actions.copy(), "demo 0 view 0")
    moved = ep.proprio.copy()
    moved[3, 0] += 0.01
    with pytest.raises(RenderMismatchError, match="demo 0 view 0: the expert re-rolled under the shift did not "
                                                  "reproduce the demo .*Only visual shifts"):
        check_same_motion(ep, moved, ep.actions, "demo 0 view 0")
    with pytest.raises(RenderMismatchError, match="steps 5 vs 4"):
        check_same_motion(ep, ep.proprio[:-1], ep.actions[:-1], "demo 0 view 0")


def test_an_interrupted_collection_keeps_its_finished_renders(tmp_path: Path, monkeypatch) -> None:
    """Renders are staged one by one: after a crash at the third render a rerun renders only the missing ones,
    then packs all, view-major (rendering and Minari replaced by synthetic episodes and a recorder)."""
    from rclip_policy.data import demo_renders  # noqa: PLC0415
    from rclip_policy.data.demos import DemoConfig, save_staged  # noqa: PLC0415

    demos, made, packed, crash = [episode(s, t=3) for s in (4, 9)], [], [], [True]
    monkeypatch.setattr(demo_renders, "load_demos", lambda path: demos)
    (tmp_path / "rclip" / "clean-v0").mkdir(parents=True)
    (tmp_path / "rclip" / "clean-v0" / "rclip.json").write_text("{}")
    monkeypatch.setattr(demo_renders, "dataset_dir", lambda cfg, out: Path(out) / "rclip" / "clean-v0")

    def render(cfg, spec, staging, view, seed, proprio, actions):
        if len(made) == 2 and crash[0]:
            raise KeyboardInterrupt  # the run is stopped while rendering its third
        made.append((view, seed))
        save_staged(demo_renders._stage_path(staging, view, seed), episode(seed, t=3))

    def pack(cfg, episodes, out, seconds, name, extra_meta):
        packed.append(([e.seed for e in episodes], extra_meta["views"], name))
        return Path(out) / "rclip" / f"{name}-v0"

    monkeypatch.setattr(demo_renders, "_stage_render", render)
    monkeypatch.setattr(demo_renders, "write_minari", pack)
    cfg, spec = DemoConfig("switch_on_light", episodes=2), DemoShift.parse("light=0.1,views=2")
    with pytest.raises(KeyboardInterrupt):
        demo_renders.collect_renders(cfg, spec, tmp_path, progress=False)
    assert made == [(0, 4), (0, 9)]
    assert not packed and not (tmp_path / "rclip" / f"{demo_renders.renders_name(cfg, spec)}-v0").exists()
    crash[0] = False  # the rerun goes through
    demo_renders.collect_renders(cfg, spec, tmp_path, progress=False)
    assert made == [(0, 4), (0, 9), (1, 4), (1, 9)]  # the finished two were not rendered again
    assert packed == [([4, 9, 4, 9], [0, 0, 1, 1], demo_renders.renders_name(cfg, spec))]


@pytest.mark.render
def test_a_render_of_a_real_demo_has_its_states_and_actions_and_other_pixels(demo_dataset, tmp_path) -> None:
    """Renders of the 2-demo, 32 px session dataset (copied: the fixture stays as it is): their own dataset
    beside the demos, view-major, each render the demo's proprio and actions with other frames; a second call
    finds the dataset; the staging is gone."""
    from rclip_policy.data.demo_renders import collect_renders, renders_dir  # noqa: PLC0415
    from rclip_policy.data.demos import DemoConfig, load_demos  # noqa: PLC0415

    _, ds = demo_dataset
    shutil.copytree(ds, tmp_path / "rclip" / ds.name)
    cfg, spec = DemoConfig("switch_on_light", episodes=2, image_size=32), DemoShift.parse("camera=0.01,light=0.3,"
                                                                                       "texture=0.2,views=1")
    path = collect_renders(cfg, spec, tmp_path, progress=False)
    assert path == renders_dir(cfg, spec, tmp_path) and path.parent == tmp_path / "rclip"  # beside the demos
    assert "-dshift-camera0p01_light0p3_texture0p2_views1" in path.name
    clean, renders = load_demos(ds), load_demos(path)
    assert [r.seed for r in renders] == [c.seed for c in clean]
    for c, r in zip(clean, renders):
        np.testing.assert_array_equal(r.proprio, c.proprio)
        np.testing.assert_array_equal(r.actions, c.actions)
        assert r.rgb.shape == c.rgb.shape and np.abs(r.rgb.astype(int) - c.rgb).mean() > 1.0
    meta = json.loads((path / "rclip.json").read_text())
    assert meta["demo_shift_label"] == spec.label and meta["views"] == [0, 0]
    assert meta["magnitudes"][0] == view_magnitudes(spec, "switch_on_light", clean[0].seed, 0)
    assert meta["demo_dataset"] == json.loads((ds / "rclip.json").read_text())
    assert not (tmp_path / ".staging" / path.name[:-3]).exists()
    stamp = (path / "rclip.json").stat().st_mtime_ns
    assert collect_renders(cfg, spec, tmp_path, progress=False) == path
    assert (path / "rclip.json").stat().st_mtime_ns == stamp  # found, not rendered again


# ------------------------------------------------------------------------------------------------ run ids
def test_the_default_keeps_the_run_ids_and_a_spec_changes_them() -> None:
    ids = lambda **kw: planned_runs(KitchenRunConfig(encoder="random", **kw))[0].run_ids  # noqa: E731
    assert ids() == ids(demo_shift="none")
    assert ids(demo_shift="camera=0.005") != ids() and ids(demo_shift="camera=0.005") == ids(
        demo_shift="camera=0.005,views=2,seed=0")
    assert ids(demo_shift="camera=0.005,views=3") != ids(demo_shift="camera=0.005")
    assert ids(demo_shift="camera=0.005", augment="drq") not in (ids(demo_shift="camera=0.005"), ids(augment="drq"))
    floor = lambda **kw: planned_runs(KitchenRunConfig(encoder="proprio", **kw))[0].run_ids  # noqa: E731
    assert floor(demo_shift="camera=0.005") == floor()  # renders change the frames only: the floor's row is shared



def test_augments_clean_and_liv_alone_choose_what_trains_on_the_renders() -> None:
    """``--augment liv=0`` beside ``--demo-shift``: the LIV head trains on the clean demos only (BC on all), its own
    run id; ``clean=0``: BC on the renders only; alone (no renders to choose among) it is refused."""
    from rclip_policy.data.views import DemoAugment  # noqa: PLC0415
    from rclip_policy.pipeline.specs import TrainingSpec  # noqa: PLC0415
    from rclip_policy.pipeline.training import training_episodes  # noqa: PLC0415

    ids = lambda **kw: planned_runs(KitchenRunConfig(encoder="random", **kw))[0].run_ids  # noqa: E731
    plain = ids(demo_shift="camera=0.005")
    assert ids(demo_shift="camera=0.005", augment="liv=0") != plain
    assert ids(demo_shift="camera=0.005", augment="liv=0,clean=0") not in (plain, ids(demo_shift="camera=0.005",
                                                                                       augment="liv=0"))
    assert KitchenRunConfig(augment="clean=0,liv=0").augment == "clean=0,liv=0"
    with pytest.raises(ValueError, match="--demo-shift"):
        planned_runs(KitchenRunConfig(encoder="random", augment="liv=0"))
    with pytest.raises(ValueError, match="augments nothing"):
        DemoAugment.parse("views=8,liv=0")
    clean, renders = [episode(seed=0), episode(seed=1)], [episode(seed=0), episode(seed=1)]
    spec = lambda text: TrainingSpec(augment=DemoAugment.parse(text))  # noqa: E731
    same = lambda got, want: [id(e) for e in got] == [id(e) for e in want]  # noqa: E731 - the very episodes
    bc, head = training_episodes(clean, renders, spec("liv=0"))
    assert same(bc, clean + renders) and same(head, clean)
    bc, head = training_episodes(clean, renders, spec("clean=0"))
    assert same(bc, renders) and same(head, renders)
    bc, head = training_episodes(clean, renders, spec("none"))
    assert same(bc, clean + renders) and same(head, clean + renders)

@pytest.fixture
def fake_renders(monkeypatch):
    """Replace the renders' collection by a dataset folder of the demos' synthetic episodes (no rendering; the
    conftest ``fake_demos`` loader reads it); counts collections."""
    from rclip_policy.pipeline import session as session_mod  # noqa: PLC0415

    calls = []

    def collect(cfg, spec, out, progress=True, workers=1):
        calls.append((cfg.task, spec.label))
        target = Path(out) / "rclip" / f"{cfg.name}-dshift-{spec.slug}-v0"
        target.mkdir(parents=True, exist_ok=True)
        meta = {"task": cfg.task, "config": dataclasses.asdict(cfg), "demo_shift": spec.identity(),
                "seeds": list(range(cfg.episodes)) * spec.views}
        (target / "rclip.json").write_text(json.dumps(meta))
        return target

    monkeypatch.setattr(session_mod, "collect_renders", collect)
    return calls


def test_a_tiny_randomised_run_end_to_end(tmp_path: Path, fake_demos, fake_renders, saved_run, monkeypatch) -> None:
    """The conftest saved run (no renders) and the same config with ``--demo-shift``: a new run id holding the
    label, the renders collected once, one more cache file (their 2 x 2 episodes; the demos' is the saved run's)."""
    import rclip_policy.encoders as encoders  # noqa: PLC0415

    monkeypatch.setattr(encoders, "build_target", lambda *a, **k: FakeEncoder(frame_text=True))
    shared = dict(encoder="random", cache_dir=tmp_path / "cache", data_dir=tmp_path / "demos")
    before = sorted((tmp_path / "cache").glob("*.npz"))
    (rec,) = run_kitchen(_tiny(tmp_path / "b", demo_shift="camera=0.005,views=2", **shared), progress=False)
    assert rec.run_id != saved_run.record.run_id and rec.config["demo_shift"] == "camera=0.005,views=2"
    assert "demo_shift" not in saved_run.record.config
    assert fake_renders == [("switch_on_light", "camera=0.005,views=2")]
    assert rec.config["details"]["feature_cache_hit"] == {"switch_on_light": False}  # the renders were encoded
    new = sorted(set((tmp_path / "cache").glob("*.npz")) - set(before))
    assert len(before) == 1 and len(new) == 1 and "-dshift-camera0p005_views2" in new[0].name
    with np.load(new[0]) as z:
        assert len(json.loads(str(z["meta"]))["episodes"]) == 2 * 2
    (both,) = run_kitchen(_tiny(tmp_path / "c", demo_shift="camera=0.005,views=2", augment="drq,views=1", **shared),
                          progress=False)  # they compose: the augmented frames' file is added, the renders' read
    assert both.config["demo_shift"] == "camera=0.005,views=2" and both.config["augment"] == "shift=4,views=1"
    assert len(set((tmp_path / "cache").glob("*.npz")) - set(before)) == 2 and len(fake_renders) == 2
