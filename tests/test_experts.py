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
