"""Shared test settings and fixtures: one torch thread (the CI machine has 2 cores that tests share), the
shared fakes of ``fakes.py`` as fixtures, the built-in encoders on random RCLIP-Tiny weights (once per module),
synthetic demos in place of collected ones, and one small rendered kitchen env.

The GL backend is NOT set here: ``rclip_policy.gl`` chooses it when the package is imported (test_gl.py tests
that choice in a fresh process).

Markers (pyproject.toml): ``heavy`` tests (minutes of end-to-end work) and ``slow`` ones are deselected by
default; ``pytest -m heavy`` runs them. Tests mark themselves (``@pytest.mark.heavy`` plus a longer
``@pytest.mark.timeout``); :data:`HEAVY` is for a test whose file is edited elsewhere, which gets the marker here
at collection (empty now).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import pytest
import torch

from fakes import TINY, FakeEncoder, FakeKitchenEnv, episode

torch.set_num_threads(1)

# node id -> why it is heavy; each also gets a longer timeout than the suite's 300 s.
HEAVY: dict[str, str] = {}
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


@pytest.fixture(scope="module")
def encoders():
    """The built-in encoders (clip, alpha, robotic) on random RCLIP-Tiny weights, built once per test module."""
    from rclip_policy.encoders import build_encoder  # noqa: PLC0415

    return {k: build_encoder(k, weights=TINY) for k in ("clip", "alpha", "robotic")}


@pytest.fixture
def fake_demos(monkeypatch):
    """Replace demo collection by synthetic episodes (no rendering); counts collections."""
    from rclip_policy.pipeline import session as session_mod  # noqa: PLC0415

    calls: list[str] = []

    def collect(cfg, out, progress=True):
        calls.append(cfg.task)
        target = Path(out) / "rclip" / f"{cfg.name}-v0"
        target.mkdir(parents=True, exist_ok=True)
        meta = {"task": cfg.task, "config": asdict(cfg), "seeds": list(range(cfg.episodes))}
        (target / "rclip.json").write_text(json.dumps(meta))
        return target

    def load(path):
        meta = json.loads((Path(path) / "rclip.json").read_text())
        return [episode(s, t=6, size=meta["config"]["image_size"], task=meta["task"]) for s in meta["seeds"]]

    monkeypatch.setattr(session_mod, "collect_demos", collect)
    monkeypatch.setattr(session_mod, "load_demos", load)
    return calls


@pytest.fixture
def action_log(monkeypatch):
    """Every action a ``FeatureAgent`` takes, in order."""
    from rclip_policy.eval import rollout  # noqa: PLC0415

    log = []
    act = rollout.FeatureAgent.act

    def logged(self, slots, obs):
        out = act(self, slots, obs)
        log.append(out.copy())
        return out

    monkeypatch.setattr(rollout.FeatureAgent, "act", logged)
    return log


@pytest.fixture(scope="session")
def microwave_env():
    """One small rendered env shared by the env tests (creating a GL context costs ~0.5 s)."""
    from rclip_policy.envs import make_kitchen_env

    env = make_kitchen_env("open_microwave", image_size=64)
    yield env
    env.close()
