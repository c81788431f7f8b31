"""Shared test settings: one torch thread (the CI machine has 2 cores and tests share them)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def microwave_env():
    """One small rendered env shared by the env tests (creating a GL context costs ~0.5 s)."""
    from rclip_policy.envs import make_kitchen_env

    env = make_kitchen_env("open_microwave", image_size=64)
    yield env
    env.close()
