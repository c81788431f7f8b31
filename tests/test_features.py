"""Encoder observation wrappers: spaces, env checkers, PPO smoke, per-episode/per-step text, batched encoding."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env

from rclip_policy.encoders import build_encoder
from rclip_policy.envs.features import EncoderObservation, EncoderVectorObservation

from fakes import FakeKitchenEnv

TINY = "random:RCLIP-Tiny"


class Counter:
    """Counts calls of an encoder method (patched on the instance only)."""

    def __init__(self, monkeypatch, encoder, method: str) -> None:
        self.calls, self.batch_sizes = 0, []
        original = getattr(encoder, method)

        def counted(*args, **kwargs):
            self.calls += 1
            first = args[0]
            self.batch_sizes.append(len(first))
            return original(*args, **kwargs)

        monkeypatch.setattr(encoder, method, counted)


@pytest.mark.parametrize("kind", ["clip", "alpha", "robotic"])
def test_wrapper_space_and_env_checkers(kind, encoders):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    enc = encoders[kind]
    env = EncoderObservation(FakeKitchenEnv(), enc)
    d = enc.embed_dim
    space = env.observation_space
    assert isinstance(space, spaces.Box) and space.shape == (2 * d + 9,) and space.dtype == np.float32
    assert (space.low[:d] == -1).all() and (space.high[-d:] == 1).all() and np.isinf(space.low[d:d + 9]).all()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2 * d + 9,) and obs.dtype == np.float32 and env.observation_space.contains(obs)
    np.testing.assert_allclose(np.linalg.norm(obs[:d]), 1.0, rtol=1e-5)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)


def test_wrapper_layout_options(encoders):
    enc = encoders["clip"]
    no_proprio = EncoderObservation(FakeKitchenEnv(), enc, include_proprio=False)
    assert no_proprio.observation_space.shape == (2 * enc.embed_dim,)
    env = EncoderObservation(FakeKitchenEnv(), enc, include_text=False)
    obs, _ = env.reset(seed=3)
    raw, _ = FakeKitchenEnv().reset(seed=3)
    np.testing.assert_array_equal(obs[enc.embed_dim:], raw["proprio"])
    expected = enc.encode_image(raw["pixels"][None])[0].numpy()
    np.testing.assert_allclose(obs[:enc.embed_dim], expected, atol=1e-6)


def test_wrapper_validates_input_space(encoders):
    with pytest.raises(TypeError, match="Dict"):
        EncoderObservation(gym.make("CartPole-v1"), encoders["clip"])
    env = FakeKitchenEnv()
    env.observation_space = spaces.Dict({"pixels": spaces.Box(0, 1, (8, 8), np.float32)})
    with pytest.raises(ValueError, match="pixels"):
        EncoderObservation(env, encoders["clip"])


def test_text_once_per_episode_for_clip(encoders, monkeypatch):
    enc = build_encoder("alpha", weights=TINY)
    texts = Counter(monkeypatch, enc, "encode_text")
    env = EncoderObservation(FakeKitchenEnv(horizon=3), enc)
    obs, _ = env.reset(seed=0)
    text = obs[-enc.embed_dim:].copy()
    np.testing.assert_allclose(text, enc.encode_text(["open microwave"])[0].numpy(), atol=1e-6)
    texts.calls = 0
    for _ in range(3):
        obs, *_ = env.step(env.action_space.sample())
        np.testing.assert_array_equal(obs[-enc.embed_dim:], text)
    env.reset(seed=1)
    assert texts.calls == 0  # same instruction: cached across episodes too
    env.unwrapped.instruction = "close microwave"
    obs, _ = env.reset(seed=2)
    assert texts.calls == 1 and not np.allclose(obs[-enc.embed_dim:], text)


def test_robotic_text_per_step_from_first_and_current_frame(encoders):
    enc = encoders["robotic"]
    base = FakeKitchenEnv()
    env = EncoderObservation(base, enc)
    obs0, _ = env.reset(seed=0)
    first, _ = FakeKitchenEnv().reset(seed=0)
    obs1, *_ = env.step(env.action_space.sample())
    text0, text1 = obs0[-enc.embed_dim:], obs1[-enc.embed_dim:]
    assert not np.allclose(text0, text1)
    # reproduce step 1 by hand: frames = (episode's first frame, current frame)
    replay = FakeKitchenEnv()
    replay.reset(seed=0)
    current, *_ = replay.step(None)
    expected = enc.encode_text_with_frames(["open microwave"], first["pixels"][None], first["mask"][None],
                                           current["pixels"][None], current["mask"][None])[0].numpy()
    np.testing.assert_allclose(text1, expected, atol=1e-5)


def test_ppo_smoke(encoders):
    from stable_baselines3 import PPO

    env = EncoderObservation(FakeKitchenEnv(horizon=4), encoders["alpha"])
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]})
    model.learn(total_timesteps=16)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))


def make_vec(n: int, horizon: int = 3):
    return gym.vector.SyncVectorEnv([lambda: FakeKitchenEnv(horizon=horizon) for _ in range(n)])


@pytest.mark.parametrize("kind", ["alpha", "robotic"])
def test_vector_wrapper_one_forward_per_batch(kind, monkeypatch):
    enc = build_encoder(kind, weights=TINY)
    images = Counter(monkeypatch, enc, "encode_image")
    venv = EncoderVectorObservation(make_vec(4), enc)
    assert venv.single_observation_space.shape == (2 * enc.embed_dim + 9,)
    assert venv.observation_space.shape == (4, 2 * enc.embed_dim + 9)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (4, 2 * enc.embed_dim + 9) and obs.dtype == np.float32
    assert images.calls == 1 and images.batch_sizes == [4]
    if kind == "robotic":
        adapters = Counter(monkeypatch, enc, "frame_embedding")  # one adapter pass per call
    for step in range(1, 6):
        obs, *_ = venv.step(venv.action_space.sample())
        assert images.calls == step + 1 and images.batch_sizes[-1] == 4
    if kind == "robotic":
        # one adapter pass per step for the current frames + one per autoreset batch for the new first frames
        assert all(b in (4,) for b in adapters.batch_sizes) and adapters.calls == 5 + 1


def test_vector_matches_single_env_and_autoresets(encoders):
    enc = encoders["robotic"]
    d = enc.embed_dim
    venv = EncoderVectorObservation(make_vec(2, horizon=2), enc)
    raw = make_vec(2, horizon=2)  # the same sub-envs unwrapped, run in lockstep
    vobs, _ = venv.reset(seed=[10, 11])
    robs, _ = raw.reset(seed=[10, 11])
    singles = [EncoderObservation(FakeKitchenEnv(horizon=2), enc) for _ in range(2)]
    np.testing.assert_allclose(vobs, np.stack([e.reset(seed=s)[0] for e, s in zip(singles, (10, 11))]), atol=1e-5)
    first = robs
    actions = venv.action_space.sample()
    for t in range(1, 5):
        vobs, *_ = venv.step(actions)
        robs, *_ = raw.step(actions)
        if t == 3:  # NEXT_STEP autoreset: step 3 returned the new episodes' first observations
            first = robs
        expected = enc.encode_text_with_frames(["open microwave"] * 2, first["pixels"], first["mask"],
                                               robs["pixels"], robs["mask"]).numpy()
        np.testing.assert_allclose(vobs[:, -d:], expected, atol=1e-5, err_msg=f"step {t}")
        np.testing.assert_allclose(vobs[:, :d], enc.encode_image(robs["pixels"], robs["mask"]).numpy(), atol=1e-6)
        if t <= 2:
            np.testing.assert_allclose(vobs, np.stack([e.step(actions[i])[0] for i, e in enumerate(singles)]),
                                       atol=1e-5)


@pytest.mark.render
def test_real_kitchen_env(encoders, microwave_env):
    """The wrapper on the real rendered kitchen (no skip: rendering is part of the product, a missing GL
    backend must fail here with rclip_policy.gl's message)."""
    env = EncoderObservation(microwave_env, encoders["robotic"])
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(env.action_space.sample())
    assert obs.shape == (2 * encoders["robotic"].embed_dim + 9,) and np.isfinite(obs).all()


def test_image_only_encoder_with_onehot_text_needs_no_mask():
    """An image-only module with one-hot instructions: no mask in the observation needed, its own sizes (D=6,
    one-hot 5), and unbounded image features when they are not unit vectors."""
    import torch
    from torch import nn

    from rclip_policy.encoders import ImagePreprocess, ModuleEncoder, with_text_source

    torch.manual_seed(0)
    module = ModuleEncoder(nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(3, 6)),
                           ImagePreprocess(size=16), name="tiny", normalize=False)
    enc = with_text_source(module, text="onehot")
    base = FakeKitchenEnv()
    no_mask = gym.wrappers.FilterObservation(base, ["pixels", "proprio"])
    env = EncoderObservation(no_mask, enc)
    assert env.observation_space.shape == (6 + 9 + 5,)
    assert np.isinf(env.observation_space.high[:6]).all() and (env.observation_space.high[-5:] == 1).all()
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs[-5:], [1, 0, 0, 0, 0])  # "open microwave" is the first task's code
    gym_check_env(env, skip_render_check=True)


def test_mask_free_encoders_switch_off_the_mask_pass(encoders):
    """Wrapping a kitchen env for an encoder without masks (clip) stops its segmentation pass; alpha keeps it."""
    from rclip_policy.envs.kitchen import KitchenPixelEnv
    from rclip_policy.envs.vector import make_vector_env

    for kind, renders in (("clip", False), ("alpha", True)):
        env = KitchenPixelEnv("open_microwave", image_size=32)
        EncoderObservation(env, encoders[kind])
        assert env.render_mask is renders, kind
        env.close()
    venv = make_vector_env("open_microwave", 2, asynchronous=False, image_size=32)
    EncoderVectorObservation(venv, encoders["clip"])
    assert venv.get_attr("render_mask") == (False, False)
    venv.close()
