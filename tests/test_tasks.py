"""Task registry and success criteria on hand-set joint states."""

import numpy as np
import pytest

from rclip_policy.envs.tasks import TASKS, UnknownNameError, get_task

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
