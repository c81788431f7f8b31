"""Shared test settings and fixtures: one torch thread (the CI machine has 2 cores that tests share), the
shared fakes of ``fakes.py`` as fixtures, and one small rendered kitchen env.

The GL backend is NOT set here: ``rclip_policy.gl`` chooses it when the package is imported (test_gl.py tests
that choice in a fresh process).

Markers (pyproject.toml): ``heavy`` tests (minutes of end-to-end work) and ``slow`` ones are deselected by
default; ``pytest -m heavy`` runs them. Tests mark themselves, except those listed in :data:`HEAVY` (their file
is edited elsewhere), which get the marker here at collection.
"""

from __future__ import annotations

import pytest
import torch

from fakes import FakeEncoder, FakeKitchenEnv

torch.set_num_threads(1)

# node id -> why it is heavy; each also gets a longer timeout than the suite's 300 s.
HEAVY: dict[str, str] = {
    "tests/test_pretrain.py::test_smoke_build_end_to_end": "renders the smoke data and runs every build stage "
                                                           "(~2 min on 2 shared cores)",
}
HEAVY_TIMEOUT_S = 900


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.nodeid in HEAVY:
            item.add_marker(pytest.mark.heavy)
            item.add_marker(pytest.mark.timeout(HEAVY_TIMEOUT_S))


@pytest.fixture
def fake_encoder() -> FakeEncoder:
    """A frame-free fake encoder (text features from the instruction only)."""
    return FakeEncoder()


@pytest.fixture
def frame_text_encoder() -> FakeEncoder:
    """A frame-dependent fake encoder (text features from the instruction and two frames)."""
    return FakeEncoder(frame_text=True)


@pytest.fixture
def fake_kitchen_env() -> FakeKitchenEnv:
    """A MuJoCo-free env with the kitchen env's observation layout (24 px, 5-step episodes)."""
    env = FakeKitchenEnv()
    yield env
    env.close()


@pytest.fixture(scope="session")
def microwave_env():
    """One small rendered env shared by the env tests (creating a GL context costs ~0.5 s)."""
    from rclip_policy.envs import make_kitchen_env

    env = make_kitchen_env("open_microwave", image_size=64)
    yield env
    env.close()
