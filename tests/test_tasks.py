"""Task registry and success criteria on hand-set joint states."""

import numpy as np
import pytest

from rclip_policy.envs.tasks import TASKS, TaskSpec, UnknownNameError, get_task

INIT = np.zeros(30)


def qpos_with(**values: float) -> np.ndarray:
    q = INIT.copy()
    for idx, v in values.items():
        q[int(idx[1:])] = v
    return q


def test_registry_has_the_five_paper_tasks_with_their_instructions():
    assert {t: TASKS[t].instruction for t in TASKS} == {
        "open_microwave": "open microwave",
        "open_left_door": "open left door",
        "slide_cabinet": "slide cabinet",
        "switch_on_light": "switch on light",
        "turn_on_stove": "turn on stove",
    }


def test_unknown_task_lists_valid_ones():
    with pytest.raises(UnknownNameError, match="valid tasks: open_microwave, open_left_door"):
        get_task("open_fridge")


@pytest.mark.parametrize(
    "task, open_state, closed_state",
    [
        ("open_microwave", {"q22": -0.75}, {"q22": 0.0}),
        ("open_microwave", {"q22": -0.5}, {"q22": -0.4}),  # threshold 0.3 around -0.75: -0.5 in, -0.4 out
        ("open_left_door", {"q20": -1.25}, {"q20": 0.0}),
        ("open_left_door", {"q20": -1.0}, {"q20": -1.25, "q21": 0.5}),  # right door open too -> fail
        ("slide_cabinet", {"q19": 0.37}, {"q19": 0.0}),
        ("switch_on_light", {"q17": -0.69, "q18": -0.05}, {"q17": 0.0, "q18": 0.0}),
        ("turn_on_stove", {"q15": -0.92, "q16": -0.01}, {"q15": -0.3}),
    ],
)
def test_success_on_hand_set_joint_states(task, open_state, closed_state):
    spec = get_task(task)
    assert spec.is_success(qpos_with(**open_state))
    assert not spec.is_success(qpos_with(**closed_state))


def test_left_door_is_not_the_envs_right_door_task():
    spec = get_task("open_left_door")
    assert spec.env_key is None and 20 in spec.qpos_indices
    # Opening only the right door (the env's "hinge cabinet" goal) must not count.
    assert not spec.is_success(qpos_with(q21=1.45))


# ------------------------------------------------------------------------------ a task is one registry entry
def test_registry_imports_without_mujoco():
    import subprocess
    import sys

    code = ("import sys, rclip_policy.envs.tasks, rclip_policy.envs; "
            "bad = [m for m in ('mujoco', 'torch') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


def test_every_task_entry_names_its_expert_and_its_pretraining_captions():
    from rclip_policy.envs.tasks import pretraining_tasks
    from rclip_policy.experts.scripted import script
    from rclip_policy.pretrain.clips import ACTIONS

    assert pretraining_tasks() == ["open_microwave", "open_left_door", "open_right_door", "slide_cabinet",
                                   "switch_on_light", "turn_on_stove"]  # the shipped clip shards' action order
    assert [(a.forward, a.reverse) for a in ACTIONS][:3] == [("open microwave", "close microwave"),
                                                             ("open left door", "close left door"),
                                                             ("open right door", "close right door")]
    assert "open_right_door" not in TASKS and get_task("open_right_door").benchmark is False
    for slug in pretraining_tasks():
        assert callable(script(get_task(slug)))
    with pytest.raises(ValueError, match="names no expert"):
        TaskSpec(slug="x", instruction="x", env_key=None, object_name="x", object_bodies=(), site="s",
                 qpos_indices=(0,), goal=(0.0,))


@pytest.fixture
def new_task():
    """A sixth benchmark task registered in one place (the right door, the env's own hinge-cabinet task)."""
    from rclip_policy.envs import register_task, unregister_task

    task = TaskSpec(slug="open_right_door_bench", instruction="open the right door", env_key="hinge cabinet",
                    object_name="right door", object_bodies=("hingerightdoor",), site="hinge_site2",
                    qpos_indices=(20, 21), goal=(0.0, 1.45), horizon=200, robot_offset=(-0.15, 0.0), expert="door",
                    expert_options=(("joint", "right_hinge_cabinet"), ("direction", 1.0)),
                    reverse_instruction="close the right door")
    register_task(task)
    yield task
    unregister_task(task.slug)


def test_a_task_registered_in_one_place_reaches_every_part(new_task, tmp_path):
    import gymnasium as gym

    from rclip_policy.encoders.text import OneHotText
    from rclip_policy.envs.registration import env_id
    from rclip_policy.experts import make_expert
    from rclip_policy.pipeline import planned_runs, resolve_tasks
    from rclip_policy.pretrain.clips import ACTIONS, pretraining_actions

    from fakes import tiny_run_config

    slug = new_task.slug
    assert resolve_tasks(["all"])[-1] == slug and get_task(slug) is new_task  # --task, and --task all
    assert list(planned_runs(tiny_run_config(tmp_path, tasks=(slug,)))[0].run_ids) == [slug]
    assert "open the right door" in OneHotText().instructions  # the one-hot instruction code
    assert ("open the right door", "close the right door") == (pretraining_actions()[-1].forward,
                                                               pretraining_actions()[-1].reverse)
    assert all(a.task.slug != slug for a in ACTIONS)  # the shipped clip shards keep their action indices
    env = gym.make(env_id(slug), image_size=16, render_observations=False)  # its gymnasium id
    try:
        env.reset(seed=0)
        expert = make_expert(env.unwrapped)  # its scripted expert
        for _ in range(3):
            env.step(expert.act())
        assert env.unwrapped.task is new_task
    finally:
        env.close()
