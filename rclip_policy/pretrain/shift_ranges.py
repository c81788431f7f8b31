"""Per shift family: what the encoders' pretraining randomises, what any build may randomise, and the held-out part.

The evaluation-time shifts (:mod:`rclip_policy.envs.shifts`) and the pretraining's randomisation
(:func:`rclip_policy.pretrain.scenes.randomize_appearance`, ``SceneRecipe``, ``BuildConfig.camera_jitter``) meet
here. For each family:

* ``pretraining``: what the shipped build's pretraining renders randomise, written from the recipe's defaults so it
  stays true when they change;
* ``limit``: what any build's pretraining may randomise (:func:`check_recipe` refuses a recipe beyond it; the
  build does not call it yet, since ``--camera-jitter 1``, the session-2 setting kept for experiments, is beyond
  it: a build whose held-out figures are to count calls it);
* ``heldout``: the part of the family that no pretraining sees, and ``heldout_views``, the shift labels the
  invariance gate reports on as that part (:mod:`.invariance`).

So a build that randomises camera, light or materials to pass the gate's in-range views is still measured on a
part it has never seen. The held-out parts are beyond the limits in magnitude (camera), of another kind than the
pretraining's changes (light direction, other materials, random colours), or wholly absent from pretraining
(distractor shapes).
"""

from __future__ import annotations

from dataclasses import dataclass

from rclip_policy.pretrain.config import BuildConfig
from rclip_policy.pretrain.scenes import SceneRecipe

__all__ = ["FamilyRange", "LIMITS", "family_ranges", "heldout_views", "check_recipe"]


@dataclass(frozen=True)
class Limits:
    """What any build's pretraining renders may randomise (the held-out parts start beyond)."""

    camera_jitter: float = 0.5  # x (+-5 cm look-at, +-10 cm distance, +-5 deg): +-2.5 degrees at most
    light_range: tuple[float, float] = (0.5, 1.5)  # light intensity factor
    tint: float = 0.25  # per-channel tint of the model's own materials and colours, +-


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


def family_ranges(recipe: SceneRecipe = SceneRecipe(), camera_jitter: float = BuildConfig.camera_jitter
                  ) -> dict[str, FamilyRange]:
    """The table for a build with ``recipe`` (the scene renders' appearance) and ``camera_jitter`` (the build's
    option; it overrides the recipe's); the defaults describe the shipped build."""
    lo, hi = recipe.light_range
    cam = ("none (the fixed benchmark camera)" if camera_jitter == 0 else
           f"jitter {camera_jitter:g}: look-at +-{5 * camera_jitter:g} cm, distance +-{10 * camera_jitter:g} cm, "
           f"azimuth and elevation +-{5 * camera_jitter:g} deg")
    lim = LIMITS
    rows = (
        FamilyRange("camera", cam, f"camera jitter <= {lim.camera_jitter:g} (angles +-{5 * lim.camera_jitter:g} deg)",
                    "moves of 5 cm and 5 degrees of pan and tilt (twice the limit's angles)", ("camera=0.05",)),
        FamilyRange("light", f"diffuse intensity x U({lo:g}, {hi:g}), colour x U(0.85, 1.15) per channel; "
                             "direction never", f"intensity x [{lim.light_range[0]:g}, {lim.light_range[1]:g}], "
                                                "colour; never the direction",
                    "turned light directions (36 degrees) with intensity beyond the limit", ("light=0.6",)),
        FamilyRange("texture", f"the model's own materials and colours tinted +-{_pct(recipe.tint)}",
                    f"tints of the model's own materials and colours <= +-{_pct(lim.tint)}; never another material "
                    "or a random colour",
                    "other textured materials on the surfaces and blends towards random colours (texture=0.5: "
                    "half the surfaces swapped; texture=0.15 already swaps 15%)", ("texture=0.5",)),
        FamilyRange("distractor", "none (only the kitchen's own objects)", "none",
                    "every distractor shape (boxes, spheres, cylinders)", ("distractor=0.05",)),
        FamilyRange("kettle", "on the left or the right back burner", "the back burners",
                    "other positions on the stove top (changes the state: not in the invariance gate)", ()),
    )
    return {r.family: r for r in rows}


def heldout_views() -> tuple[str, ...]:
    """The held-out part's shift labels the invariance gate reports on, family by family."""
    return tuple(v for r in family_ranges().values() for v in r.heldout_views)


def check_recipe(recipe: SceneRecipe, camera_jitter: float) -> None:
    """ValueError when a pretraining recipe randomises beyond :data:`LIMITS` (into a held-out part)."""
    bad = []
    if camera_jitter > LIMITS.camera_jitter:
        bad.append(f"camera jitter {camera_jitter:g} > {LIMITS.camera_jitter:g}")
    if recipe.light_range[0] < LIMITS.light_range[0] or recipe.light_range[1] > LIMITS.light_range[1]:
        bad.append(f"light range {recipe.light_range} beyond {LIMITS.light_range}")
    if recipe.tint > LIMITS.tint:
        bad.append(f"tint {recipe.tint:g} > {LIMITS.tint:g}")
    if bad:
        raise ValueError("the pretraining would randomise into the held-out shifts (pretrain.shift_ranges): "
                         + "; ".join(bad))
