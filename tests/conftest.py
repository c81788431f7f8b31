"""Shared test settings and fixtures: one torch thread (the CI machine has 2 cores that tests share), the
shared fakes of ``fakes.py`` as fixtures, the built-in encoders on random RCLIP-Tiny weights (once per module),
synthetic demos in place of collected ones, one small rendered kitchen env, one real demo dataset (collected once
per session), and the tiny saved runs that several tests re-evaluate (each trained once per session; every test
gets its own copy of the folder).

The GL backend is NOT set here: ``rclip_policy.gl`` chooses it when the package is imported (test_gl.py tests
that choice in a fresh process).

Markers (pyproject.toml): ``heavy`` tests (minutes of end-to-end work) and ``slow`` ones are deselected by
default; ``pytest -m heavy`` runs them. Tests mark themselves (``@pytest.mark.heavy`` plus a longer
``@pytest.mark.timeout``); :data:`HEAVY` is for a test whose file is edited elsewhere, which gets the marker here
at collection (empty now).
"""

from __future__ import annotations

import copy
import json
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
import torch

from fakes import TINY, FakeEncoder, FakeKitchenEnv, episode, fake_saved_run

if TYPE_CHECKING:
    from rclip_policy.eval.records import RunRecord

torch.set_num_threads(1)

# node id -> why it is heavy; each also gets a longer timeout than the suite's 300 s.
HEAVY: dict[str, str] = {}
HEAVY_TIMEOUT_S = 900


# fixtures that render MuJoCo frames: a test that uses one (directly or through another fixture) is marked
# `render` too, so `pytest -m "not render"` (the fast tier) renders nothing. Tests that render themselves carry
# @pytest.mark.render.
RENDERING_FIXTURES = frozenset({"demo_dataset", "_saved_run_made", "_saved_run_no_val_made", "recorded", "canonical",
                                "single_rollouts"})


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--fast", action="store_true",
                     help="the fast tier: the default suite without the tests that render (marked `render`)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.nodeid in HEAVY:
            item.add_marker(pytest.mark.heavy)
            item.add_marker(pytest.mark.timeout(HEAVY_TIMEOUT_S))
        if RENDERING_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.render)
    if config.getoption("fast"):  # an option, not -m: a second -m would replace addopts' "not slow and not heavy"
        rendering = [item for item in items if item.get_closest_marker("render")]
        if rendering:
            config.hook.pytest_deselected(items=rendering)
            items[:] = [item for item in items if not item.get_closest_marker("render")]


@pytest.fixture(scope="session", autouse=True)
def one_eval_process() -> None:
    """Runs are evaluated (and demos collected) in the test's process unless a test asks for workers
    (``eval_workers`` 0, the default, would start one worker per core: seconds of start-up per run for a test's
    few tiny episodes). Session-wide, so the session's shared saved runs are made this way too."""
    from rclip_policy.common import workers  # noqa: PLC0415

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(workers, "usable_cores", lambda: 1)
        yield


@pytest.fixture(scope="session", autouse=True)
def session_mesh_cache(tmp_path_factory) -> None:
    """Decimated meshes (``--scene light-arm``, ``envs.meshes``) go to a folder of the session, not the user's
    cache (worker processes inherit it)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RCLIP_MESH_CACHE", str(tmp_path_factory.mktemp("meshes")))
        yield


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


def _fake_demos(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Patch demo collection (``fake_demos``) through ``monkeypatch``; return the list of collected tasks."""
    from rclip_policy.pipeline import session as session_mod  # noqa: PLC0415

    calls: list[str] = []

    def collect(cfg, out, progress=True, workers=1):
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
def fake_demos(monkeypatch):
    """Replace demo collection by synthetic episodes (no rendering); counts collections."""
    return _fake_demos(monkeypatch)


def _action_log(monkeypatch: pytest.MonkeyPatch) -> list[np.ndarray]:
    """Patch ``FeatureAgent.act`` (``action_log``) through ``monkeypatch``; return the list it appends to."""
    from rclip_policy.rollouts import rollout  # noqa: PLC0415

    log = []
    act = rollout.FeatureAgent.act

    def logged(self, slots, obs):
        out = act(self, slots, obs)
        log.append(out.copy())
        return out

    monkeypatch.setattr(rollout.FeatureAgent, "act", logged)
    return log


@pytest.fixture
def action_log(monkeypatch):
    """Every action a ``FeatureAgent`` takes, in order."""
    return _action_log(monkeypatch)


@pytest.fixture(scope="session")
def demo_dataset(tmp_path_factory):
    """A real demo dataset (the scripted expert, rendered): ``DemoConfig("switch_on_light", episodes=2,
    image_size=32)``, collected once per session. (its out folder, the dataset folder): read it, never change it."""
    from rclip_policy.data.demos import DemoConfig, collect_demos  # noqa: PLC0415

    out = tmp_path_factory.mktemp("demos")
    return out, collect_demos(DemoConfig("switch_on_light", episodes=2, image_size=32), out, progress=False)


@pytest.fixture(scope="session")
def microwave_env():
    """One small rendered env shared by the env tests (creating a GL context costs ~0.5 s)."""
    from rclip_policy.envs import make_kitchen_env

    env = make_kitchen_env("open_microwave", image_size=64)
    yield env
    env.close()


# ------------------------------------------------------------------------------------------ shared saved runs
@dataclass(frozen=True)
class SavedRun:
    """A copy of a tiny saved run (``fakes.fake_saved_run``) under a test's ``tmp_path``: its record, its run
    folder (record, saved policy), and every action its ``FeatureAgent`` took while it ran (validation, then the
    best and the final checkpoint's test episodes)."""

    record: RunRecord
    run_dir: Path
    actions: list[np.ndarray]


def _make_saved_run(tmp_path_factory: pytest.TempPathFactory, **kw: Any) -> tuple[RunRecord, Path, list[np.ndarray]]:
    """Train one tiny saved run under a fresh session folder: (record, that folder, the run's actions)."""
    root = tmp_path_factory.mktemp("saved-run")
    with pytest.MonkeyPatch.context() as mp:  # session scope: the patches end with the run
        _fake_demos(mp)
        log = _action_log(mp)
        rec, _ = fake_saved_run(root, mp, **kw)
    return rec, root, log


def _copy_saved_run(made: tuple[RunRecord, Path, list[np.ndarray]], tmp_path: Path, monkeypatch) -> SavedRun:
    """The session's run copied into ``tmp_path`` (runs/, demos/, cache/: the test may change them), with
    ``build_target`` giving the run's fake encoder again (re-evaluation rebuilds it)."""
    import rclip_policy.encoders as encoders  # noqa: PLC0415
    from rclip_policy.eval.records import record_path  # noqa: PLC0415

    rec, root, log = made
    shutil.copytree(root, tmp_path, dirs_exist_ok=True)
    monkeypatch.setattr(encoders, "build_target", lambda *a, **k: FakeEncoder(frame_text=True))
    run_dir = record_path(tmp_path / "runs" / "records", rec.run_id).parent
    return SavedRun(copy.deepcopy(rec), run_dir, [a.copy() for a in log])  # the test's own copies


@pytest.fixture(scope="session")
def _saved_run_made(tmp_path_factory):
    return _make_saved_run(tmp_path_factory)


@pytest.fixture(scope="session")
def _saved_run_no_val_made(tmp_path_factory):
    return _make_saved_run(tmp_path_factory, val_episodes=0)


@pytest.fixture
def saved_run(_saved_run_made, tmp_path: Path, monkeypatch) -> SavedRun:
    """``fake_saved_run(tmp_path, monkeypatch)``, trained once per session and copied into ``tmp_path``."""
    return _copy_saved_run(_saved_run_made, tmp_path, monkeypatch)


@pytest.fixture
def saved_run_no_val(_saved_run_no_val_made, tmp_path: Path, monkeypatch) -> SavedRun:
    """``fake_saved_run(tmp_path, monkeypatch, val_episodes=0)`` (best = final), trained once per session."""
    return _copy_saved_run(_saved_run_no_val_made, tmp_path, monkeypatch)
