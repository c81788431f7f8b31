"""``pretrain.shift_ranges``: the shipped recipe is inside the limits, the held-out views are beyond them, and the
pretraining's appearance randomisation never touches what the held-out parts change (light direction, materials)."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from rclip_policy.cli import app
from rclip_policy.envs.shifts import CameraShift, LightShift, ShiftSet, TextureShift, shift_names
from rclip_policy.encoders.augment import AugmentConfig
from rclip_policy.pretrain.config import RECIPE_NAMES, BuildConfig
from rclip_policy.pretrain.scenes import SceneRecipe, randomize_appearance
from rclip_policy.pretrain.presets import RECIPES, V3_AUGMENT
from rclip_policy.pretrain.shift_ranges import LIMITS, check_build, check_recipe, family_ranges, heldout_views


def test_every_shift_family_has_a_row_and_the_text_follows_the_recipe() -> None:
    rows = family_ranges()
    assert list(rows) == shift_names()
    # the shipped recipe (v3): the fixed camera, half of the training views moved in 2-D by up to 4 px of 128
    assert rows["camera"].pretraining.startswith(
        "the fixed benchmark camera; training views (50% of them) moved in 2-D by up to 3.12%")
    assert "U(0.6, 1.3)" in rows["light"].pretraining and "+-15%" in rows["texture"].pretraining
    assert "brightness x [0.7, 1.3]" in rows["light"].pretraining
    assert family_ranges(augment=V3_AUGMENT) == rows
    v2 = family_ranges(augment=AugmentConfig())  # v2: no view augmentation
    assert v2["camera"].pretraining == "the fixed benchmark camera" and "brightness" not in v2["light"].pretraining
    other = family_ranges(SceneRecipe(light_range=(0.7, 1.2), tint=0.1), camera_jitter=0.4)
    assert "U(0.7, 1.2)" in other["light"].pretraining and "+-10%" in other["texture"].pretraining
    assert "+-2 deg" in other["camera"].pretraining
    assert "never another material" in other["texture"].pretraining  # builds v1-v4: no surface recolouring
    v5 = family_ranges(SceneRecipe(texture=0.3))["texture"]
    assert "U(0, 0.3)" in v5.pretraining and "never" not in v5.pretraining and "0.3" in v5.limit
    assert all(ShiftSet.parse(v) for v in heldout_views())


def test_the_shipped_recipe_is_inside_the_limits_and_a_wider_one_is_refused() -> None:
    check_recipe(SceneRecipe(), BuildConfig.camera_jitter)
    for recipe in RECIPE_NAMES:  # the build checks its own recipe (v3's view augmentation, v5's recolouring included)
        check_build(BuildConfig(recipe=recipe))
    with pytest.raises(ValueError, match="camera jitter"):
        check_build(BuildConfig(camera_jitter=1.0))
    assert tuple(RECIPES) == RECIPE_NAMES  # the names the config validates against are the presets' recipes
    for field, value in (("shift", 0.1), ("rotate_deg", 5.0), ("scale", 0.2), ("brightness", 0.8)):
        with pytest.raises(ValueError, match=f"view augmentation {field}"):
            check_recipe(SceneRecipe(), 0.0, (AugmentConfig(**{field: value}),))
    for recipe, jitter, match in ((SceneRecipe(), 1.0, "camera jitter"),
                                  (SceneRecipe(light_range=(0.3, 1.3)), 0.0, "light range"),
                                  (SceneRecipe(tint=0.5), 0.0, "tint")):
        with pytest.raises(ValueError, match=match):
            check_recipe(recipe, jitter)


def test_held_out_magnitudes_are_beyond_the_limits() -> None:
    cam = CameraShift(0.05)
    assert cam.magnitude * cam.DEG_PER_M > 5 * LIMITS.camera_jitter  # degrees of pan/tilt vs the jitter's
    light = LightShift(0.6)  # intensity factor 1 +- 0.6 reaches past the limit on both sides
    assert 1 - light.magnitude < LIMITS.light_range[0] and 1 + light.magnitude > LIMITS.light_range[1]
    assert TextureShift(0.5).magnitude > LIMITS.tint and TextureShift(0.5).magnitude > LIMITS.texture


def test_pretraining_appearance_never_turns_lights_or_swaps_materials(microwave_env) -> None:
    model = microwave_env.model
    originals = {"light": model.light_diffuse.copy(), "mat": model.mat_rgba.copy(), "geom": model.geom_rgba.copy()}
    before = model.light_dir.copy(), model.geom_matid.copy(), model.mat_texid.copy()
    try:
        for seed in range(5):
            randomize_appearance(model, originals, np.random.default_rng(seed), SceneRecipe())
            assert np.array_equal(model.light_dir, before[0]) and np.array_equal(model.geom_matid, before[1])
            assert np.array_equal(model.mat_texid, before[2])
        assert not np.array_equal(model.light_diffuse, originals["light"])  # it did randomise something
    finally:
        randomize_appearance(model, originals, np.random.default_rng(0), SceneRecipe(canonical=True))


def test_shifts_listing_shows_the_held_out_part() -> None:
    res = CliRunner().invoke(app, ["shifts"], env={"COLUMNS": "400"})
    assert res.exit_code == 0, res.output
    assert "held-out part" in res.output and "distractor=0.05" in res.output and "camera=0.05" in res.output
