"""The pixel kitchen env: spaces, check_env, seeded reset randomisation, masks, bad input."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rclip_policy.envs import KitchenPixelEnv, ResetRandomization, UnknownNameError, make_kitchen_env
from rclip_policy.envs.render import FreeCamera


@pytest.mark.render
def test_check_env_passes(microwave_env):
    check_env(microwave_env, skip_render_check=True)


@pytest.mark.render
def test_observation_layout(microwave_env):
    obs, info = microwave_env.reset(seed=3)
    assert obs["pixels"].shape == (64, 64, 3) and obs["pixels"].dtype == np.uint8
    assert obs["mask"].shape == (64, 64) and set(np.unique(obs["mask"])) <= {0, 1}
    assert obs["proprio"].shape == (9,) and obs["proprio"].dtype == np.float32
    assert info["instruction"] == "open microwave" and info["success"] is False
    assert microwave_env.observation_space.contains(obs)


@pytest.mark.render
def test_same_seed_same_state_and_frames(microwave_env):
    a, _ = microwave_env.reset(seed=11)
    qa = microwave_env.data.qpos.copy()
    b, _ = microwave_env.reset(seed=11)
    assert np.array_equal(qa, microwave_env.data.qpos)
    for key in a:
        assert np.array_equal(a[key], b[key]), key


@pytest.mark.render
def test_different_seeds_randomise_joints_and_placement(microwave_env):
    microwave_env.reset(seed=1)
    q1, mount1 = microwave_env.data.qpos[:7].copy(), microwave_env.model.body_pos[1].copy()
    microwave_env.reset(seed=2)
    q2, mount2 = microwave_env.data.qpos[:7].copy(), microwave_env.model.body_pos[1].copy()
    assert np.abs(q1 - q2).max() > 1e-3
    assert np.abs(mount1 - mount2)[:2].max() > 1e-3
    r = microwave_env.randomization
    assert np.abs(q1 - microwave_env._init_qpos[:7]).max() <= r.joint_noise + 1e-9


def test_no_randomisation_gives_the_stock_start():
    env = KitchenPixelEnv("slide_cabinet", image_size=16, randomization=ResetRandomization.off(), render_observations=False)
    env.reset(seed=1)
    q1 = env.data.qpos.copy()
    env.reset(seed=2)
    assert np.allclose(q1, env.data.qpos)
    env.close()


@pytest.mark.render
@pytest.mark.parametrize("task", ["open_microwave", "open_left_door", "slide_cabinet", "switch_on_light", "turn_on_stove"])
def test_masks_are_non_empty(task):
    env = make_kitchen_env(task, image_size=64)
    obs, _ = env.reset(seed=0)
    assert obs["mask"].sum() > 0
    env.close()


@pytest.mark.render
def test_mask_follows_its_own_object(microwave_env):
    """Opening the microwave door changes the microwave mask; the slide cabinet's mask stays put."""
    from rclip_policy.envs.render import object_geom_ids

    env = microwave_env
    env.reset(seed=0)
    slide = object_geom_ids(env.model, ("slidecabinet",))
    closed_mw, closed_slide = env.renderer.mask(env.data, env._geoms), env.renderer.mask(env.data, slide)
    env.data.qpos[22] = -1.5
    import mujoco

    mujoco.mj_forward(env.model, env.data)
    open_mw, open_slide = env.renderer.mask(env.data, env._geoms), env.renderer.mask(env.data, slide)
    assert (closed_mw != open_mw).sum() > 20
    assert np.array_equal(closed_slide, open_slide)
    assert not np.any(open_mw & open_slide)


@pytest.mark.render
def test_success_terminates_with_reward(microwave_env):
    import mujoco

    env = microwave_env
    env.reset(seed=0)
    env.data.qpos[22] = -0.75
    mujoco.mj_forward(env.model, env.data)
    _, reward, terminated, truncated, info = env.step(np.zeros(9, np.float32))
    assert info["success"] and terminated and reward == 1.0 and not truncated


def test_truncates_at_horizon():
    env = KitchenPixelEnv("slide_cabinet", image_size=16, horizon=3, render_observations=False)
    env.reset(seed=0)
    flags = [env.step(np.zeros(9, np.float32))[3] for _ in range(3)]
    assert flags == [False, False, True]
    env.close()


def test_bad_input_errors():
    with pytest.raises(UnknownNameError, match="valid tasks"):
        make_kitchen_env("open_fridge")
    with pytest.raises(UnknownNameError, match="valid cameras: default, overview"):
        make_kitchen_env("open_microwave", image_size=16, camera="ceiling")


def test_free_camera_jitter_is_seeded():
    cam = FreeCamera((0.0, 0.0, 0.0), 2.0, 90.0, -30.0)
    a = cam.jittered(np.random.default_rng(0), 1.0)
    assert a == cam.jittered(np.random.default_rng(0), 1.0) and a != cam


@pytest.mark.render
def test_mask_and_pixels_can_be_switched_off():
    env = KitchenPixelEnv("slide_cabinet", image_size=32, render_mask=False)
    obs, _ = env.reset(seed=0)
    assert obs["mask"].sum() == 0 and obs["pixels"].mean() > 10
    env.close()
    env = KitchenPixelEnv("slide_cabinet", image_size=32, render_observations=False)
    obs, _ = env.reset(seed=0)
    assert obs["pixels"].max() == 0 and obs["mask"].max() == 0
    env.close()


def test_wider_mount_shift_moves_the_robot_further():
    """``ResetRandomization.with_mount_shift``: the mount stays within +-shift and uses the wider range."""
    env = KitchenPixelEnv("slide_cabinet", image_size=16, render_observations=False,
                          randomization=ResetRandomization.with_mount_shift(0.10))
    offsets = []
    for seed in range(12):
        env.reset(seed=seed)
        offsets.append(env.mount_offset)
        assert np.allclose(env.model.body_pos[1, :2] - env._mount_pos0[:2], env.mount_offset + env.task.robot_offset)
    env.close()
    offsets = np.abs(np.asarray(offsets))
    assert offsets.max() <= 0.10 + 1e-9 and offsets.max() > 0.04  # beyond the default range
    assert ResetRandomization.with_mount_shift(0.10).joint_noise == ResetRandomization().joint_noise
    with pytest.raises(ValueError, match="mount shift must be >= 0"):
        ResetRandomization.with_mount_shift(-0.01)
