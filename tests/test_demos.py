"""Demonstration datasets: write -> load round trip, resume after an interruption, clear errors."""

import json

import numpy as np
import pytest

import rclip_policy.data.demos as demos
from rclip_policy.data.demos import DatasetError, DemoConfig, collect_demos, load_demos
from rclip_policy.envs import UnknownNameError

CFG = DemoConfig("switch_on_light", episodes=2, image_size=32)


@pytest.fixture
def dataset(demo_dataset):
    """``CFG``'s dataset, collected for real once per session (conftest's ``demo_dataset``)."""
    out, path = demo_dataset
    assert path == demos.dataset_dir(CFG, out)
    return out, path


def test_round_trip(dataset):
    _, path = dataset
    eps = load_demos(path)
    assert [e.seed for e in eps] == [0, 1]
    for e in eps:
        assert e.task == "switch_on_light" and e.instruction == "switch on light"
        assert e.rgb.shape == (e.length + 1, 32, 32, 3) and e.rgb.dtype == np.uint8
        assert e.mask.shape == (e.length + 1, 32, 32) and e.mask.max() == 1
        assert e.actions.shape == (e.length, 9) and np.abs(e.actions).max() <= 1.0
        assert e.succeeded and e.success[-1] and not e.success[:-1].any()
    meta = json.loads((path / "rclip.json").read_text())
    assert meta["seeds"] == [0, 1] and meta["instruction"] == "switch on light"


def test_loaded_episode_replays_to_success(dataset):
    """The stored actions, replayed from the stored seed, reproduce the stored frames and the success."""
    from rclip_policy.envs import make_kitchen_env
    from rclip_policy.planning.sim import no_rendering

    ep = load_demos(dataset[1])[0]
    env = make_kitchen_env("switch_on_light", image_size=32)
    obs, _ = env.reset(seed=ep.seed)
    assert np.array_equal(obs["pixels"], ep.rgb[0])
    with no_rendering(env):  # frames are a function of the state: only the first and the last are drawn
        for a in ep.actions[:-1]:
            _, _, terminated, _, _ = env.step(a)
            assert not terminated
    obs, _, terminated, _, info = env.step(ep.actions[-1])
    assert info["success"] and terminated
    assert np.array_equal(obs["mask"], ep.mask[-1]) and np.array_equal(obs["pixels"], ep.rgb[-1])
    env.close()


def test_second_call_reuses_the_dataset(dataset, monkeypatch):
    out, path = dataset
    monkeypatch.setattr(demos, "rollout_expert", lambda *a, **k: pytest.fail("re-collected a finished dataset"))
    assert collect_demos(CFG, out, progress=False) == path


def test_resume_after_interrupt(tmp_path, monkeypatch, dataset):
    # The "rollouts" replay the module dataset's episodes (same config, same seeds): this tests staging and
    # resuming, without three more expert episodes (the dataset fixture already ran the real expert).
    stored = {e.seed: e for e in load_demos(dataset[1])}
    calls = []

    def flaky(env, seed, noise, *_):
        calls.append(seed)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return stored[seed]

    monkeypatch.setattr(demos, "rollout_expert", flaky)
    with pytest.raises(KeyboardInterrupt):
        collect_demos(CFG, tmp_path, progress=False)
    staged = sorted(p.name for p in (tmp_path / ".staging" / CFG.name).glob("*.npz"))
    assert staged == ["seed_0000000.npz"]
    monkeypatch.setattr(demos, "rollout_expert", lambda env, seed, noise, *_: (calls.append(seed), stored[seed])[1])
    path = collect_demos(CFG, tmp_path, progress=False)
    assert calls == [0, 1, 1]  # seed 0 came from the staging file, not a new rollout
    resumed = load_demos(path)
    assert [e.seed for e in resumed] == [0, 1]
    for e in resumed:  # the staged episode survived its round trip through the staging file intact
        assert np.array_equal(e.rgb, stored[e.seed].rgb) and np.array_equal(e.actions, stored[e.seed].actions)


def test_unknown_task_fails_before_any_work(tmp_path):
    with pytest.raises(UnknownNameError, match="valid tasks"):
        collect_demos(DemoConfig("open_fridge"), tmp_path)


def test_broken_dataset_errors(tmp_path, dataset):
    with pytest.raises(DatasetError, match="not an rclip demo dataset"):
        load_demos(tmp_path)
    import shutil

    broken = tmp_path / "rclip" / dataset[1].name
    shutil.copytree(dataset[1], broken)
    (broken / "data" / "main_data.hdf5").write_bytes(b"not hdf5")
    with pytest.raises(DatasetError, match="broken"):
        load_demos(broken)


def test_mount_shift_is_named_only_when_not_the_default():
    """Existing datasets keep their names; a wider shift gets its own dataset and env."""
    assert CFG.name == "switch_on_light-default-32px-noise010-seed0-n2"
    wide = DemoConfig("switch_on_light", episodes=2, image_size=32, mount_shift=0.1)
    assert wide.name == CFG.name + "-mount100mm"
    env = wide.env(render_observations=False)
    assert env.randomization.mount_xy == 0.1 and CFG.env(render_observations=False).randomization.mount_xy == 0.04
    env.close()


def test_the_expert_version_names_a_dataset_only_where_it_changes_the_task():
    """v2 (the default) changes the microwave's demos: their own dataset and metadata; v1 keeps the names of the
    datasets made before versions, and so does v2 on the light switch, whose script it leaves alone."""
    assert CFG.expert == "v2" and "expert" not in CFG.meta_config()
    assert DemoConfig("switch_on_light", episodes=2, image_size=32, expert="v1").name == CFG.name
    micro, old = DemoConfig("open_microwave", image_size=32), DemoConfig("open_microwave", image_size=32, expert="v1")
    assert micro.name == old.name + "-expertv2" and micro.meta_config()["expert"] == "v2"
    assert "expert" not in old.meta_config() and demos.dataset_dir(micro, "d") != demos.dataset_dir(old, "d")
    with pytest.raises(UnknownNameError, match="valid versions: v1, v2"):
        DemoConfig("open_microwave", expert="v9")


def test_the_scene_names_a_dataset_only_when_not_the_default():
    """v1 keeps the names and metadata of the datasets made before scene versions (and so their cached
    features); another scene's frames get their own dataset, metadata and env."""
    assert CFG.scene == "v1" and "scene" not in CFG.meta_config()
    light = DemoConfig("switch_on_light", episodes=2, image_size=32, scene="light-arm")
    assert light.name == CFG.name + "-scene-light-arm" and light.meta_config()["scene"] == "light-arm"
    assert demos.dataset_dir(light, "d") != demos.dataset_dir(CFG, "d")
    with pytest.raises(UnknownNameError, match="valid scenes: v1, light-arm"):
        DemoConfig("switch_on_light", scene="v2")
