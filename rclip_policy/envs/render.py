"""Offscreen RGB and object-mask rendering of the kitchen with ``mujoco.Renderer``.

We render with our own ``mujoco.Renderer`` rather than the gym renderer path (the field notes saw black
frames after changing flags through the gym viewer). For speed on Mesa llvmpipe, shadows, reflections, the
skybox and multisampling are off: a 128x128 RGB frame of the default camera then costs ~40 ms instead of ~110 ms
with the model's 8x MSAA (and several times more with shadows).
"""

from __future__ import annotations

import atexit
import weakref
from dataclasses import dataclass

from rclip_policy import gl  # noqa: F401  - sets MUJOCO_GL before mujoco is imported

import mujoco
import numpy as np

from rclip_policy.envs.tasks import UnknownNameError

__all__ = ["FreeCamera", "VisualGeom", "CAMERAS", "camera_names", "resolve_camera", "SceneRenderer",
           "object_geom_ids"]


@dataclass(frozen=True)
class FreeCamera:
    """A free (look-at) camera: the point looked at, distance (m), azimuth and elevation (degrees)."""

    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float

    def jittered(self, rng: np.random.Generator, scale: float) -> "FreeCamera":
        """A nearby camera: lookat +- 5 cm, distance +- 10 cm, angles +- 5 deg, all times ``scale``."""
        la = np.asarray(self.lookat) + rng.uniform(-0.05, 0.05, 3) * scale
        return FreeCamera(
            tuple(float(v) for v in la),
            self.distance + float(rng.uniform(-0.1, 0.1)) * scale,
            self.azimuth + float(rng.uniform(-5, 5)) * scale,
            self.elevation + float(rng.uniform(-5, 5)) * scale,
        )


@dataclass(frozen=True)
class VisualGeom:
    """A visual-only geom added to the rendered scene (no physics): ``mjtGeom`` type, size, position, rgba."""

    type: int
    size: tuple[float, float, float]
    pos: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


# "default" frames all five task objects (microwave, both cabinets, knobs, light switch) from behind the robot.
# "overview" is the env's own default free camera. Named model cameras are selected by their name.
CAMERAS: dict[str, FreeCamera | str] = {
    "default": FreeCamera((-0.2, 0.7, 2.2), 2.5, 90.0, -35.0),
    "overview": FreeCamera((-0.2, 0.5, 2.0), 2.2, 70.0, -35.0),
    "left_cap": "left_cap",
    "right_cap": "right_cap",
}


def camera_names() -> list[str]:
    return list(CAMERAS)


def resolve_camera(camera: str | FreeCamera) -> FreeCamera | str:
    """A free camera, or the name of a camera defined in the model, for a name of :data:`CAMERAS` or a
    ``FreeCamera``; an unknown name is an error that lists the valid ones."""
    if not isinstance(camera, str):
        return camera
    if camera not in CAMERAS:
        raise UnknownNameError(f"unknown camera {camera!r}; valid cameras: {', '.join(CAMERAS)}")
    return CAMERAS[camera]


def object_geom_ids(model: mujoco.MjModel, root_bodies: tuple[str, ...]) -> np.ndarray:
    """Ids of all geoms whose body lies in the subtree of one of ``root_bodies``."""
    roots = set()
    for name in root_bodies:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise ValueError(f"body {name!r} is not in the model")
        roots.add(bid)
    ids = []
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        while b != 0 and b not in roots:
            b = int(model.body_parentid[b])
        if b in roots:
            ids.append(g)
    return np.asarray(ids, dtype=np.int32)


_LIVE: "weakref.WeakSet[SceneRenderer]" = weakref.WeakSet()


_EXIT_HOOK = False


def _close_all() -> None:
    # An EGL context freed by the garbage collector after mujoco's own atexit hook has terminated the EGL
    # display raises EGLError noise; free ours first. Registered after the first context exists, so that it
    # runs before mujoco's hook (atexit is last-in, first-out).
    for r in list(_LIVE):
        r.close()


class SceneRenderer:
    """Renders RGB frames and binary object masks of one MjModel/MjData pair from one camera."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, camera: str | FreeCamera = "default"):
        self.model = model
        self._renderer = None
        # Multisampling (8x in the kitchen model) more than doubles a frame's cost on llvmpipe for a barely
        # visible difference at 64-224 px; it is read when the GL context is made, so set it first.
        model.vis.quality.offsamples = 0
        try:
            self._renderer = mujoco.Renderer(model, height, width)
        except (mujoco.FatalError, RuntimeError, AttributeError) as err:
            raise gl.GLBackendError(
                f"cannot create a MuJoCo offscreen renderer with MUJOCO_GL={gl.backend()!r} ({err}). "
                "If mujoco was imported before rclip_policy, set MUJOCO_GL=egl in the environment.\n"
                + gl.INSTALL_HINT
            ) from err
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0  # only a strip of sky is in view
        self.set_camera(camera)
        # Visual-only geoms drawn after the model's (envs.shifts' distractors); set per episode by the env.
        self.decorations: list[VisualGeom] = []
        _LIVE.add(self)
        global _EXIT_HOOK
        if not _EXIT_HOOK:
            atexit.register(_close_all)
            _EXIT_HOOK = True

    def set_camera(self, camera: str | FreeCamera) -> None:
        camera = resolve_camera(camera)
        if isinstance(camera, str):  # a camera defined in the model
            self._camera: mujoco.MjvCamera | str = camera
            return
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = camera.lookat
        cam.distance, cam.azimuth, cam.elevation = camera.distance, camera.azimuth, camera.elevation
        self._camera = cam

    def _update_scene(self, data: mujoco.MjData) -> None:
        self._renderer.update_scene(data, self._camera)
        scene = self._renderer.scene
        for g in self.decorations:
            if scene.ngeom >= scene.maxgeom:
                raise RuntimeError(f"the renderer's scene is full ({scene.maxgeom} geoms); fewer decorations")
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, g.type, np.asarray(g.size, np.float64), np.asarray(g.pos, np.float64),
                                np.eye(3).ravel(), np.asarray(g.rgba, np.float32))
            # Its own segment id, of no model object (objtype unknown, objid -1): segmentation() maps it to -1,
            # so a decoration never counts as (and may hide) the task object.
            geom.segid = scene.ngeom
            scene.ngeom += 1

    def rgb(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W, 3) uint8 frame."""
        self._update_scene(data)
        return self._renderer.render().copy()

    def segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W) int32 geom id per pixel, -1 where no geom (background or non-geom objects)."""
        self._update_scene(data)
        return self._segment()

    def _segment(self) -> np.ndarray:
        """The segmentation pass of the scene as it was last updated."""
        self._renderer.enable_segmentation_rendering()
        try:
            seg = self._renderer.render()
        finally:
            self._renderer.disable_segmentation_rendering()
        ids = seg[..., 0].astype(np.int32)
        ids[seg[..., 1] != int(mujoco.mjtObj.mjOBJ_GEOM)] = -1
        return ids

    def mask(self, data: mujoco.MjData, geom_ids: np.ndarray) -> np.ndarray:
        """(H, W) uint8 {0, 1} mask of the given geoms."""
        return np.isin(self.segmentation(data), geom_ids).astype(np.uint8)

    def observe(self, data: mujoco.MjData, geom_ids: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """The RGB frame and, when ``geom_ids`` is given, the mask of those geoms, from ONE scene update (the
        same pixels as ``rgb`` then ``mask``: both passes draw the same scene; ``benchmarks/frame_digest.py``)."""
        self._update_scene(data)
        rgb = self._renderer.render().copy()
        if geom_ids is None:
            return rgb, None
        return rgb, np.isin(self._segment(), geom_ids).astype(np.uint8)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
