"""Vectorised kitchen envs: the in-process and the worker-process versions give the single env's frames."""

from __future__ import annotations

import numpy as np
import pytest

from rclip_policy.envs import UnknownNameError, make_kitchen_env
from rclip_policy.envs.vector import make_vector_env

TASK, SIZE, SEED = "switch_on_light", 32, 5


def _single_env_rollouts(seeds: list[int], steps: int) -> list[list[dict[str, np.ndarray]]]:
    """Per seed, the observations of one plain env: the reset, then ``steps`` zero actions."""
    env = make_kitchen_env(TASK, image_size=SIZE, horizon=3)
    out = []
    try:
        for seed in seeds:
            obs = [env.reset(seed=seed)[0]]
            obs += [env.step(np.zeros(9, np.float32))[0] for _ in range(steps)]
            out.append(obs)
    finally:
        env.close()
    return out


def _vector_rollout(asynchronous: bool, steps: int):
    envs = make_vector_env(TASK, num_envs=2, asynchronous=asynchronous, image_size=SIZE, horizon=3)
    try:
        assert envs.num_envs == 2
        obs, info = envs.reset(seed=SEED)  # env i is seeded SEED + i
        out, truncs = [obs], []
        for _ in range(steps):
            obs, _, _, truncated, info = envs.step(np.zeros((2, 9), np.float32))
            out.append(obs)
            truncs.append(truncated)
    finally:
        envs.close()
    return out, truncs, info


@pytest.fixture(scope="module")
def single_rollouts():
    return _single_env_rollouts([SEED, SEED + 1], 2)


def _assert_same_frames(vector_obs, single_rollouts) -> None:
    for t, batch in enumerate(vector_obs):
        assert batch["pixels"].shape == (2, SIZE, SIZE, 3) and batch["proprio"].shape == (2, 9)
        for i, rollout in enumerate(single_rollouts):
            for key in ("pixels", "mask", "proprio"):
                assert np.array_equal(batch[key][i], rollout[t][key]), (t, i, key)


def test_in_process_vector_env_matches_single_envs(single_rollouts) -> None:
    obs, truncs, info = _vector_rollout(asynchronous=False, steps=3)
    _assert_same_frames(obs[:3], single_rollouts)
    # keyword arguments reach every env: horizon=3 truncates both on the third step
    assert [t.tolist() for t in truncs] == [[False, False], [False, False], [True, True]]
    assert list(info["task"]) == [TASK, TASK]


def test_worker_processes_match_single_envs(single_rollouts) -> None:
    # Each worker builds its own GL context (forkserver): its frames must equal the in-process ones.
    obs, _, _ = _vector_rollout(asynchronous=True, steps=2)
    _assert_same_frames(obs, single_rollouts)


def test_unknown_task_fails_in_the_parent() -> None:
    with pytest.raises(UnknownNameError, match="valid tasks: open_microwave"):
        make_vector_env("open_oven", num_envs=2)
