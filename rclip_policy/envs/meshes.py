"""The kitchen's MuJoCo model for a scene version (``envs.scenes``): lighter arm meshes, physics untouched.

The Panda's links each have a visual mesh (``link*_viz``, ``hand_viz``: no contacts, no mass) beside a separate
coarse collision mesh (gymnasium-robotics' ``franka_assets/assets.xml``). The 9 visual meshes hold 133,676 of the
scene's ~141,600 faces (95%), and llvmpipe's frame cost is in those vertices (docs/rendering.md). A scene with an
``arm_fraction`` replaces ONLY those 9 meshes with quadric decimations (``fast-simplification``, the
Fast-Quadric-Mesh-Simplification library) through ``mujoco.MjSpec`` and compiles the same XML otherwise; the
model's masses, inertias, collision geoms and statistics are then those of the shipped model, so the physics is
the same bit for bit.

Decimations are made once per source mesh and fraction and cached on disk (``mesh_cache_dir``: the folder in
``$RCLIP_MESH_CACHE``, else ``$XDG_CACHE_HOME/rclip-bench/meshes``, else ``~/.cache/rclip-bench/meshes``), keyed
by the source mesh file's SHA-256 and the fraction; a compiled model is kept per process and each env gets its
own copy. The result is checked against the scene's ``mesh_digest``.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import importlib.util
import io
import os
import zipfile
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from rclip_policy import gl  # noqa: F401  - sets MUJOCO_GL before mujoco is imported

import mujoco
import numpy as np

from rclip_policy.common.io import atomic_write_bytes
from rclip_policy.envs.scenes import DECIMATION_HINT, SceneVersion, get_scene

__all__ = ["ARM_VISUAL_MESHES", "SceneBuildError", "kitchen_xml", "mesh_cache_dir", "scene_model", "install_model",
           "arm_mesh_digest"]

# The Panda's visual link meshes (gymnasium-robotics' franka_assets/assets.xml); finger_viz is the 32-face
# collision finger and stays.
ARM_VISUAL_MESHES = tuple(f"link{i}_viz" for i in range(8)) + ("hand_viz",)


class SceneBuildError(RuntimeError):
    """A scene version's model cannot be built as registered (missing library, other decimated faces)."""


def kitchen_xml() -> Path:
    """gymnasium-robotics' kitchen model (the XML ``KitchenEnv`` loads); found without importing the package, whose
    first import prints a notice (``kitchen._import_kitchen_env``)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise SceneBuildError("gymnasium-robotics is not installed: pip install -e . (pyproject.toml pins it)")
    root = Path(spec.origin).parent / "envs" / "assets" / "kitchen_franka"
    return root / "kitchen_assets" / "kitchen_env_model.xml"


def mesh_cache_dir() -> Path:
    """Where decimated meshes are cached (see the module docstring)."""
    if os.environ.get("RCLIP_MESH_CACHE"):
        return Path(os.environ["RCLIP_MESH_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "rclip-bench" / "meshes"


def _source_mesh(model: mujoco.MjModel, mesh_id: int) -> tuple[np.ndarray, np.ndarray]:
    """A compiled mesh's vertices in its file's frame (float32, MuJoCo's de-duplicated STL vertices) and faces.
    MuJoCo moves a mesh into its inertial frame (``mesh_pos`` / ``mesh_quat``) and the geom's frame with it; the
    decimation goes back into the spec in the file's frame, where the geom's own pos / quat place it."""
    a, n = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.mesh_quat[mesh_id])
    vert = model.mesh_vert[a:a + n].astype(np.float64) @ rot.reshape(3, 3).T + model.mesh_pos[mesh_id]
    fa, fn = model.mesh_faceadr[mesh_id], model.mesh_facenum[mesh_id]
    return vert.astype(np.float32), model.mesh_face[fa:fa + fn].astype(np.int32)


def _decimate(vert: np.ndarray, face: np.ndarray, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    try:
        import fast_simplification  # noqa: PLC0415 - only non-default scenes need it
    except ImportError as err:
        raise SceneBuildError(f"a scene with lighter arm meshes needs fast-simplification: {DECIMATION_HINT}") \
            from err
    v, f = fast_simplification.simplify(vert, face, target_reduction=1.0 - fraction)
    return np.ascontiguousarray(v, np.float32), np.ascontiguousarray(f, np.int32)


def _cached_decimation(source: Path, vert: np.ndarray, face: np.ndarray, fraction: float) -> tuple[np.ndarray,
                                                                                                  np.ndarray]:
    """The decimation of one source mesh, from the cache or made (and cached: written atomically, so workers that
    make the same one at once each write a whole file)."""
    key = hashlib.sha256(source.read_bytes()).hexdigest()[:16]
    path = mesh_cache_dir() / f"{source.stem}-{key}-f{fraction:g}.npz"
    if path.is_file():
        try:
            with np.load(path) as z:
                return z["vert"], z["face"]
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):  # a damaged entry is made again
            pass
    v, f = _decimate(vert, face, fraction)
    buf = io.BytesIO()
    np.savez(buf, vert=v, face=f)
    atomic_write_bytes(path, buf.getvalue())
    return v, f


def arm_mesh_digest(meshes: list[tuple[np.ndarray, np.ndarray]]) -> str:
    """SHA-256 over the (vertices float32, faces int32) of the arm meshes, in ``ARM_VISUAL_MESHES`` order."""
    h = hashlib.sha256()
    for v, f in meshes:
        h.update(np.ascontiguousarray(v, np.float32).tobytes())
        h.update(np.ascontiguousarray(f, np.int32).tobytes())
    return h.hexdigest()


def _light_arm_spec(fraction: float) -> tuple[mujoco.MjSpec, str]:
    """The kitchen's spec with the arm's visual meshes decimated to ``fraction``, and their digest."""
    xml = kitchen_xml()
    stock = mujoco.MjModel.from_xml_path(str(xml))
    spec = mujoco.MjSpec.from_file(str(xml))
    meshes = []
    for name in ARM_VISUAL_MESHES:
        mesh = spec.mesh(name)
        source = Path(spec.modelfiledir) / spec.meshdir / mesh.file
        vert, face = _source_mesh(stock, mujoco.mj_name2id(stock, mujoco.mjtObj.mjOBJ_MESH, name))
        v, f = _cached_decimation(source, vert, face, fraction)
        mesh.file = ""  # the vertices and faces below replace the file
        mesh.uservert = v.ravel().tolist()
        mesh.userface = f.ravel().tolist()
        meshes.append((v, f))
    return spec, arm_mesh_digest(meshes)


def _version(package: str) -> str:
    try:
        return version(package)
    except PackageNotFoundError:
        return "not installed"


@functools.lru_cache(maxsize=None)
def _compiled(name: str) -> mujoco.MjModel:
    scene = get_scene(name)
    if scene.arm_fraction is None:
        spec, digest = mujoco.MjSpec.from_file(str(kitchen_xml())), None
    else:
        spec, digest = _light_arm_spec(float(scene.arm_fraction))
    if scene.mesh_digest is not None and digest != scene.mesh_digest:
        raise SceneBuildError(
            f"scene {name!r}: the decimated arm meshes differ from the registered ones (digest {digest[:16]}, "
            f"expected {scene.mesh_digest[:16]}; fast-simplification {_version('fast-simplification')}, mujoco "
            f"{mujoco.__version__}): this machine would render other pixels under the same scene name. Delete "
            f"{mesh_cache_dir()} and retry; if it persists, install the pinned versions (pyproject.toml).")
    model = spec.compile()
    if scene.primitives is not None:
        # Only mjr_makeContext reads these (the tessellation of the built-in shapes it uploads): no physics.
        model.vis.quality.numslices, model.vis.quality.numstacks = scene.primitives
    return model


def scene_model(scene: str | SceneVersion) -> mujoco.MjModel | None:
    """A fresh copy of the kitchen model of ``scene`` (its own arrays: envs edit their model), or None for a
    scene that draws the shipped model (the env keeps the one gymnasium-robotics loaded)."""
    scene = get_scene(scene)
    if scene.is_stock:
        return None
    return copy.copy(_compiled(scene.name))


def install_model(kitchen: Any, model: mujoco.MjModel) -> None:
    """Put ``model`` (the same physics as the loaded one) into gymnasium-robotics' ``KitchenEnv`` in place of the
    model it loaded, with fresh data, before any reset: every object that holds the model or its data."""
    robot = kitchen.robot_env
    old = robot.model.vis.global_
    model.vis.global_.offwidth, model.vis.global_.offheight = old.offwidth, old.offheight  # MujocoEnv grew them
    data = mujoco.MjData(model)
    robot.model, robot.data = model, data
    robot.init_qvel = data.qvel  # FrankaRobot keeps a view of its data's qvel, which reset_model reads
    kitchen.model, kitchen.data = model, data
    renderer = getattr(robot, "mujoco_renderer", None)
    if renderer is not None:  # gymnasium's viewer (never used by our envs, which render themselves)
        renderer.model, renderer.data = model, data
