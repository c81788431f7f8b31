"""Per shift family: what the encoders' pretraining randomises, what any build may randomise, and the held-out part.

The evaluation-time shifts (:mod:`rclip_policy.envs.shifts`) and the pretraining's randomisation
(:func:`rclip_policy.pretrain.scenes.randomize_appearance`, ``SceneRecipe``, ``BuildConfig.camera_jitter``) meet
here. For each family:

* ``pretraining``: what the shipped build's pretraining renders randomise, written from the recipe's defaults so it
  stays true when they change;
* ``limit``: what any build's pretraining may randomise (:func:`check_recipe` refuses a recipe beyond it; the
  build calls it, so ``--camera-jitter 1``, the session-2 setting, is refused);
* ``heldout``: the part of the family that no pretraining sees, and ``heldout_views``, the shift labels the
  invariance gate reports on as that part (:mod:`.invariance`).

So a build that randomises camera, light or materials to pass the gate's in-range views is still measured on a
part it has never seen. The held-out parts are beyond the limits in magnitude (camera), of another kind than the
pretraining's changes (light direction, other materials, random colours), or wholly absent from pretraining
(distractor shapes).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rclip_policy.pretrain.config import BuildConfig
from rclip_policy.pretrain.scenes import SceneRecipe

__all__ = ["FamilyRange", "LIMITS", "family_ranges", "heldout_views", "check_recipe", "check_build"]


@dataclass(frozen=True)
class Limits:
    """What any build's pretraining renders may randomise (the held-out parts start beyond)."""

    camera_jitter: float = 0.5  # x (+-5 cm look-at, +-10 cm distance, +-5 deg): +-2.5 degrees at most
    light_range: tuple[float, float] = (0.5, 1.5)  # light intensity factor
    tint: float = 0.25  # per-channel tint of the model's own materials and colours, +-
    texture: float = 0.3  # surface recolouring magnitude (material-swap share and colour blend; texture=0.5 held out)
    # the training views' 2-D augmentation (encoders.augment): far inside the held-out 5 cm / 5 degree camera move
    image_shift: float = 0.04  # of the image side (5 px at 128)
    image_rotate_deg: float = 2.5
    image_scale: float = 0.05
    brightness: float = 0.5  # x [0.5, 1.5], as the light intensity


LIMITS = Limits()


@dataclass(frozen=True)
class FamilyRange:
    """One shift family's pretraining randomisation, its limit and its held-out part."""

    family: str
    pretraining: str
    limit: str
    heldout: str
    heldout_views: tuple[str, ...]


def _pct(x: float) -> str:
    return f"{100 * x:g}%"


def _shipped_augment() -> Any:
    from rclip_policy.pretrain.presets import FULL_STAGE_CONFIGS  # noqa: PLC0415 (torch: only when asked)

    return FULL_STAGE_CONFIGS["clip"].augment


def shipped_scene_recipe() -> SceneRecipe:
    """The scene renders' appearance recipe of the shipped build (its recipe's surface recolouring included)."""
    from rclip_policy.pretrain.presets import RECIPE_TEXTURE  # noqa: PLC0415 (torch: only when asked)

    return SceneRecipe(texture=RECIPE_TEXTURE.get(BuildConfig.recipe, 0.0))


def family_ranges(recipe: SceneRecipe | None = None, camera_jitter: float = BuildConfig.camera_jitter,
                  augment: Any = None) -> dict[str, FamilyRange]:
    """The table for a build with ``recipe`` (the scene renders' appearance), ``camera_jitter`` (the build's
    option; it overrides the recipe's) and ``augment`` (the training views' :class:`rclip_policy.encoders.augment.AugmentConfig`; None:
    the shipped build's; ``recipe`` None: the shipped build's, :func:`shipped_scene_recipe`); the defaults describe the
    shipped build."""
    aug = augment if augment is not None else _shipped_augment()
    recipe = recipe if recipe is not None else shipped_scene_recipe()
    lo, hi = recipe.light_range
    cam = ("the fixed benchmark camera" if camera_jitter == 0 else
           f"jitter {camera_jitter:g}: look-at +-{5 * camera_jitter:g} cm, distance +-{10 * camera_jitter:g} cm, "
           f"azimuth and elevation +-{5 * camera_jitter:g} deg")
    share = "" if aug.p >= 1 else f" ({_pct(aug.p)} of them)"
    if aug.shift or aug.scale or aug.rotate_deg:
        cam += (f"; training views{share} moved in 2-D by up to {100 * aug.shift:.3g}% of the side, zoomed +-{_pct(aug.scale)}"
                f", rolled +-{aug.rotate_deg:g} deg")
    light = (f"diffuse intensity x U({lo:g}, {hi:g}), colour x U(0.85, 1.15) per channel; direction never")
    if aug.brightness or aug.contrast or aug.channel_gain:
        light += (f"; training views'{share} brightness x [{1 - aug.brightness:g}, {1 + aug.brightness:g}], contrast and "
                  f"saturation +-{_pct(max(aug.contrast, aug.saturation))}, colour casts +-{_pct(aug.channel_gain)}")
    lim = LIMITS
    rows = (
        FamilyRange("camera", cam, f"camera jitter <= {lim.camera_jitter:g} (angles +-{5 * lim.camera_jitter:g} deg); "
                                   f"2-D moves <= {_pct(lim.image_shift)} of the side, roll <= "
                                   f"{lim.image_rotate_deg:g} deg, zoom <= {_pct(lim.image_scale)}",
                    "moves of 5 cm and 5 degrees of pan and tilt (twice the limit's angles)", ("camera=0.05",)),
        FamilyRange("light", light, f"intensity x [{lim.light_range[0]:g}, {lim.light_range[1]:g}] (of the scene "
                                    "light or of the views' brightness), colour; never the direction",
                    "turned light directions (36 degrees) with intensity beyond the limit", ("light=0.6",)),
        FamilyRange("texture", f"the model's own materials and colours tinted +-{_pct(recipe.tint)}" + (
                        f"; the surfaces recoloured as the texture shift does at a magnitude U(0, {recipe.texture:g})"
                        " per render (that share of them given another of the model's textured materials, colours"
                        " blended that far towards random ones)" if recipe.texture else
                        "; never another material or a random colour"),
                    f"tints <= +-{_pct(lim.tint)}; surface recolouring (the texture shift's change) of magnitude <= "
                    f"{lim.texture:g}",
                    "recolouring beyond the limit: texture=0.5 (half the surfaces swapped, colours blended half way "
                    "to random ones)", ("texture=0.5",)),
        FamilyRange("distractor", "none (only the kitchen's own objects)", "none",
                    "every distractor shape (boxes, spheres, cylinders)", ("distractor=0.05",)),
        FamilyRange("kettle", "on the left or the right back burner", "the back burners",
                    "other positions on the stove top (changes the state: not in the invariance gate)", ()),
    )
    return {r.family: r for r in rows}


def heldout_views() -> tuple[str, ...]:
    """The held-out part's shift labels the invariance gate reports on, family by family."""
    return tuple(v for r in family_ranges().values() for v in r.heldout_views)


def check_recipe(recipe: SceneRecipe, camera_jitter: float, augments: tuple[Any, ...] = ()) -> None:
    """ValueError when a pretraining recipe (scene renders, camera jitter, the stages' view augmentations)
    randomises beyond :data:`LIMITS` (into a held-out part)."""
    bad = []
    for aug in augments:
        for field, limit in (("shift", LIMITS.image_shift), ("rotate_deg", LIMITS.image_rotate_deg),
                             ("scale", LIMITS.image_scale), ("brightness", LIMITS.brightness)):
            if getattr(aug, field) > limit:
                bad.append(f"view augmentation {field} {getattr(aug, field):g} > {limit:g}")
    if camera_jitter > LIMITS.camera_jitter:
        bad.append(f"camera jitter {camera_jitter:g} > {LIMITS.camera_jitter:g}")
    if recipe.light_range[0] < LIMITS.light_range[0] or recipe.light_range[1] > LIMITS.light_range[1]:
        bad.append(f"light range {recipe.light_range} beyond {LIMITS.light_range}")
    if recipe.tint > LIMITS.tint:
        bad.append(f"tint {recipe.tint:g} > {LIMITS.tint:g}")
    if recipe.texture > LIMITS.texture:
        bad.append(f"surface recolouring (texture) {recipe.texture:g} > {LIMITS.texture:g}")
    if bad:
        raise ValueError("the pretraining would randomise into the held-out shifts (pretrain.shift_ranges): "
                         + "; ".join(bad))


def check_build(cfg: BuildConfig) -> BuildConfig:
    """``cfg`` resolved, after :func:`check_recipe` on what it renders and augments (a ValueError naming what goes
    beyond :data:`LIMITS`: e.g. ``--camera-jitter 1``). The build calls it before rendering anything."""
    cfg = cfg.resolved()
    augments = tuple(c.augment for c in (cfg.stage_configs or {}).values() if hasattr(c, "augment"))
    check_recipe(SceneRecipe(camera_jitter=cfg.camera_jitter, texture=cfg.texture or 0.0), cfg.camera_jitter, augments)
    return cfg
