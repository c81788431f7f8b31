"""Scripted experts: one reset-randomised, noisy episode per task succeeds (state only, no rendering)."""

import numpy as np
import pytest

from rclip_policy.envs import TASKS
from rclip_policy.experts import score_expert
from rclip_policy.experts.ik import rot_z, rotation_error


@pytest.mark.parametrize("task", list(TASKS))
def test_expert_solves_one_noisy_episode(task):
    score = score_expert(task, episodes=1, noise=0.1, first_seed=7)
    assert score.successes == 1
    assert score.steps[0] < TASKS[task].horizon


def test_rotation_error_recovers_the_angle():
    err = rotation_error(rot_z(0.3), np.eye(3))
    assert np.allclose(err, [0.0, 0.0, 0.3], atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("task", list(TASKS))
def test_expert_bar_50_seeds(task):
    """The issue's bar: >= 95% success on 50 seeds with reset randomisation and sigma = 0.1."""
    assert score_expert(task, episodes=50, noise=0.1).rate >= 0.95


# The test resets (1_000_000 + i) that the original expert failed at the +-10 cm mount shift
# (experiments/expert-ceiling/): the microwave handle out of reach, the stove's wrist at its limit.
V1_FAILED = {"open_microwave": (1000005, 1000010, 1000014, 1000016, 1000017, 1000019),
             "turn_on_stove": (1000001, 1000003)}


@pytest.mark.parametrize("task", list(V1_FAILED))
def test_v2_expert_solves_the_resets_the_original_failed(task):
    seeds = V1_FAILED[task]
    v2 = score_expert(task, noise=0.0, mount_shift=0.1, version="v2", seeds=seeds)
    assert v2.failed == () and v2.episodes == len(seeds)
    v1 = score_expert(task, noise=0.0, mount_shift=0.1, version="v1", seeds=seeds[:1])  # still the original
    assert v1.failed == seeds[:1]


def test_an_unknown_expert_version_lists_the_valid_ones():
    from rclip_policy.common.errors import UnknownNameError
    from rclip_policy.experts import get_expert

    with pytest.raises(UnknownNameError, match="valid versions: v1, v2"):
        get_expert("v9")


@pytest.mark.slow
@pytest.mark.parametrize("task", list(TASKS))
def test_expert_ceiling_on_the_test_resets_at_10cm(task):
    """Issue 30's bar: the (default) expert solves >= 95% of the 20 test resets at the +-10 cm mount shift."""
    assert score_expert(task, episodes=20, noise=0.0, first_seed=1_000_000, mount_shift=0.1).rate >= 0.95


@pytest.mark.parametrize("task", ["slide_cabinet", "switch_on_light"])
def test_v2_leaves_the_scripts_it_does_not_change_as_they_were(task):
    """Why v2 keeps the dataset names and run ids of these tasks: its actions are v1's, bit for bit."""
    from rclip_policy.envs.kitchen import KitchenPixelEnv
    from rclip_policy.experts import make_expert

    env = KitchenPixelEnv(task, image_size=16, render_observations=False)
    actions = {}
    for version in ("v1", "v2"):
        env.reset(seed=3)
        expert, actions[version] = make_expert(env, noise=0.1, seed=3, version=version), []
        for _ in range(40):
            actions[version].append(expert.act())
            env.step(actions[version][-1])
    env.close()
    assert np.array_equal(np.stack(actions["v1"]), np.stack(actions["v2"]))
