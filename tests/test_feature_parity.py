"""One frame-to-feature path: the REAL shipped Robotic-CLIP-mini gives the same features for the same frames in all
four consumers (gymnasium wrapper, demo feature cache, evaluation agent, LIV reward), and they equal the
definition: image = encode_image(frame_t, mask_t), text = encode_text_with_frames(frame_0, mask_0, frame_t, mask_t).

The frames come from a short real kitchen rollout (64 px) replayed to every consumer, so all see identical pixels.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from rclip_policy.baselines.liv import liv_similarity
from rclip_policy.baselines.reward import LIVReward
from rclip_policy.data.episodes import Episode
from rclip_policy.encoders import build_encoder
from rclip_policy.envs.features import EncoderObservation
from rclip_policy.rollouts.feature_cache import encode_episodes
from rclip_policy.rollouts.rollout import FeatureAgent

STEPS = 4
ATOL = 2e-5  # batch-size dependent float rounding of the ViT on CPU (frames are encoded 1 vs 5 at a time)


class ReplayEnv(gym.Env):
    """Replays recorded kitchen observations (reset -> obs[0], step i -> obs[i])."""

    def __init__(self, observation_space, action_space, observations, instruction):
        self.observation_space, self.action_space = observation_space, action_space
        self.observations, self.instruction, self.t = observations, instruction, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.observations[0], {}

    def step(self, action):
        self.t += 1
        return self.observations[self.t], 0.0, False, self.t == len(self.observations) - 1, {"success": False}


@pytest.fixture(scope="module")
def recorded():
    from rclip_policy.envs import make_kitchen_env

    env = make_kitchen_env("open_microwave", image_size=64)
    obs, _ = env.reset(seed=0)
    observations, actions = [obs], []
    rng = np.random.default_rng(0)
    for _ in range(STEPS):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, *_ = env.step(a)
        observations.append(obs)
        actions.append(a)
    spaces = (env.observation_space, env.action_space)
    instruction = env.unwrapped.instruction
    env.close()
    return spaces, observations, np.stack(actions), instruction


@pytest.fixture(scope="module")
def robotic():
    return build_encoder("robotic")  # the shipped Robotic-CLIP-mini, not a fake


def _replay(recorded):
    (obs_space, act_space), observations, _, instruction = recorded
    return ReplayEnv(obs_space, act_space, observations, instruction)


def test_four_consumers_agree_with_the_definition(recorded, robotic):
    (_, _), observations, actions, instruction = recorded
    rgb = np.stack([o["pixels"] for o in observations])
    mask = np.stack([o["mask"] for o in observations])
    d = robotic.embed_dim
    # the definition, one frame at a time
    image_def = np.concatenate([robotic.encode_image(rgb[t:t + 1], mask[t:t + 1]).numpy() for t in range(len(rgb))])
    text_def = np.concatenate([robotic.encode_text_with_frames([instruction], rgb[:1], mask[:1], rgb[t:t + 1],
                                                               mask[t:t + 1]).numpy() for t in range(len(rgb))])
    assert np.abs(text_def[0] - text_def[-1]).max() > 1e-4  # the text really moves with the frames

    # 1. the gymnasium observation wrapper
    env = EncoderObservation(_replay(recorded), robotic, include_proprio=False)
    wrapped = [env.reset(seed=0)[0]] + [env.step(a)[0] for a in actions]
    wrapped = np.stack(wrapped)
    # 2. the demo feature cache's encoder (all frames of the episode in one batch)
    ep = Episode(task="open_microwave", instruction=instruction, seed=0, rgb=rgb, mask=mask,
                 proprio=np.stack([o["proprio"] for o in observations]), actions=actions,
                 rewards=np.zeros(STEPS, np.float32), success=np.zeros(STEPS, bool))
    cached = encode_episodes(robotic, [ep], batch_size=64)[0]
    # 3. the evaluation agent (no head: raw features), fed the same observations
    agent = FeatureAgent(policy=None, encoder=robotic)
    agent.reset([_replay(recorded)], observations[:1], [0])
    agent_feats = np.concatenate([agent.features([0], [o]) for o in observations])
    # 4. the LIV reward's potentials S(image_t, text_t) = cos / (1 - gamma)
    reward_env = LIVReward(_replay(recorded), robotic, gamma=0.98)
    potentials = [reward_env.reset(seed=0)[1]["liv_potential"]]
    potentials += [reward_env.step(a)[4]["liv_potential"] for a in actions]

    for name, image, text in (("wrapper", wrapped[:, :d], wrapped[:, d:]),
                              ("feature cache", cached.image, cached.text),
                              ("evaluation agent", agent_feats[:, :d], agent_feats[:, d:2 * d])):
        np.testing.assert_allclose(image, image_def, atol=ATOL, err_msg=f"{name}: image features")
        np.testing.assert_allclose(text, text_def, atol=ATOL, err_msg=f"{name}: text features")
    expected = liv_similarity(torch.from_numpy(image_def), torch.from_numpy(text_def), 0.98).numpy()
    np.testing.assert_allclose(potentials, expected, atol=ATOL / (1 - 0.98), err_msg="LIV reward potentials")
