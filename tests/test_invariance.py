"""The invariance gate (``pretrain.invariance``, ``rclip-bench encoders gates``): its verdicts on synthetic episodes
where a hand-made encoder is invariant by construction (met) or reads the pixels that a shift changes (not met),
its refusals, and the whole path on a few real renders with a plug-in encoder through the CLI."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from typer.testing import CliRunner

from fakes import FakeEncoder
from rclip_policy.cli import app
from rclip_policy.encoders import register_encoder, unregister_encoder
from rclip_policy.pretrain import invariance as inv
from rclip_policy.pretrain.expert_views import CANON, NEXT, Views, ViewsConfig, neighbour_steps

MARK = np.array([255, 0, 0], np.uint8)


class MarkerCountEncoder(FakeEncoder):
    """Invariant by construction: the feature is an angle set by how many pixels are exactly ``MARK`` (a count,
    so a wrapping roll and any change of the other pixels leave it alone)."""

    def image_features(self, rgb: np.ndarray, mask: np.ndarray | None) -> torch.Tensor:
        count = (rgb == MARK).all(axis=-1).reshape(len(rgb), -1).sum(1).astype(np.float32)
        angle = torch.as_tensor(count) * 0.05
        out = torch.zeros(len(rgb), self.embed_dim)
        out[:, 0], out[:, 1] = torch.cos(angle), torch.sin(angle)
        return F.normalize(out, dim=-1)


def _frames(k: int, offset: int, background: int) -> np.ndarray:
    """(k, 16, 16, 3): frame t shows 8 (t + 1) + offset ``MARK`` pixels (the task's progress) on ``background``."""
    rgb = np.full((k, 16, 16, 3), background, np.uint8)
    for t in range(k):
        flat = rgb[t].reshape(-1, 3)
        flat[: 8 * (t + 1) + offset] = MARK
    return rgb


def _episodes(k: int = 5, seeds: int = 3) -> tuple[list[Views], ViewsConfig]:
    cfg = ViewsConfig(tasks=("open_microwave",), seeds=tuple(range(seeds)), frames=k, shifts=("light=0.3",), roll=2)
    out = []
    for s in range(seeds):
        v = Views("open_microwave", s, k, True, np.arange(k))
        v.rgb[CANON] = _frames(k, offset=s, background=100)  # episodes differ a little (1 pixel per seed)
        v.rgb["light=0.3"] = _frames(k, offset=s, background=160)  # the light moves every background pixel
        v.rgb["roll 2px"] = np.roll(v.rgb[CANON], 2, axis=2)
        for key in v.rgb:
            v.mask[key] = np.zeros(v.rgb[key].shape[:3], np.uint8)
        out.append(v)
    return out, cfg


def _gate(encoder) -> dict:
    views, cfg = _episodes()
    return inv.invariance_gate([(v, inv.episode_features(encoder, v)) for v in views], cfg)


def test_an_invariant_encoder_meets_the_gate() -> None:
    r = _gate(MarkerCountEncoder())
    assert r["met"] is True and r["heldout_met"] is None
    assert r["reference"]["img"]["ratio"] > 0  # the seeds' 1-pixel offsets: a non-zero reference
    for view in ("light=0.3", "roll 2px"):
        assert r["views"][view]["img"] == {"ratio": 0.0, "nn": 1.0, "met": True}  # unmoved: ratio 0, every frame found
        assert r["views"][view]["bc"]["ratio"] == 0.0 and r["views"][view]["met"]


def test_an_encoder_reading_the_changed_pixels_fails_where_they_change() -> None:
    r = _gate(FakeEncoder())  # colour means: the light moves them, a wrapping roll does not
    light, roll = r["views"]["light=0.3"], r["views"]["roll 2px"]
    assert light["img"]["ratio"] > r["reference"]["img"]["ratio"] and not light["img"]["met"]
    assert not light["met"] and r["met"] is False
    assert roll["img"]["ratio"] == pytest.approx(0.0, abs=1e-6) and roll["met"]


def test_nn_below_the_gate_fails_even_with_a_small_ratio() -> None:
    views, cfg = _episodes()
    feats = [(v, inv.episode_features(MarkerCountEncoder(), v)) for v in views]
    for _, f in feats:  # the light view's frames in reverse order: the same set of features, the wrong time steps
        img, full = f["light=0.3"]
        f["light=0.3"] = (img[::-1], full[::-1])
    r = inv.invariance_gate(feats, cfg)
    assert r["views"]["light=0.3"]["img"]["nn"] < inv.NN_GATE and not r["views"]["light=0.3"]["met"]


def test_task_steps_by_hand() -> None:
    canon = np.array([[0.0, 0.0], [1.0, 0.0]])
    neighbour = canon + [0.0, 1.0]  # one env step moves each row by 1
    other = canon + [0.0, 2.0]  # the shifted rows are 2 away: two steps
    assert inv.task_steps(canon, other, neighbour) == pytest.approx(2.0)
    assert neighbour_steps(np.array([0, 5, 10]), 10).tolist() == [1, 6, 9]  # the last state: the step before


def test_with_the_next_step_view_the_gate_reports_displacements_in_task_steps() -> None:
    views, cfg = _episodes()
    for v in views:  # one env step later: one marker pixel more (as far as the next seed's episode, 1 pixel)
        v.rgb[NEXT] = np.stack([_frames(5, offset=v.seed + 1, background=100)[t] for t in range(5)])
        v.mask[NEXT] = v.mask[CANON]
    encoder = MarkerCountEncoder()
    r = inv.invariance_gate([(v, inv.episode_features(encoder, v)) for v in views], cfg)
    assert r["views"]["light=0.3"]["img"]["steps"] == 0.0  # invariant: no step at all
    # seeds 1 or 2 pixels apart, a step 1 pixel: the reference's median is one task step
    assert r["reference"]["img"]["steps"] == pytest.approx(1.0)
    assert r["met"] is True  # reported beside the gate, not part of its verdict
    assert "| 0.0 / 0.0 | yes |" in inv.invariance_markdown({"fake": r})


def test_the_gate_needs_the_between_episode_reference() -> None:
    views, cfg = _episodes(seeds=1)
    with pytest.raises(ValueError, match="at least 2 seeds"):
        inv.invariance_gate([(v, inv.episode_features(MarkerCountEncoder(), v)) for v in views], cfg)


def test_held_out_views_get_their_own_verdict() -> None:
    views, cfg = _episodes()
    r = inv.invariance_gate([(v, inv.episode_features(FakeEncoder(), v)) for v in views], cfg,
                            heldout=("light=0.3",))
    assert r["views"]["light=0.3"]["part"] == "held-out" and r["views"]["roll 2px"]["part"] == "gate"
    assert r["met"] is True and r["heldout_met"] is False  # the roll alone is the gate part here
    md = inv.invariance_markdown({"fake": r})
    assert "| fake | light=0.3 | held-out |" in md and "**MET**; held-out part: not met" in md


def test_scene_views_are_reported_beside_the_gate_without_a_verdict() -> None:
    views, cfg = _episodes()
    cfg = ViewsConfig(tasks=cfg.tasks, seeds=cfg.seeds, frames=cfg.frames, shifts=cfg.shifts, roll=2,
                      scenes=("light-arm",))
    assert cfg.views[-1] == "scene light-arm"
    for v in views:  # the scene view moves every background pixel, as the light does
        v.rgb["scene light-arm"], v.mask["scene light-arm"] = v.rgb["light=0.3"], v.mask["light=0.3"]
    r = inv.invariance_gate([(v, inv.episode_features(FakeEncoder(), v)) for v in views], cfg,
                            heldout=("light=0.3",))
    scene = r["views"]["scene light-arm"]
    assert scene["part"] == "scene" and not scene["met"]  # moved, and reported as such ...
    assert r["met"] is True  # ... but the gate's verdict is its gate views' (the roll here)
    assert r["config"]["scenes"] == ["light-arm"]
    assert "| fake | scene light-arm | scene |" in inv.invariance_markdown({"fake": r})


@pytest.mark.parametrize("scene, scenes, err, match", [("v1", ("v1",), ValueError, "canonical view"),
                                                       ("light-arm", ("light-arm",), ValueError, "canonical view"),
                                                       ("v1", ("nope",), Exception, "valid scenes"),
                                                       ("nope", (), Exception, "valid scenes")])
def test_views_config_refuses_a_bad_scene(scene, scenes, err, match) -> None:
    with pytest.raises(err, match=match):
        ViewsConfig(tasks=("open_microwave",), scene=scene, scenes=scenes)


def test_a_scene_view_renders_the_same_states_in_the_other_scene() -> None:
    from rclip_policy.pretrain.expert_views import collect_views  # noqa: PLC0415

    cfg = ViewsConfig(tasks=("switch_on_light",), seeds=(1_000_000,), frames=3, image_size=48, roll=0,
                      scenes=("light-arm",))
    (v,) = collect_views(cfg)  # raises when the other scene's replay reaches another state
    canon, light = v.rgb[CANON].astype(int), v.rgb["scene light-arm"].astype(int)
    changed = (np.abs(canon - light).max(-1) > 8).mean()
    assert 0 < changed < 0.1  # the arm is drawn with fewer faces; the rest of the kitchen is the same
    assert np.array_equal(v.mask[CANON], v.mask["scene light-arm"])  # the task objects' masks are untouched


def test_gate_views_are_the_issues_plus_the_held_out_part() -> None:
    cfg = inv.gate_views_config()
    assert cfg.views[:4] == ("camera=0.003", "camera=0.01", "light=0.3", "texture=0.15")
    assert cfg.views[-1] == "roll 2px"
    assert set(cfg.views[4:-1]) == {"camera=0.05", "light=0.6", "texture=0.5", "distractor=0.05"}
    assert inv.gate_views_config(heldout=False).views == (*inv.GATE_SHIFTS, "roll 2px")


@pytest.fixture
def gate_plugin():
    @register_encoder("gate-test-enc", description="colour means (test)")
    def make(device="cpu", seed=0):
        return FakeEncoder()

    yield "gate-test-enc"
    unregister_encoder("gate-test-enc")


def test_cli_gates_a_plugin_on_real_renders_and_writes_the_json(gate_plugin, tmp_path) -> None:
    out = tmp_path / "gates.json"
    out.write_text(json.dumps({"clip_zero_shot": {"mean": 1.0}}))  # an existing gates JSON keeps its entries
    res = CliRunner().invoke(app, ["encoders", "gates", "--encoder", gate_plugin, "--tasks", "switch_on_light",
                                   "--seeds", "2", "--frames", "3", "--no-heldout", "--image-size", "32",
                                   "--json", str(out)], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert "| gate-test-enc | other seed (reference) |" in res.output and "**gate**" in res.output
    data = json.loads(out.read_text())
    assert data["clip_zero_shot"] == {"mean": 1.0}
    r = data["invariance"]["gate-test-enc"]
    assert set(r["views"]) == {*inv.GATE_SHIFTS, "roll 2px"} and r["episodes"] == 2
    assert r["made"]["cpu"] and r["made"]["commit"]  # which commit and CPU made the entry
    assert r["config"]["tasks"] == ["switch_on_light"] and isinstance(r["met"], bool)
    # light changes every frame's colours, and the fake reads colour means: moved on a real render
    assert r["views"]["light=0.3"]["cos"] > 0
    assert r["views"]["light=0.3"]["img"]["steps"] > 0 and r["reference"]["bc"]["steps"] > 0  # NEXT rendered
    assert "task steps img / bc" in res.output


@pytest.mark.parametrize("args, match", [
    (["--encoder", "proprio"], "no image features"),
    (["--encoder", "nope"], "valid encoders"),
    (["--encoder", "clip", "--encoder", "alpha", "--weights", "random"], "one --encoder"),
    (["--tasks", "open_fridge"], "valid tasks"),
    (["--seeds", "1"], "seeds"),
    (["--scene", "nope"], "valid scenes"),
    (["--compare-scene", "nope"], "valid scenes"),
    (["--compare-scene", "v1"], "canonical view"),
    (["--scene", "light-arm", "--compare-scene", "light-arm"], "canonical view"),
])
def test_cli_gates_refuses_bad_input(args, match) -> None:
    res = CliRunner().invoke(app, ["encoders", "gates", *args], env={"COLUMNS": "200"})
    assert res.exit_code == 2
    assert re.search(match, res.output), res.output


def test_gate_build_keys_a_known_build_by_its_version() -> None:
    from rclip_policy.encoders.weights import WEIGHTS_DIR  # noqa: PLC0415

    cfg = inv.gate_views_config(heldout=False, tasks=("switch_on_light",), seeds=(1_000_000, 1_000_001), frames=3,
                                image_size=32, shifts=("light=0.3",), roll=0)
    out = inv.gate_build(WEIGHTS_DIR, ["clip"], cfg=cfg)
    assert list(out) == ["clip@v3"]  # the shipped clip-mini is build v3's file (v4 kept it): the first build named
    r = out["clip@v3"]
    assert r["encoder"] == "clip" and r["weights"].endswith("clip-mini.safetensors") and r["weights_fingerprint"]
    assert set(r["views"]) == {"light=0.3"} and isinstance(r["met"], bool)


def test_a_rebuild_keeps_the_old_builds_invariance_entries(tmp_path) -> None:
    from rclip_policy.pretrain.build import _record_gates  # noqa: PLC0415
    from rclip_policy.pretrain.config import BuildConfig  # noqa: PLC0415

    path = tmp_path / "encoders_gates.json"
    path.write_text(json.dumps({"invariance": {"clip@v2": {"met": False}}, "clip_zero_shot": {"mean": 0.9}}))
    _record_gates(BuildConfig(results=tmp_path), {"invariance": {"clip@1234": {"met": True}}}, {})
    data = json.loads(path.read_text())
    assert data["invariance"] == {"clip@v2": {"met": False}, "clip@1234": {"met": True}}  # side by side
    assert data["clip_zero_shot"] == {"mean": 0.9}  # entries this run did not measure are kept
