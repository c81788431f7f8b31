"""Scene versions (``envs.scenes``, ``envs.meshes``): the default keeps the shipped kitchen and its pixels; the
light arm has ~10% of the arm's faces and the same physics bit for bit; names and the decimation are checked."""

import hashlib

from rclip_policy import gl  # noqa: F401  - sets MUJOCO_GL before mujoco is imported

import mujoco
import numpy as np
import pytest

from rclip_policy.envs import meshes
from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.common.errors import UnknownNameError
from rclip_policy.envs.scenes import DEFAULT_SCENE, SCENES, get_scene
from rclip_policy.experts.scripted import make_expert

# frames + masks of open_microwave, 64 px, reset seed 7 and 3 random steps (rng 0, U(-0.5, 0.5)), as rendered
# at 6c143d4 (before scene versions), LP_NUM_THREADS 1 and 2 alike (docs/rendering.md: frame digests).
V1_DIGEST = "627bbd7cd8c44e0753f929ac3d3f92be8bdd4fa6477cc5785903e1bc3b75d7bf"


@pytest.fixture(scope="module", autouse=True)
def mesh_cache(tmp_path_factory):
    """Decimations go to a folder of this module, not the user's cache."""
    mp = pytest.MonkeyPatch()
    path = tmp_path_factory.mktemp("meshes")
    mp.setenv("RCLIP_MESH_CACHE", str(path))
    meshes._compiled.cache_clear()
    yield path
    meshes._compiled.cache_clear()
    mp.undo()


def _state_env(scene: str, task: str = "open_microwave") -> KitchenPixelEnv:
    return KitchenPixelEnv(task, image_size=16, render_observations=False, scene=scene)


@pytest.fixture(scope="module")
def state_envs(mesh_cache) -> dict[str, KitchenPixelEnv]:
    """One state-only open_microwave env per scene (no frames: the physics and the models)."""
    return {s: _state_env(s) for s in SCENES}


def _arm_faces(model: mujoco.MjModel) -> int:
    return sum(int(model.mesh_facenum[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MESH, n)])
               for n in meshes.ARM_VISUAL_MESHES)


def test_unknown_scene_lists_the_valid_ones():
    with pytest.raises(UnknownNameError, match="valid scenes: v1, light-arm"):
        get_scene("light_arm")
    with pytest.raises(UnknownNameError, match="unknown scene 'heavy'"):
        KitchenPixelEnv("open_microwave", render_observations=False, scene="heavy")


def test_the_default_scene_is_the_shipped_model(state_envs):
    env = state_envs[DEFAULT_SCENE]
    stock = mujoco.MjModel.from_xml_path(str(meshes.kitchen_xml()))
    assert env.scene is SCENES["v1"] and meshes.scene_model("v1") is None
    for field in ("mesh_vert", "mesh_face", "mesh_facenum", "geom_pos", "geom_quat", "geom_dataid"):
        assert np.array_equal(getattr(env.model, field), getattr(stock, field)), field
    assert _arm_faces(env.model) == 133_676


@pytest.mark.render
def test_the_default_scene_keeps_its_pixels_byte_for_byte():
    env = KitchenPixelEnv("open_microwave", image_size=64, horizon=10**6)
    h = hashlib.sha256()
    obs, _ = env.reset(seed=7)
    rng = np.random.default_rng(0)
    for i in range(4):
        h.update(obs["pixels"].tobytes())
        h.update(obs["mask"].tobytes())
        if i < 3:
            obs = env.step(rng.uniform(-0.5, 0.5, 9).astype(np.float32))[0]
    env.close()
    assert h.hexdigest() == V1_DIGEST


def test_light_arm_has_a_tenth_of_the_arm_faces_and_the_rest_unchanged(state_envs):
    light, v1 = state_envs["light-arm"].model, state_envs["v1"].model
    assert _arm_faces(light) <= 0.10 * _arm_faces(v1) and _arm_faces(light) > 0.09 * _arm_faces(v1)
    assert light.nmeshface < 0.2 * v1.nmeshface and light.nmesh == v1.nmesh and light.ngeom == v1.ngeom
    arm = {mujoco.mj_name2id(v1, mujoco.mjtObj.mjOBJ_MESH, n) for n in meshes.ARM_VISUAL_MESHES}
    for i in set(range(v1.nmesh)) - arm:
        assert light.mesh_facenum[i] == v1.mesh_facenum[i]


@pytest.mark.parametrize("scene", ["light-arm", "fast"])
def test_light_scenes_change_no_physics_field(state_envs, scene):
    light, v1 = state_envs[scene].model, state_envs["v1"].model
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_pos", "dof_armature",
                  "jnt_range", "actuator_gainprm", "geom_contype", "geom_conaffinity", "geom_friction"):
        assert np.array_equal(getattr(light, field), getattr(v1, field)), field
    colliding = (v1.geom_contype != 0) | (v1.geom_conaffinity != 0)
    for field in ("geom_pos", "geom_quat", "geom_size", "geom_rbound", "geom_dataid"):
        assert np.array_equal(getattr(light, field)[colliding], getattr(v1, field)[colliding]), field
    assert light.stat.meaninertia == v1.stat.meaninertia and light.stat.extent == v1.stat.extent
    assert not np.array_equal(light.geom_pos[~colliding], v1.geom_pos[~colliding])  # the visual arm moved frames


def test_light_arm_rolls_out_the_same_states_bit_for_bit(state_envs):
    """A noisy expert episode of open_microwave (contacts with the handle included): qpos, qvel and time equal at
    every step, and the observations (proprio with the env's noise) too."""
    runs = []
    for scene in ("v1", "light-arm", "fast"):
        env = state_envs[scene]
        obs, _ = env.reset(seed=3)
        expert, states, success = make_expert(env, noise=0.1, seed=3), [], False
        for _ in range(env.horizon):
            obs, _, term, trunc, info = env.step(expert.act())
            states.append(np.concatenate([env.data.qpos, env.data.qvel, [env.data.time], obs["proprio"]]))
            if term or trunc:
                success = info["success"]
                break
        runs.append((np.stack(states), success))
    (a, ok_a), *others = runs
    assert ok_a
    for b, ok_b in others:
        assert ok_b and a.shape == b.shape and np.array_equal(a, b)


def test_fast_is_light_arm_with_coarser_primitives(state_envs):
    """The same arrays as light-arm (meshes included); only the built-in shapes' tessellation, which the GL context
    reads, differs; the other scenes keep the model's 28 x 16."""
    fast, light = state_envs["fast"].model, state_envs["light-arm"].model
    for field in ("mesh_vert", "mesh_face", "geom_pos", "geom_size", "geom_type", "geom_rgba", "body_mass"):
        assert np.array_equal(getattr(fast, field), getattr(light, field)), field
    assert (fast.vis.quality.numslices, fast.vis.quality.numstacks) == SCENES["fast"].primitives == (16, 8)
    for scene in ("v1", "light-arm"):
        q = state_envs[scene].model.vis.quality
        assert (q.numslices, q.numstacks) == (28, 16) and SCENES[scene].primitives is None


@pytest.mark.render
def test_light_arm_renders_the_arm_a_little_differently():
    envs = [KitchenPixelEnv("open_microwave", image_size=64, scene=s) for s in ("v1", "light-arm")]
    frames = [env.reset(seed=7)[0]["pixels"].astype(int) for env in envs]
    changed = (np.abs(frames[0] - frames[1]).max(axis=2) > 8).mean()
    assert 0 < changed < 0.1  # the arm's silhouette and shading, not the kitchen
    for env in envs:
        env.close()


@pytest.mark.render
def test_fast_changes_a_few_pixels_of_the_round_shapes_and_no_mask():
    """Coarser cylinders and capsules (knobs, handles) move edge pixels only: far fewer than the arm's decimation
    (light-arm vs v1: ~1.4% at 128 px), and the task object's mask not at all at this state."""
    envs = [KitchenPixelEnv("open_microwave", image_size=128, scene=s) for s in ("light-arm", "fast")]
    obs = [env.reset(seed=7)[0] for env in envs]
    frames = [o["pixels"].astype(int) for o in obs]
    changed = (np.abs(frames[0] - frames[1]).max(axis=2) > 8).mean()
    assert 0 < changed < 0.005
    assert np.array_equal(obs[0]["mask"], obs[1]["mask"]) and obs[0]["mask"].any()
    for env in envs:
        env.close()


def test_decimations_are_cached_keyed_and_pinned(mesh_cache, state_envs):
    files = sorted(p.name for p in mesh_cache.iterdir())
    assert len(files) == len(meshes.ARM_VISUAL_MESHES) and all(f.endswith("-f0.1.npz") for f in files)
    first = {f: (mesh_cache / f).read_bytes() for f in files}
    meshes._compiled.cache_clear()
    for f in files:
        (mesh_cache / f).unlink()
    meshes.scene_model("light-arm")  # made again: the same faces
    assert {f: (mesh_cache / f).read_bytes() for f in files} == first
    with np.load(mesh_cache / files[0]) as z:  # a cache entry with other faces is refused, not rendered
        vert, face = z["vert"], z["face"][::-1].copy()
    np.savez(mesh_cache / files[0], vert=vert, face=face)
    meshes._compiled.cache_clear()
    with pytest.raises(meshes.SceneBuildError, match="differ from the registered ones"):
        meshes.scene_model("light-arm")
    (mesh_cache / files[0]).write_bytes(b"not a zip")  # a damaged entry is made again
    meshes._compiled.cache_clear()
    meshes.scene_model("light-arm")
    assert (mesh_cache / files[0]).read_bytes() == first[files[0]]
    meshes._compiled.cache_clear()


def test_a_missing_decimation_library_is_refused_before_any_work(monkeypatch, tmp_path):
    """``check_scene`` (kitchen / sweep's ``check_settings``, ``demos``): the install line, not a traceback at the
    first env; the default scene needs no library."""
    import importlib.util

    from typer.testing import CliRunner

    from rclip_policy.cli import app
    from rclip_policy.envs.scenes import check_scene
    from rclip_policy.pipeline import KitchenRunConfig
    from rclip_policy.pipeline.config import check_settings

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda n, *a: None if n == "fast_simplification" else real(n, *a))
    assert check_scene("v1").name == "v1"
    with pytest.raises(ValueError, match="pip install 'fast-simplification"):
        check_settings(KitchenRunConfig(scene="light-arm", out=tmp_path))
    res = CliRunner().invoke(app, ["demos", "--task", "open_microwave", "--scene", "light-arm", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "fast-simplification" in res.output and not any(tmp_path.iterdir())
    res = CliRunner().invoke(app, ["demos", "--scene", "heavy", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "valid scenes: v1, light-arm" in res.output
