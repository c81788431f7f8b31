"""Visual distribution shifts at evaluation time: named, seeded, composable changes of the kitchen at reset.

Policies are trained on the canonical kitchen; a ``ShiftSet`` (``KitchenPixelEnv(shift=...)``) re-tests them
under a changed camera, lighting, surface colours/textures, distractor objects or a displaced kettle (after
KitchenShift, Xing et al. 2021). Text form: ``"camera=0.05,light=0.5"`` (``ShiftSet.parse``; a bare name takes
the shift's default magnitude); ``rclip-bench shifts`` lists them.

Each shift is a frozen dataclass with one ``magnitude`` (0 = no change) and an ``apply(scene, rng)`` that edits a
``ShiftScene`` (the model's visual fields, the reset qpos, the camera, the renderer's extra visual geoms).

Determinism and pairing: a shift draws from its own generator, ``np.random.default_rng([seed, key])`` with the
reset seed and the shift's fixed ``key``, never from the env's ``np_random``; so a shifted episode starts from
the same arm / mount reset as the canonical episode of the same seed (the paired comparison of
``eval.shift_tables``), the same seed and shift give the same frames, and a shift draws the same values alone
or composed with others. The env restores the model's visual fields at every reset (``VisualSnapshot``), so a
shift never leaks into the next episode.

Inside or outside the encoders' pretraining randomisation (``pretrain.scenes.randomize_appearance``: light
diffuse x U(0.6, 1.3) x colour U(0.85, 1.15) per channel, material and own-colour tints +-15%; camera jitter 0 in
the shipped build; the kettle on the left or right back burner):

* ``camera``: OUTSIDE (the shipped encoders saw the benchmark camera only; ``BuildConfig.camera_jitter = 0``).
* ``light``: intensity and colour INSIDE for magnitude <= ~0.3, direction OUTSIDE (never changed in pretraining).
* ``texture``: the colour blend OUTSIDE beyond magnitude ~0.15; the swap to other textured materials (a share of
  the surfaces equal to the magnitude) OUTSIDE at any magnitude. (Build v5, not the default yet, recolours the
  training surfaces by this shift's own change up to magnitude 0.3: for it ``texture`` <= 0.3 is INSIDE.)

The held-out part of each family, which no build's pretraining may randomise, is in ``pretrain.shift_ranges``.
* ``distractor``: OUTSIDE (pretraining scenes hold only the kitchen's own objects).
* ``kettle``: partly INSIDE (pretraining moved it between the back burners, x in [-0.29, -0.25] or [0.15, 0.19]).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from rclip_policy.common.errors import UnknownNameError

if TYPE_CHECKING:  # MuJoCo and the renderer are imported where a shift is applied, so that the shift specs and
    import mujoco  # their parser (run settings, the CLI's checks) load without MuJoCo
    from rclip_policy.envs.render import FreeCamera, VisualGeom

__all__ = ["Shift", "CameraShift", "LightShift", "TextureShift", "DistractorShift", "KettleShift", "SHIFTS",
           "ShiftSet", "ShiftScene", "VisualSnapshot", "shift_names", "describe_shifts", "as_shift_set",
           "parse_shift_sets", "format_shift_sets", "move_camera", "surface_geoms",
           "KETTLE_QPOS", "TEXTURE_BODIES", "recolour_surfaces"]

KETTLE_QPOS = 23  # the kettle's free joint: qpos[23:26] position, [26:30] orientation


@dataclass
class ShiftScene:
    """What a shift may change at reset.

    Attributes:
        model: the MjModel (only visual fields: lights, geom colours / materials).
        qpos: the reset qpos, edited in place before the state is set (the kettle shift).
        camera: the benchmark camera (a ``FreeCamera``; None when the env renders from a camera of the model).
        decorations: visual-only geoms the renderer adds to its scene (no physics).
    """

    model: mujoco.MjModel
    qpos: np.ndarray
    camera: FreeCamera | None
    decorations: list[VisualGeom] = field(default_factory=list)


@dataclass(frozen=True)
class Shift:
    """One shift: a name, a stable RNG key, a default and maximum magnitude; subclasses implement ``apply``."""

    magnitude: float = 0.0
    name: ClassVar[str] = ""
    key: ClassVar[int] = 0  # fixed forever: the shift's draws depend on it
    unit: ClassVar[str] = ""
    default: ClassVar[float] = 0.0
    maximum: ClassVar[float | None] = None
    pretraining: ClassVar[str] = ""

    def __post_init__(self) -> None:
        m = self.magnitude
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m) or m < 0:
            raise ValueError(f"shift {self.name!r}: magnitude must be a finite number >= 0 ({self.unit}), got {m!r}; "
                             + describe_shifts())
        if self.maximum is not None and m > self.maximum:
            raise ValueError(f"shift {self.name!r}: magnitude must be <= {self.maximum:g} ({self.unit}), got {m!r}")
        object.__setattr__(self, "magnitude", float(m))

    def apply(self, scene: ShiftScene, rng: np.random.Generator) -> None:
        raise NotImplementedError

    @property
    def label(self) -> str:
        return f"{self.name}={_num(self.magnitude)}"


def _num(x: float) -> str:
    """A magnitude as plain decimal text (no exponent, so no '-' in file names): 0.05, 1, 0.00001."""
    return np.format_float_positional(float(x), trim="-")


def _unit(rng: np.random.Generator, n: int = 3) -> np.ndarray:
    v = rng.normal(size=n)
    return v / max(float(np.linalg.norm(v)), 1e-12)


@dataclass(frozen=True)
class CameraShift(Shift):
    """The benchmark camera moved by ``magnitude`` metres in a random direction and turned (pan and tilt about its
    own centre) by ``magnitude * 100`` degrees each, random signs: ``camera=0.05`` is 5 cm and 5 degrees.
    Segmentation renders from the same moved camera, so masks stay exact. Outside the pretraining randomisation."""

    name: ClassVar[str] = "camera"
    key: ClassVar[int] = 1
    unit: ClassVar[str] = "metres; x100 degrees of pan and tilt"
    default: ClassVar[float] = 0.05
    magnitude: float = default  # the one default: a bare name (`texture`) takes it
    maximum: ClassVar[float | None] = 0.5
    pretraining: ClassVar[str] = "outside (the shipped encoders were pretrained with the fixed benchmark camera)"
    DEG_PER_M: ClassVar[float] = 100.0

    def apply(self, scene: ShiftScene, rng: np.random.Generator) -> None:
        if scene.camera is None:
            raise ValueError("the camera shift moves a free camera (envs.render.CAMERAS 'default' / 'overview'); "
                             "this env renders from a camera of the model")
        scene.camera = move_camera(scene.camera, _unit(rng) * self.magnitude,
                                   rng.choice([-1.0, 1.0], 2) * self.magnitude * self.DEG_PER_M)


def move_camera(cam: FreeCamera, translation: np.ndarray, turn_deg: np.ndarray) -> FreeCamera:
    """``cam`` with its eye translated by ``translation`` (m) and its view direction turned by ``turn_deg`` =
    (azimuth, elevation) degrees about the eye (a pan/tilt, not an orbit around the look-at point)."""
    def forward(az: float, el: float) -> np.ndarray:  # MuJoCo's free camera: eye = lookat - distance * forward
        a, e = np.radians(az), np.radians(el)
        return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])

    eye = np.asarray(cam.lookat) - cam.distance * forward(cam.azimuth, cam.elevation) + translation
    az, el = cam.azimuth + float(turn_deg[0]), float(np.clip(cam.elevation + turn_deg[1], -89.0, 89.0))
    lookat = eye + cam.distance * forward(az, el)
    from rclip_policy.envs.render import FreeCamera  # noqa: PLC0415 - MuJoCo only where a shift is applied

    return FreeCamera(tuple(float(v) for v in lookat), cam.distance, az, el)


@dataclass(frozen=True)
class LightShift(Shift):
    """The model's lights: diffuse and specular scaled by one factor in 1 +- ``magnitude``, tinted per channel by
    1 +- ``magnitude / 2``, and each light's direction turned by ``magnitude * 60`` degrees about a random axis.
    Intensity and colour fall inside the pretraining randomisation for magnitude <= ~0.3; the direction never
    changed there. Leaves the segmentation unchanged."""

    name: ClassVar[str] = "light"
    key: ClassVar[int] = 2
    unit: ClassVar[str] = "relative intensity; x0.5 colour, x60 degrees of direction"
    default: ClassVar[float] = 0.5
    magnitude: float = default  # the one default: a bare name (`texture`) takes it
    maximum: ClassVar[float | None] = 1.0
    pretraining: ClassVar[str] = ("intensity and colour inside for magnitude <= ~0.3 (pretraining: x0.6-1.3, "
                                  "colour +-15%); direction outside")

    def apply(self, scene: ShiftScene, rng: np.random.Generator) -> None:
        m, model = self.magnitude, scene.model
        gain = max(0.0, 1.0 + m * float(rng.uniform(-1, 1))) * (1.0 + m / 2 * rng.uniform(-1, 1, 3))
        model.light_diffuse[:] = np.clip(model.light_diffuse * gain, 0, 1)
        model.light_specular[:] = np.clip(model.light_specular * gain, 0, 1)
        for i in range(model.nlight):
            model.light_dir[i] = _turn(model.light_dir[i], _unit(rng), np.radians(60.0 * m))


def _turn(v: np.ndarray, towards: np.ndarray, angle: float) -> np.ndarray:
    """``v`` rotated by ``angle`` about the axis perpendicular to it and to ``towards`` (Rodrigues)."""
    axis = np.cross(v, towards)
    axis = axis / max(float(np.linalg.norm(axis)), 1e-12)
    return v * np.cos(angle) + np.cross(axis, v) * np.sin(angle) + axis * np.dot(axis, v) * (1 - np.cos(angle))


# The kitchen's surfaces: the direct geoms of these bodies (counters and their cabinets, the back and side walls,
# the stove's body and hood, the hinge cabinet's frame) and the floor. Task objects (microwave, the hinge doors,
# the slide cabinet, the knobs, the light switch) and the kettle are other bodies, so they keep their looks.
TEXTURE_BODIES = ("counters", "wallroot", "wall2", "ovenroot", "hoodroot", "hingecab")
TEXTURE_GEOMS = ("floor",)


def surface_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the visible (group < 3) geoms ``TextureShift`` recolours (see ``TEXTURE_BODIES``)."""
    from rclip_policy import gl  # noqa: F401, PLC0415 - sets MUJOCO_GL before mujoco is imported

    import mujoco  # noqa: PLC0415
    bodies = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in TEXTURE_BODIES}
    named = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in TEXTURE_GEOMS}
    ids = [g for g in range(model.ngeom)
           if (int(model.geom_bodyid[g]) in bodies or g in named) and model.geom_group[g] < 3]
    return np.asarray(ids, np.int32)


@dataclass(frozen=True)
class TextureShift(Shift):
    """The kitchen's surfaces (counters and cabinets, walls, stove body, floor; ``TEXTURE_BODIES``; not the task
    objects) recoloured: each surface's colour is blended towards a random colour by ``magnitude`` (0..1), and with
    probability ``magnitude`` a surface also gets another textured material of the model (wood, metal, marble).
    Outside the pretraining randomisation beyond ~0.15 (there: +-15% material tints). Physics untouched."""

    name: ClassVar[str] = "texture"
    key: ClassVar[int] = 3
    unit: ClassVar[str] = "colour blend 0..1 and texture-swap probability"
    default: ClassVar[float] = 0.5
    magnitude: float = default  # the one default: a bare name (`texture`) takes it
    maximum: ClassVar[float | None] = 1.0
    pretraining: ClassVar[str] = ("colour blend inside up to ~0.15 (pretraining: +-15% tints of the same materials); "
                                  "the material swaps (a share = magnitude of the surfaces) outside at any magnitude")

    def apply(self, scene: ShiftScene, rng: np.random.Generator) -> None:
        recolour_surfaces(scene.model, surface_geoms(scene.model), self.magnitude, rng)


def recolour_surfaces(model: mujoco.MjModel, geoms: np.ndarray, m: float, rng: np.random.Generator) -> None:
    """``TextureShift``'s change at magnitude ``m`` on the surfaces ``geoms``: each one's colour blended towards a
    random colour by ``m``, and with probability ``m`` another textured material of the model. Also what a build's
    pretraining renders draw (``SceneRecipe.texture``), so the two stay one definition."""
    textured = np.flatnonzero((model.mat_texid >= 0).any(axis=1)) if model.mat_texid.ndim == 2 \
        else np.flatnonzero(model.mat_texid >= 0)
    colours, swap = rng.uniform(0, 1, (len(geoms), 3)), rng.random(len(geoms)) < m
    new_mat = rng.choice(textured, len(geoms)) if len(textured) else None
    for k, g in enumerate(geoms):
        mat = int(model.geom_matid[g])
        if swap[k] and new_mat is not None:
            model.geom_matid[g] = mat = int(new_mat[k])
        # A geom with the default rgba shows its material's colour; any other rgba replaces it (the texture
        # stays), so the blend starts from the colour seen.
        base = model.mat_rgba[mat, :3] if mat >= 0 and _default_rgba(model.geom_rgba[g]) else model.geom_rgba[g, :3]
        model.geom_rgba[g, :3] = (1 - m) * base + m * colours[k]
        model.geom_rgba[g, 3] = 1.0


def _default_rgba(rgba: np.ndarray) -> bool:
    return bool(np.allclose(rgba, [0.5, 0.5, 0.5, 1.0]))


# Counter tops in view of the default camera (x range, y range, surface height), in world coordinates: the
# marble counter in front of the microwave and the back half of the stove top (the arm hides the front half).
DISTRACTOR_AREAS = (((-1.25, -0.60), (0.05, 0.40), 1.60), ((-0.45, 0.45), (0.45, 0.80), 1.565))
_SHAPES = ("mjGEOM_BOX", "mjGEOM_SPHERE", "mjGEOM_CYLINDER")  # mujoco.mjtGeom members


@dataclass(frozen=True)
class DistractorShift(Shift):
    """``COUNT`` simple shapes (boxes, spheres, cylinders in random saturated colours) of half-size ``magnitude``
    metres on the counter and the stove top. Visual only: added to the renderer's scene after ``update_scene``
    (``envs.render.VisualGeom``), so physics and the state are untouched; in the segmentation pass they are not
    model geoms (-1), so they never count as the task object (where they hide it, its mask shrinks). Outside the
    pretraining randomisation."""

    name: ClassVar[str] = "distractor"
    key: ClassVar[int] = 4
    unit: ClassVar[str] = "metres (half-size of each shape)"
    default: ClassVar[float] = 0.05
    magnitude: float = default  # the one default: a bare name (`texture`) takes it
    maximum: ClassVar[float | None] = 0.2
    pretraining: ClassVar[str] = "outside (pretraining scenes hold only the kitchen's own objects)"
    COUNT: ClassVar[int] = 3

    def apply(self, scene: ShiftScene, rng: np.random.Generator) -> None:
        from rclip_policy.envs.render import VisualGeom  # noqa: PLC0415 - sets the GL backend before mujoco

        import mujoco  # noqa: PLC0415

        s = self.magnitude
        for _ in range(self.COUNT):
            (x0, x1), (y0, y1), z = DISTRACTOR_AREAS[int(rng.integers(len(DISTRACTOR_AREAS)))]
            kind = getattr(mujoco.mjtGeom, _SHAPES[int(rng.integers(len(_SHAPES)))])
            rgba = np.append(_saturated(rng), 1.0)
            pos = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), z + s)
            if s > 0:  # box: half-sizes; sphere: radius; cylinder: radius, half-height
                scene.decorations.append(VisualGeom(int(kind), (s, s, s), pos, tuple(float(c) for c in rgba)))


def _saturated(rng: np.random.Generator) -> np.ndarray:
    """A random bright colour: one channel high, one low, one anywhere."""
    c = np.array([0.9, 0.1, float(rng.uniform(0.1, 0.9))])
    return c[rng.permutation(3)]


# The stove top (m) the kettle stays on: x and y ranges of its centre.
KETTLE_AREA = ((-0.38, 0.38), (0.27, 1.20))


@dataclass(frozen=True)
class KettleShift(Shift):
    """The kettle displaced on the stove top by ``magnitude`` metres in a random direction (its free joint's x/y,
    clipped to stay on the stove, ``KETTLE_AREA``). This one changes the simulator state, by design. Partly inside
    the pretraining randomisation (there the kettle stood on the left or the right back burner)."""

    name: ClassVar[str] = "kettle"
    key: ClassVar[int] = 5
    unit: ClassVar[str] = "metres"
    default: ClassVar[float] = 0.1
    magnitude: float = default  # the one default: a bare name (`texture`) takes it
    maximum: ClassVar[float | None] = 0.8
    pretraining: ClassVar[str] = "partly inside (pretraining: the kettle on the left or right back burner)"

    def apply(self, scene: ShiftScene, rng: np.random.Generator) -> None:
        a = float(rng.uniform(0, 2 * np.pi))
        xy = scene.qpos[KETTLE_QPOS:KETTLE_QPOS + 2] + self.magnitude * np.array([np.cos(a), np.sin(a)])
        scene.qpos[KETTLE_QPOS:KETTLE_QPOS + 2] = np.clip(xy, [KETTLE_AREA[0][0], KETTLE_AREA[1][0]],
                                                          [KETTLE_AREA[0][1], KETTLE_AREA[1][1]])


SHIFTS: dict[str, type[Shift]] = {c.name: c for c in (CameraShift, LightShift, TextureShift, DistractorShift,
                                                      KettleShift)}


def shift_names() -> list[str]:
    return list(SHIFTS)


def describe_shifts() -> str:
    """'valid shifts: camera=<metres ...> (default 0.05, max 0.5), ...' (for error messages)."""
    parts = [f"{n}=<{c.unit}> (default {_num(c.default)}" + (f", max {_num(c.maximum)})" if c.maximum is not None
                                                               else ")") for n, c in SHIFTS.items()]
    return "valid shifts: " + "; ".join(parts) + "; e.g. 'camera=0.05,light=0.5'"


_ITEM = re.compile(r"^\s*([A-Za-z_]+)\s*(?:=\s*(\S+?))?\s*$")


@dataclass(frozen=True)
class ShiftSet:
    """Several shifts applied together, in registry order (at most one of each).

    ``label``: the canonical text (``camera=0.05,light=0.5``; parses back to an equal set); ``slug``: the same
    for file names (``camera0.05+light0.5``)."""

    shifts: tuple[Shift, ...] = ()

    def __post_init__(self) -> None:
        names = [s.name for s in self.shifts]
        if len(set(names)) != len(names):
            raise ValueError(f"each shift at most once, got {', '.join(names)}")
        order = list(SHIFTS)
        object.__setattr__(self, "shifts", tuple(sorted(self.shifts, key=lambda s: order.index(s.name))))

    @classmethod
    def parse(cls, text: str) -> "ShiftSet":
        """``"camera=0.05,light=0.5"`` (or ``"camera"`` for its default); ``UnknownNameError`` / ``ValueError``
        listing the valid shifts and their parameters."""
        out = []
        for item in str(text).split(","):
            if not item.strip():
                continue
            m = _ITEM.match(item)
            if m is None:
                raise ValueError(f"cannot read shift {item.strip()!r} of {text!r}; write name=magnitude. "
                                 + describe_shifts())
            name, value = m.group(1), m.group(2)
            if name not in SHIFTS:
                raise UnknownNameError(f"unknown shift {name!r}; " + describe_shifts())
            try:
                magnitude = SHIFTS[name].default if value is None else float(value)
            except ValueError:
                raise ValueError(f"shift {name!r}: magnitude {value!r} is not a number; " + describe_shifts()) from None
            out.append(SHIFTS[name](magnitude))
        if not out:
            raise ValueError(f"no shift in {text!r}; " + describe_shifts())
        return cls(tuple(out))

    @property
    def label(self) -> str:
        return ",".join(s.label for s in self.shifts)

    @property
    def slug(self) -> str:
        return "+".join(f"{s.name}{_num(s.magnitude)}" for s in self.shifts)

    def __str__(self) -> str:
        return self.label

    def apply(self, scene: ShiftScene, seed: int) -> None:
        """Apply every shift, each with its own generator ``default_rng([seed, key])``."""
        for s in self.shifts:
            s.apply(scene, np.random.default_rng([int(seed) & 0xFFFFFFFF, s.key]))


def parse_shift_sets(text: str) -> tuple[str, ...]:
    """``"camera=0.05;light=0.5,texture=0.5"`` -> the canonical labels of its ';'-separated shift sets (errors as
    ``ShiftSet.parse``); an empty text -> ()."""
    return tuple(ShiftSet.parse(part).label for part in str(text).split(";") if part.strip())


def format_shift_sets(labels: tuple[str, ...]) -> str:
    """The inverse of ``parse_shift_sets``."""
    return ";".join(labels)


def as_shift_set(shift: ShiftSet | Shift | str | None) -> ShiftSet | None:
    """None (or an empty text) -> None; text -> ``ShiftSet.parse``; one ``Shift`` -> a set of it."""
    if shift is None or isinstance(shift, ShiftSet):
        return shift if shift is not None and shift.shifts else None
    if isinstance(shift, Shift):
        return ShiftSet((shift,))
    if isinstance(shift, str):
        return ShiftSet.parse(shift) if shift.strip() else None
    raise TypeError(f"shift must be a ShiftSet, a Shift, a text like 'camera=0.05' or None, got {type(shift).__name__}")


class VisualSnapshot:
    """The model's visual fields a shift may change, saved once and restored at every reset."""

    FIELDS = ("light_diffuse", "light_specular", "light_dir", "light_pos", "geom_rgba", "geom_matid", "mat_rgba",
              "mat_texid")

    def __init__(self, model: mujoco.MjModel) -> None:
        self._saved = {f: getattr(model, f).copy() for f in self.FIELDS}

    def restore(self, model: mujoco.MjModel) -> None:
        for f, v in self._saved.items():
            getattr(model, f)[:] = v
