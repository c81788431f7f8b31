"""Evaluation-time shifts (``envs.shifts``) in the kitchen env: each changes what it should and nothing else,
deterministic per seed, no leak into the next reset, clear errors for bad names and magnitudes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rclip_policy.common.errors import UnknownNameError
from rclip_policy.envs import make_kitchen_env
from rclip_policy.envs.render import CAMERAS
from rclip_policy.envs.shifts import (KETTLE_QPOS, SHIFTS, CameraShift, LightShift, ShiftSet, TextureShift,
                                      as_shift_set, move_camera, surface_geoms)
from rclip_policy.envs.render import object_geom_ids
from rclip_policy.envs.tasks import OBJECT_BODIES

import mujoco  # noqa: E402 - after rclip_policy, which picks the GL backend

SEED = 1_000_003
VISUAL = ("camera=0.05", "light=0.5", "texture=0.5", "distractor=0.05")


@pytest.fixture(scope="module")
def env():
    e = make_kitchen_env("open_microwave", image_size=32)
    yield e
    e.close()


def _reset(env, shift, seed: int = SEED, steps: int = 0):
    env.shift = shift
    obs, _ = env.reset(seed=seed)
    action = np.linspace(-0.5, 0.5, 9, dtype=np.float32)
    for _ in range(steps):
        obs, *_ = env.step(action)
    seg = env.renderer.segmentation(env.data)
    return obs, env.data.qpos.copy(), env.data.qvel.copy(), seg


@pytest.fixture(scope="module")
def canonical(env):
    return _reset(env, None, steps=2)


@pytest.mark.parametrize("text", VISUAL)
def test_visual_shifts_change_frames_but_not_the_state(env, canonical, text) -> None:
    obs0, q0, v0, seg0 = canonical
    obs, q, v, seg = _reset(env, text, steps=2)
    assert not np.array_equal(obs["pixels"], obs0["pixels"])
    assert np.array_equal(q, q0) and np.array_equal(v, v0) and np.array_equal(obs["proprio"], obs0["proprio"])
    if text.startswith(("light", "texture")):  # appearance only: every pixel shows the same geom
        assert np.array_equal(seg, seg0) and np.array_equal(obs["mask"], obs0["mask"])


def test_camera_shift_moves_frames_and_masks_together(env, canonical) -> None:
    obs0, *_ = canonical
    obs, *_ = _reset(env, "camera=0.05", steps=2)
    assert not np.array_equal(obs["mask"], obs0["mask"]) and obs["mask"].any()
    # the mask comes from the same moved camera: a renderer set to the shifted camera by hand gives it again
    from rclip_policy.envs.render import SceneRenderer

    cam = env.renderer._camera
    ren = SceneRenderer(env.model, 32, 32, CAMERAS["default"])
    ren._camera = cam
    try:
        assert np.array_equal(ren.mask(env.data, env._geoms), obs["mask"])
        assert np.array_equal(ren.rgb(env.data), obs["pixels"])
    finally:
        ren.close()


def test_distractors_are_not_the_task_object(env, canonical) -> None:
    obs0, _, _, seg0 = canonical
    env.shift = "distractor=0.2"
    obs, _ = env.reset(seed=SEED)
    for _ in range(2):
        obs, *_ = env.step(np.linspace(-0.5, 0.5, 9, dtype=np.float32))
    seg = env.renderer.segmentation(env.data)
    changed = seg != seg0
    assert changed.any() and np.all(seg[changed] == -1)  # drawn over the kitchen, as no model geom
    assert np.all(obs["mask"] <= obs0["mask"])  # may hide the object, never add to it


@pytest.mark.render
def test_kettle_shift_moves_the_kettle_only(env) -> None:
    _, q0, _, _ = _reset(env, None)
    obs, q, _, _ = _reset(env, "kettle=0.1")
    moved = np.flatnonzero(q != q0)
    assert set(moved) <= {KETTLE_QPOS, KETTLE_QPOS + 1} and len(moved)
    assert 0 < np.linalg.norm(q[KETTLE_QPOS:KETTLE_QPOS + 2] - q0[KETTLE_QPOS:KETTLE_QPOS + 2]) <= 0.1 + 1e-9


@pytest.mark.render
def test_same_seed_same_frames_and_no_leak(env) -> None:
    a, *_ = _reset(env, "camera=0.05,light=0.5,texture=0.5,distractor=0.05,kettle=0.1")
    b, *_ = _reset(env, "camera=0.05,light=0.5,texture=0.5,distractor=0.05,kettle=0.1")
    other, *_ = _reset(env, "camera=0.05,light=0.5,texture=0.5,distractor=0.05,kettle=0.1", seed=SEED + 1)
    assert np.array_equal(a["pixels"], b["pixels"]) and not np.array_equal(a["pixels"], other["pixels"])
    plain_after, q_after, _, seg_after = _reset(env, None)
    fresh = make_kitchen_env("open_microwave", image_size=32)
    try:
        plain, _ = fresh.reset(seed=SEED)
        assert np.array_equal(plain_after["pixels"], plain["pixels"]) and np.array_equal(q_after, fresh.data.qpos)
        assert np.array_equal(plain_after["mask"], plain["mask"])
    finally:
        fresh.close()


@pytest.mark.render
def test_composed_shifts_draw_what_each_draws_alone(env) -> None:
    _reset(env, "camera=0.05")
    alone = env.renderer._camera.lookat[:]
    _reset(env, "light=0.3,camera=0.05")
    assert np.allclose(env.renderer._camera.lookat[:], alone)


@pytest.mark.render
def test_texture_shift_leaves_the_task_objects_alone(env) -> None:
    objects = np.concatenate([object_geom_ids(env.model, b) for b in OBJECT_BODIES.values()])
    assert not set(surface_geoms(env.model)) & set(objects)
    before = env.model.geom_rgba[objects].copy()
    _reset(env, "texture=1")
    assert np.array_equal(env.model.geom_rgba[objects], before)


def test_move_camera_turns_about_the_eye() -> None:
    cam = CAMERAS["default"]

    def eye(c):
        a, e = math.radians(c.azimuth), math.radians(c.elevation)
        return np.asarray(c.lookat) - c.distance * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a),
                                                             math.sin(e)])

    turned = move_camera(cam, np.zeros(3), np.array([5.0, -5.0]))
    assert np.allclose(eye(turned), eye(cam)) and turned.azimuth == cam.azimuth + 5
    moved = move_camera(cam, np.array([0.03, 0.0, 0.04]), np.zeros(2))
    assert np.allclose(eye(moved) - eye(cam), [0.03, 0.0, 0.04])


# ------------------------------------------------------------------------------------------------ parsing
def test_parse_label_and_slug_round_trip() -> None:
    s = ShiftSet.parse(" light=0.5 , camera=0.05")
    assert s.label == "camera=0.05,light=0.5" and s.slug == "camera0.05+light0.5"
    assert ShiftSet.parse(s.label) == s and as_shift_set(s.label) == s
    assert ShiftSet.parse("texture").shifts == (TextureShift(TextureShift.default),)
    assert ShiftSet.parse("camera=0.00001").slug == "camera0.00001"
    assert as_shift_set(None) is None and as_shift_set("") is None and as_shift_set(CameraShift()).label == "camera=0.05"
    assert set(SHIFTS) == {"camera", "light", "texture", "distractor", "kettle"}


@pytest.mark.parametrize("text, error, match", [
    ("fog=0.5", UnknownNameError, "unknown shift 'fog'"),
    ("camera=-0.1", ValueError, "finite number >= 0"),
    ("camera=nan", ValueError, "finite number >= 0"),
    ("light=lots", ValueError, "'lots' is not a number"),
    ("light=2", ValueError, "<= 1"),
    ("camera=0.1,camera=0.2", ValueError, "at most once"),
    (",", ValueError, "no shift"),
])
def test_bad_shifts_list_the_valid_ones(text, error, match) -> None:
    with pytest.raises(error, match=match) as info:
        ShiftSet.parse(text)
    if error is UnknownNameError or "finite" in match or "number" in match:
        assert all(name in str(info.value) for name in SHIFTS) and "default" in str(info.value)


def test_camera_shift_needs_a_free_camera() -> None:
    env = make_kitchen_env("open_microwave", image_size=16, camera="left_cap", shift="camera=0.05")
    try:
        with pytest.raises(ValueError, match="free camera"):
            env.reset(seed=0)
    finally:
        env.close()


def test_light_shift_really_turns_the_lights() -> None:
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><light dir='0 0 -1'/></worldbody></mujoco>")
    from rclip_policy.envs.shifts import ShiftScene

    scene = ShiftScene(model, np.zeros(0), None)
    LightShift(0.5).apply(scene, np.random.default_rng(0))
    angle = math.degrees(math.acos(float(np.clip(-model.light_dir[0][2], -1, 1))))
    assert angle == pytest.approx(30.0, abs=1e-6)
