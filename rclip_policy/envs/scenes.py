"""Scene versions of the kitchen: what is drawn, by name (``KitchenPixelEnv(scene=...)``, ``--scene``).

A scene version changes the pixels, never the physics: the robot, its collision geoms, masses and contacts are
the same in every version, so a rollout's states are the same bit for bit (``tests/test_scenes.py``), and only
what is rendered from them differs. The default, ``v1``, is gymnasium-robotics' kitchen as shipped: every table so
far was rendered from it, and it keeps its pixels byte for byte. Any other version enters every name that hashes
pixels (demo datasets, feature caches, run ids) and is opt-in; a faster scene may become the default only with a
new encoder build, whose tables are rebuilt anyway (issue 28, docs/rendering.md "Scene versions").

This module holds the registry only (no MuJoCo import); ``envs.meshes`` builds a version's model.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, replace

from rclip_policy.common.errors import UnknownNameError

__all__ = ["SceneVersion", "SCENES", "DEFAULT_SCENE", "DECIMATION_HINT", "scene_names", "get_scene", "check_scene"]

DECIMATION_HINT = "pip install 'fast-simplification>=0.2,<0.3' (or: pip install 'rclip-bench[scenes]')"


@dataclass(frozen=True)
class SceneVersion:
    """One way of drawing the kitchen.

    Attributes:
        name: the registry name (``--scene``).
        description: one line for ``--help`` and the docs.
        arm_fraction: the fraction of faces kept in each of the Panda's visual link meshes (quadric decimation,
            ``envs.meshes``); None: the shipped meshes.
        mesh_digest: SHA-256 of the decimated meshes (vertices and faces of every arm mesh, in order), which pins
            the decimation: a machine whose decimation library yields other faces is refused instead of silently
            rendering other pixels under the same name. None when nothing is decimated.
        primitives: (slices, stacks) of the renderer's built-in cylinders, capsules and spheres
            (``model.vis.quality.numslices`` / ``numstacks``, read when the GL context is made; visual only);
            None: the model's own (28 x 16 in the kitchen). The kitchen draws 54 of them (knobs, handles, hinges),
            and at 28 x 16 they cost more than all its meshes once the arm is decimated (docs/rendering.md).
    """

    name: str
    description: str
    arm_fraction: float | None = None
    mesh_digest: str | None = None
    primitives: tuple[int, int] | None = None

    @property
    def is_stock(self) -> bool:
        """True when the version draws gymnasium-robotics' model unchanged (the env keeps the model it loaded)."""
        return self.arm_fraction is None and self.primitives is None

    @property
    def is_default(self) -> bool:
        return self.name == DEFAULT_SCENE


DEFAULT_SCENE = "v1"

_LIGHT_ARM = SceneVersion(
    "light-arm", "the Panda's 9 visual link meshes decimated to 10% of their faces (133,676 -> 13,357); "
                 "physics unchanged",
    arm_fraction=0.10,
    mesh_digest="d659667e90817ef66fdda0fae68ebaa07df3541a18dfd917066a9f3a48ef9c79")

SCENES: dict[str, SceneVersion] = {
    "v1": SceneVersion("v1", "gymnasium-robotics' kitchen as shipped (every table so far)"),
    "light-arm": _LIGHT_ARM,
    # light-arm's decimation (the same meshes and digest), plus coarser built-in shapes
    "fast": replace(_LIGHT_ARM, name="fast",
                    description="light-arm, and the built-in cylinders, capsules and spheres drawn with 16 x 8 "
                                "instead of 28 x 16 slices x stacks; physics unchanged",
                    primitives=(16, 8)),
}


def scene_names() -> list[str]:
    return list(SCENES)


def get_scene(name: str | SceneVersion) -> SceneVersion:
    """The scene version of ``name`` (a ``SceneVersion`` is returned as it is); an unknown name lists the valid
    ones."""
    if isinstance(name, SceneVersion):
        return name
    if name not in SCENES:
        raise UnknownNameError(f"unknown scene {name!r}; valid scenes: {', '.join(SCENES)}")
    return SCENES[name]


def check_scene(name: str | SceneVersion) -> SceneVersion:
    """``get_scene``, and for a scene with decimated meshes a ``ValueError`` saying what to install when the
    decimation library is missing: before any work, not at the first env."""
    scene = get_scene(name)
    if scene.arm_fraction is not None and importlib.util.find_spec("fast_simplification") is None:
        raise ValueError(f"scene {scene.name!r} decimates the arm's meshes with fast-simplification, which is not "
                         f"installed: {DECIMATION_HINT}")
    return scene
