"""The planner's simulator side on the real kitchen: state restore is exact, the telescoped LIV score equals the
per-step reward sum, the oracle scores progress, the warm start approaches the object."""

from __future__ import annotations

from rclip_policy import gl  # noqa: F401  - sets MUJOCO_GL before mujoco is imported

import mujoco
import numpy as np
import pytest

from fakes import FakeEncoder
from rclip_policy.baselines.reward import liv_reward
from rclip_policy.common.seeds import eval_seeds
from rclip_policy.encoders.text import with_text_source
from rclip_policy.planning.episode import Timer, plan_episode, score_sequences
from rclip_policy.planning.mppi import MPPIParams
from rclip_policy.planning.rewards import LIVScorer, OracleScorer, check_reward_encoder
from rclip_policy.planning.sim import no_rendering, restore_state, rollout, save_state
from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization
from rclip_policy.planning.warmstart import CANONICAL_SEED, warm_start


def _walk(env, steps: int, seed: int = 0) -> dict:
    obs, _ = env.reset(seed=eval_seeds(1)[0])
    for a in np.random.default_rng(seed).uniform(-1, 1, (steps, 9)):
        obs, *_ = env.step(a)
    return obs


def test_restore_and_replay_reproduce_qpos_exactly(microwave_env):
    env = microwave_env
    with no_rendering(env):  # states only: frames are not looked at (and are a function of the state)
        _walk(env, 3)
        state = save_state(env)
        actions = np.random.default_rng(1).uniform(-1, 1, (6, 9))
        rollout(env, state, actions)
        first = env.data.qpos.copy(), env._proprio.copy()
        rollout(env, state, actions[::-1])  # another sample in between
        rollout(env, state, actions)
        assert np.array_equal(env.data.qpos, first[0]) and np.array_equal(env._proprio, first[1])
        _walk(env, 3)  # the same path executed without any snapshot
        for a in actions:
            env.step(a)
        assert np.array_equal(env.data.qpos, first[0])
        restore_state(env, state)
        assert env._t == 3


@pytest.mark.render
def test_telescoped_liv_score_equals_the_per_step_reward_sum(microwave_env):
    env, enc = microwave_env, FakeEncoder(frame_text=True)
    scorer = LIVScorer(enc, None, "cpu")
    obs0, _ = env.reset(seed=eval_seeds(1)[0])
    scorer.start(env, obs0)
    cur = _walk(env, 2)  # reset with the same seed: obs0 is this path's first frame
    scorer.begin(env, cur)
    state = save_state(env)
    seqs = np.random.default_rng(2).uniform(-1, 1, (3, 4, 9))
    calls = len(enc.masks)
    telescoped = score_sequences(env, state, seqs, scorer, Timer())
    assert len(enc.masks) == calls + 1  # the three last frames went through ONE encoder call
    for k, seq in enumerate(seqs):
        restore_state(env, state)
        frames, masks = [cur["pixels"]], [cur["mask"]]
        for a in seq:
            obs, *_ = env.step(a)
            frames.append(obs["pixels"]), masks.append(obs["mask"])
        feats = enc.encode_image(np.stack(frames), np.stack(masks)).float()
        per_step = liv_reward(feats[:-1], feats[1:], scorer.text, scorer.gamma).sum()
        assert float(per_step) == pytest.approx(float(telescoped[k]), abs=1e-4)
    assert np.ptp(telescoped) > 0  # the samples differ, so the check above is not trivial


@pytest.mark.render
def test_oracle_scores_the_decrease_of_the_joint_distance(microwave_env):
    env = microwave_env
    env.reset(seed=eval_seeds(1)[0])
    scorer = OracleScorer(gamma=0.98)
    scorer.begin(env, {})
    j = env.task.qpos_indices[0]
    d0 = env.task.distance(env.data.qpos)
    env.data.qpos[j] = env.task.goal[0]  # move the door to its goal by hand
    mujoco.mj_forward(env.model, env.data)
    assert scorer.score([scorer.capture(env)])[0] == pytest.approx(d0 / 0.02)


def test_image_only_text_is_refused_for_the_liv_reward():
    with pytest.raises(ValueError, match="image-text similarity.*--reward oracle"):
        check_reward_encoder(with_text_source(FakeEncoder(), text="onehot"))


@pytest.mark.render
def test_warm_start_brings_the_gripper_near_the_object(microwave_env):
    env = microwave_env
    env.reset(seed=eval_seeds(1)[0])
    site = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, env.task.site)
    ee = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
    before = np.linalg.norm(env.data.site_xpos[ee] - env.data.site_xpos[site])
    ws = warm_start("open_microwave", image_size=64)
    with no_rendering(env):  # site positions only
        for a in ws.sequence(len(ws.approach) + 10):  # the approach, then ten hold steps
            env.step(a)
    after = np.linalg.norm(env.data.site_xpos[ee] - env.data.site_xpos[site])
    assert after < 0.25 < before and after < 0.5 * before


@pytest.mark.parametrize("task", ["open_microwave", "slide_cabinet"])
def test_reach_warm_start_ends_closer_to_the_task_site_than_the_approach(task):
    env = KitchenPixelEnv(task, image_size=64, randomization=ResetRandomization.off(), render_observations=False)
    try:
        site = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, env.task.site)
        ee = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        gaps = {}
        for kind in ("approach", "reach"):
            env.reset(seed=CANONICAL_SEED)
            untouched = env.task.distance(env.data.qpos)
            ws = warm_start(task, image_size=64, kind=kind)
            for a in ws.sequence(len(ws.approach) + 5):
                env.step(a)
            gaps[kind] = np.linalg.norm(env.data.site_xpos[ee] - env.data.site_xpos[site])
            # near the object, not manipulating it: the task's joints have not moved
            assert env.task.distance(env.data.qpos) == pytest.approx(untouched, abs=0.02)
    finally:
        env.close()
    assert gaps["reach"] < gaps["approach"] - 0.03


def test_planned_episode_is_deterministic_per_seed(microwave_env):
    env = microwave_env
    params = MPPIParams(samples=4, horizon=2, iterations=1, temperature=5.0, noise_std=1.0, smoothing=(0.25, 0.8, 0.0))
    prior = warm_start("open_microwave", image_size=64).sequence(3)

    def final_qpos(seed: int) -> np.ndarray:
        with no_rendering(env):  # the oracle scores states; `plan` gives it a state-only env too
            plan_episode(env, eval_seeds(1)[0], 3, prior, OracleScorer(), params, np.random.default_rng(seed))
        return env.data.qpos.copy()

    a, b, c = final_qpos(0), final_qpos(0), final_qpos(1)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
