"""Randomised static kitchen renders for the CLIP and Alpha-CLIP stages.

Each sample sets every object's state at random (open/closed, on/off, kettle left/right), perturbs the robot's
arm, jitters the camera and randomises the appearance (light intensity and colour, material tints; with
``SceneRecipe.texture`` also the surfaces' materials and colours, keeping the unrecoloured twin), then renders
one RGB frame and one segmentation frame. The segmentation gives every object's mask at once, stored as a bit
field (bit k = ``OBJECTS[k]``). Captions are generated from the true states, with several phrasings
(``caption_scene``, ``caption_object``), so a sample can be re-captioned every epoch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from rclip_policy import gl  # noqa: F401

import mujoco
import numpy as np

from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.envs.render import CAMERAS, SceneRenderer, object_geom_ids
from rclip_policy.envs.scenes import DEFAULT_SCENE
from rclip_policy.pretrain.objects import OBJECTS

__all__ = ["SceneRecipe", "KitchenSceneSampler", "randomize_appearance", "appearance_originals", "undo_surfaces", "scene_shard_maker", "caption_scene", "caption_object", "state_caption"]


@dataclass(frozen=True)
class SceneRecipe:
    """How static scenes are randomised.

    Attributes:
        image_size: frame size in pixels.
        camera: base camera (jittered per sample).
        camera_jitter: jitter scale (1 = +-5 cm look-at, +-10 cm distance, +-5 deg angles).
        arm_noise: half-width (rad) of the uniform arm-joint perturbation around the reset posture.
        light_range: factor range of the light intensities.
        tint: half-width of the per-material RGB tint factor around 1.
        texture: largest surface-recolouring magnitude (``envs.shifts.recolour_surfaces``, the ``texture`` shift's
            change): each render draws ``m ~ U(0, texture)``, blends the kitchen's surfaces towards random colours by
            ``m`` and gives a share ``m`` of them another textured material of the model. 0 (builds v1-v4) = none,
            and the field is left out of the datasets' content keys; build v5: 0.3 (``texture=0.5`` stays held out).
            Scene renders then also keep ``rgb_plain``, the same view with the surfaces unchanged (the stages'
            distillation teacher sees it, so a material swap becomes a nuisance to ignore).
        canonical: no appearance randomisation or camera jitter (the held-out "canonical kitchen" renders).
        scene_version: the scene version drawn (``envs.scenes``; ``--scene``): the default ``v1`` is left out of
            the datasets' content keys, so the renders made before scene versions keep their folders.
    """

    image_size: int = 64
    camera: str = "default"
    camera_jitter: float = 1.0
    arm_noise: float = 0.6
    light_range: tuple[float, float] = (0.6, 1.3)
    tint: float = 0.15
    texture: float = 0.0
    canonical: bool = False
    scene_version: str = DEFAULT_SCENE


SurfaceUndo = tuple[np.ndarray, np.ndarray, np.ndarray]  # (geom ids, their matid, their rgba) before a recolouring


def appearance_originals(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """What :func:`randomize_appearance` resets to: lights, material and geom colours, geom materials; and the
    surfaces it may recolour (found once here, not at every render)."""
    from rclip_policy.envs.shifts import surface_geoms  # noqa: PLC0415

    return {"light": model.light_diffuse.copy(), "mat": model.mat_rgba.copy(), "geom": model.geom_rgba.copy(),
            "matid": model.geom_matid.copy(), "surfaces": surface_geoms(model)}


def randomize_appearance(model: mujoco.MjModel, originals: dict[str, np.ndarray], rng: np.random.Generator,
                         recipe: SceneRecipe) -> SurfaceUndo | None:
    """Reset lights and colours to ``originals``, then (unless canonical) scale/tint them at random and, when
    ``recipe.texture`` > 0, recolour the surfaces; returns what undoes the surface recolouring (None: none done).
    With ``texture`` 0 the random draws are those of the builds before it (their renders stay reproducible)."""
    model.light_diffuse[:] = originals["light"]
    model.mat_rgba[:] = originals["mat"]
    model.geom_rgba[:] = originals["geom"]
    if "matid" in originals:
        model.geom_matid[:] = originals["matid"]
    if recipe.canonical:
        return None
    colour = rng.uniform(0.85, 1.15, 3)
    model.light_diffuse[:] = np.clip(originals["light"] * rng.uniform(*recipe.light_range) * colour, 0, 1)
    t = recipe.tint
    model.mat_rgba[:, :3] = np.clip(originals["mat"][:, :3] * rng.uniform(1 - t, 1 + t, (model.nmat, 3)), 0, 1)
    # Only geoms that draw their own rgba: MuJoCo uses a geom's material colour only while the geom keeps the
    # default rgba (0.5, 0.5, 0.5, 1), so tinting those geoms would replace their material colour (e.g. turn the
    # black microwave grey) instead of tinting it; the material tint above covers them.
    own = ~((model.geom_matid >= 0) & np.all(np.isclose(originals["geom"], [0.5, 0.5, 0.5, 1.0]), axis=1))
    tint = rng.uniform(1 - t, 1 + t, (model.ngeom, 3))
    model.geom_rgba[own, :3] = np.clip(originals["geom"][own, :3] * tint[own], 0, 1)
    if recipe.texture <= 0:
        return None
    from rclip_policy.envs.shifts import recolour_surfaces, surface_geoms  # noqa: PLC0415

    geoms = originals["surfaces"] if "surfaces" in originals else surface_geoms(model)
    undo = (geoms, model.geom_matid[geoms].copy(), model.geom_rgba[geoms].copy())
    recolour_surfaces(model, geoms, float(rng.uniform(0, recipe.texture)), rng)
    return undo


def undo_surfaces(model: mujoco.MjModel, undo: SurfaceUndo) -> None:
    """Put the surfaces back as they were before :func:`randomize_appearance` recoloured them."""
    geoms, matid, rgba = undo
    model.geom_matid[geoms] = matid
    model.geom_rgba[geoms] = rgba


class KitchenSceneSampler:
    """Samples and renders randomised static scenes: ``sample(rng) -> (rgb, mask_bits, states)``."""

    def __init__(self, recipe: SceneRecipe = SceneRecipe()):
        self.recipe = recipe
        self.env = KitchenPixelEnv("open_microwave", image_size=16, render_observations=False,
                                   scene=recipe.scene_version)
        self.model, self.data = self.env.model, self.env.data
        self.renderer = SceneRenderer(self.model, recipe.image_size, recipe.image_size, recipe.camera)
        self.geoms = [object_geom_ids(self.model, o.bodies) for o in OBJECTS]
        self._originals = appearance_originals(self.model)
        self.plain: np.ndarray | None = None  # the last sample's frame with the surfaces unchanged (texture > 0)

    def _appearance(self, rng: np.random.Generator) -> SurfaceUndo | None:
        return randomize_appearance(self.model, self._originals, rng, self.recipe)

    def _set_states(self, rng: np.random.Generator, states: np.ndarray) -> None:
        q = self.data.qpos
        for obj, on in zip(OBJECTS, states):
            value = rng.uniform(*(obj.active if on else obj.inactive))
            q[obj.qpos[0]] = value
            for idx, factor in obj.coupled:
                q[idx] = factor * value

    def sample(self, rng: np.random.Generator, states: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One render: (H,W,3) uint8 frame, (H,W) uint8 object bit mask, (n_objects,) bool states."""
        self.env.reset(seed=int(rng.integers(2**31 - 1)))
        states = rng.random(len(OBJECTS)) < 0.5 if states is None else np.asarray(states, bool)
        self._set_states(rng, states)
        self.data.qpos[:7] += rng.uniform(-self.recipe.arm_noise, self.recipe.arm_noise, 7) * (not self.recipe.canonical)
        self.data.qpos[:7] = np.clip(self.data.qpos[:7], self.model.jnt_range[:7, 0], self.model.jnt_range[:7, 1])
        undo = self._appearance(rng)
        cam = CAMERAS[self.recipe.camera]
        if not self.recipe.canonical and not isinstance(cam, str):
            self.renderer.set_camera(cam.jittered(rng, self.recipe.camera_jitter))
        mujoco.mj_forward(self.model, self.data)
        rgb = self.renderer.rgb(self.data)
        seg = self.renderer.segmentation(self.data)
        self.plain = None
        if self.recipe.texture > 0:  # the same view with the surfaces as they were (every sample of such a recipe)
            if undo is not None:
                undo_surfaces(self.model, undo)
            self.plain = self.renderer.rgb(self.data) if undo is not None else rgb.copy()
        bits = np.zeros(seg.shape, np.uint8)
        for k, ids in enumerate(self.geoms):
            bits |= (np.isin(seg, ids).astype(np.uint8) << k)
        return rgb, bits, states

    def close(self) -> None:
        self.renderer.close()
        self.env.close()


def state_caption(obj_index: int, on: bool) -> str:
    """The canonical state sentence, e.g. "the microwave is open" (used by the zero-shot gate)."""
    obj = OBJECTS[obj_index]
    return f"the {obj.name} is {obj.states[0] if on else obj.states[1]}"


def _clause(obj_index: int, on: bool, rng: np.random.Generator) -> str:
    obj = OBJECTS[obj_index]
    word = obj.states[0] if on else obj.states[1]
    forms = [f"the {obj.name} is {word}", f"the {obj.name} {word}"]
    if word in ("open", "closed"):
        forms.append(f"an {word} {obj.name}" if word == "open" else f"a closed {obj.name}")
    return forms[int(rng.integers(len(forms)))]


def caption_scene(states: np.ndarray, rng: np.random.Generator, max_clauses: int = 3) -> str:
    """A whole-scene caption naming 1..max_clauses objects' true states, in random order and phrasing."""
    k = int(rng.integers(1, max_clauses + 1))
    picks = rng.permutation(len(states))[:k]
    clauses = [_clause(int(i), bool(states[i]), rng) for i in picks]
    body = clauses[0] if k == 1 else ", ".join(clauses[:-1]) + " and " + clauses[-1]
    prefix = ["", "a kitchen where ", "a photo of a kitchen: "][int(rng.integers(3))]
    return prefix + body


def caption_object(obj_index: int, on: bool, rng: np.random.Generator) -> str:
    """A region caption about one object (its name, and often its state)."""
    name = OBJECTS[obj_index].name
    forms = [f"the {name}", f"a photo of the {name}", _clause(obj_index, on, rng)]
    return forms[int(rng.integers(len(forms)))]


def scene_shard_maker(recipe: SceneRecipe, per_shard: int) -> Callable[[np.random.Generator, int], dict[str, np.ndarray]]:
    """A shard generator for ``cache.build_shards`` (one sampler, created lazily, reused across shards)."""
    sampler: list[KitchenSceneSampler] = []

    def make(rng: np.random.Generator, index: int) -> dict[str, np.ndarray]:
        if not sampler:
            sampler.append(KitchenSceneSampler(recipe))
        out, plain = [], []
        for _ in range(per_shard):
            out.append(sampler[0].sample(rng))
            plain.append(sampler[0].plain)
        shard = {"rgb": np.stack([o[0] for o in out]), "bits": np.stack([o[1] for o in out]),
                 "states": np.stack([o[2] for o in out])}
        if recipe.texture > 0:
            shard["rgb_plain"] = np.stack(plain)
        return shard

    return make
