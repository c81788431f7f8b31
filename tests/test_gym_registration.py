"""Gymnasium ids of the benchmark tasks: one per task of the registry, built by ``gym.make`` with the env's
options as keyword arguments, passing gymnasium's env checker; unknown ids and options fail clearly."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rclip_policy.envs import TASKS, KitchenPixelEnv, UnknownNameError, env_id, env_ids, register_envs

FAST_TASK = "switch_on_light"  # built in the default suite; every task is built under -m heavy


def test_every_task_has_an_id_and_nothing_else() -> None:
    ours = sorted(k for k in gym.registry if k.startswith("rclip_bench/"))
    assert ours == sorted(env_ids().values()) and len(ours) == len(TASKS)
    assert env_id("open_microwave") == "rclip_bench/OpenMicrowave-v0"
    assert env_id("switch_on_light") == "rclip_bench/SwitchOnLight-v0"
    for slug, spec_id in env_ids().items():
        spec = gym.spec(spec_id)
        assert spec.kwargs == {"task": slug} and spec.max_episode_steps == TASKS[slug].horizon
    assert register_envs() == list(env_ids().values())  # registering again changes nothing
    assert len([k for k in gym.registry if k.startswith("rclip_bench/")]) == len(TASKS)


def _make_and_check(slug: str) -> None:
    env = gym.make(env_id(slug), image_size=24, camera="default")
    try:
        base = env.unwrapped
        assert isinstance(base, KitchenPixelEnv) and base.task.slug == slug and base.image_size == 24
        check_env(base)  # the unwrapped env (gym.make adds the checker and time-limit wrappers)
        obs, info = env.reset(seed=0)
        assert obs["pixels"].shape == (24, 24, 3) and info["task"] == slug
    finally:
        env.close()


@pytest.mark.render
def test_make_builds_the_task_and_passes_check_env() -> None:
    _make_and_check(FAST_TASK)


@pytest.mark.heavy
@pytest.mark.parametrize("slug", [s for s in TASKS if s != FAST_TASK])
def test_make_every_task_passes_check_env(slug: str) -> None:
    _make_and_check(slug)


def test_time_limit_is_the_task_horizon() -> None:
    # State-only steps (no rendering): the TimeLimit wrapper truncates at the task's horizon.
    env = gym.make(env_id(FAST_TASK), image_size=8, render_observations=False, horizon=10**6)
    try:
        env.reset(seed=1)
        steps, truncated = 0, False
        while not truncated:
            _, _, terminated, truncated, _ = env.step(np.zeros(9, np.float32))
            steps += 1
            assert not terminated
        assert steps == TASKS[FAST_TASK].horizon
    finally:
        env.close()


def test_unknown_id_and_bad_options_fail_clearly() -> None:
    with pytest.raises(gym.error.NameNotFound, match="OpenOven"):
        gym.make("rclip_bench/OpenOven-v0")
    with pytest.raises(gym.error.VersionNotFound):
        gym.make("rclip_bench/OpenMicrowave-v9")
    with pytest.raises(TypeError, match="has no option 'image_sise'; its options are image_size, camera"):
        gym.make(env_id(FAST_TASK), image_sise=32)
    with pytest.raises(UnknownNameError, match="valid tasks"):
        env_id("open_oven")
