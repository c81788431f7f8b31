"""Observation wrappers that turn kitchen pixels into frozen-encoder features (for SB3 / BC policies).

The wrapped env's observation must be ``Dict(pixels=Box(0,255,(H,W,3),uint8), mask=Box(0,1,(H,W),uint8),
proprio=Box(-inf,inf,(P,),float32))`` (``mask`` only for encoders that need masks) and its instruction
``env.unwrapped.instruction`` (a str). The new observation is a flat ``Box(float32)`` (unit features in [-1, 1],
unbounded for encoders whose features are not unit vectors; proprio with the env's bounds)::

    concat[ image features (D) , proprio (P, optional) , text features (D', optional) ]

The features come from :class:`rclip_policy.encoders.featurize.StepFeaturizer`, the one frame-to-feature rule
that the feature cache, the evaluation agent and the LIV reward use too: text once per episode (cached per
instruction), or for frame-dependent text (Robotic-CLIP) every step from the episode's first frame and the
current frame.

:class:`EncoderVectorObservation` is the vector-env version: it encodes the whole batch of sub-env observations
in one forward pass per step (and handles gymnasium's NEXT_STEP autoreset: a sub-env that ended is reset inside
the following ``step``, whose observation then starts its new episode).

Both wrappers switch off the wrapped kitchen envs' mask rendering (``render_mask``) for encoders that need no
mask, so those never pay for the segmentation pass.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorObservationWrapper
from gymnasium.vector.utils import batch_space

from rclip_policy.encoders.contract import Encoder, text_dim
from rclip_policy.encoders.featurize import StepFeaturizer

__all__ = ["EncoderObservation", "EncoderVectorObservation", "feature_space", "check_kitchen_space"]


def _encoder(encoder: Any) -> Any:
    """A contract-following encoder, or a registry / plug-in name built with defaults."""
    if isinstance(encoder, str):
        from rclip_policy.encoders import build_encoder

        return build_encoder(encoder)
    if not isinstance(encoder, Encoder):
        raise TypeError(f"encoder must follow the encoder contract (rclip_policy.encoders.contract.Encoder) or be "
                        f"a registry name, got {type(encoder).__name__}")
    return encoder


def check_kitchen_space(space: spaces.Space, *, need_mask: bool, need_proprio: bool) -> spaces.Box | None:
    """Validate a kitchen observation space; returns its proprio Box (None when not needed)."""
    if not isinstance(space, spaces.Dict):
        raise TypeError(f"EncoderObservation needs a Dict observation space, got {type(space).__name__}")
    pixels = space.spaces.get("pixels")
    if not (isinstance(pixels, spaces.Box) and pixels.dtype == np.uint8 and len(pixels.shape) == 3
            and pixels.shape[-1] == 3):
        raise ValueError(f"observation 'pixels' must be Box(0, 255, (H, W, 3), uint8), got {pixels}")
    if need_mask:
        mask = space.spaces.get("mask")
        if not (isinstance(mask, spaces.Box) and mask.shape == pixels.shape[:2]):
            raise ValueError(f"observation 'mask' must be Box(0, 1, {pixels.shape[:2]}, uint8), got {mask}")
    if not need_proprio:
        return None
    proprio = space.spaces.get("proprio")
    if not (isinstance(proprio, spaces.Box) and len(proprio.shape) == 1):
        raise ValueError(f"observation 'proprio' must be a 1-D Box, got {proprio}")
    return proprio


def feature_space(encoder: Any, proprio: spaces.Box | None, include_text: bool) -> spaces.Box:
    """Box of ``concat[image features (D), proprio?, text features (D')?]``: [-1, 1] for encoders that return
    unit vectors (``normalized``, as the shipped ones do), unbounded otherwise."""
    def part(dim: int, unit: bool) -> tuple[np.ndarray, np.ndarray]:
        bound = np.float32(1.0 if unit else np.inf)
        return np.full(dim, -bound, np.float32), np.full(dim, bound, np.float32)

    parts = [part(int(encoder.embed_dim), _unit(encoder, "image"))]
    if proprio is not None:
        parts.append((proprio.low.astype(np.float32), proprio.high.astype(np.float32)))
    if include_text:
        parts.append(part(text_dim(encoder), _unit(encoder, "text")))
    return spaces.Box(np.concatenate([lo for lo, _ in parts]), np.concatenate([hi for _, hi in parts]),
                      dtype=np.float32)


def _unit(encoder: Any, which: str) -> bool:
    """Whether the encoder's image / text features are unit vectors (so they lie in [-1, 1])."""
    flag = getattr(encoder, f"{which}_normalized", None)
    return bool(flag if flag is not None else getattr(encoder, "normalized", False))


def _assemble(image: torch.Tensor, proprio: Any, text: torch.Tensor | None, space: spaces.Box) -> np.ndarray:
    """(N, D) image, (N, P) proprio or None, (N, D') text or None -> (N, size) float32 array inside ``space``."""
    parts = [image]
    if proprio is not None:
        parts.append(torch.as_tensor(np.asarray(proprio, np.float32), device=image.device).reshape(len(image), -1))
    if text is not None:
        parts.append(text.to(image.device))
    out = torch.cat(parts, dim=1).cpu().numpy().astype(np.float32)
    # unit vectors may exceed 1 by float rounding (|x| = 1 + 1e-7): keep them inside the declared Box
    return np.clip(out, space.low, space.high)


def _frames(obs: dict[str, np.ndarray], batched: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """(pixels, mask or None) of an observation, with a batch axis."""
    rgb, mask = obs["pixels"], obs.get("mask")
    if not batched:
        rgb, mask = rgb[None], None if mask is None else mask[None]
    return rgb, mask


def _skip_masks(env: VectorEnv) -> None:
    """Switch off the sub-envs' mask rendering (their segmentation pass) for an encoder that needs no mask."""
    try:
        env.get_attr("render_mask")
    except AttributeError:  # not kitchen envs: nothing to switch off
        return
    env.set_attr("render_mask", False)


def _instruction_of(env: gym.Env, override: str | None) -> str:
    if override is not None:
        return override
    text = getattr(env.unwrapped, "instruction", None)
    if not isinstance(text, str):
        raise AttributeError("the env has no string `instruction` (env.unwrapped.instruction); pass instruction=")
    return text


class EncoderObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Kitchen Dict observation -> ``concat[image features, proprio?, text features?]`` (float32 vector).

    Args:
        env: the kitchen env (see the module docstring for its observation space).
        encoder: a contract-following encoder (``rclip_policy.encoders.contract``) or a registry / plug-in name.
        include_proprio: append the proprioception vector.
        include_text: append the instruction's text features.
        instruction: overrides ``env.unwrapped.instruction``.
    """

    def __init__(self, env: gym.Env, encoder: Any, *, include_proprio: bool = True,
                 include_text: bool = True, instruction: str | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, encoder=encoder if isinstance(encoder, str) else encoder.name,
                                                 include_proprio=include_proprio, include_text=include_text,
                                                 instruction=instruction)
        gym.ObservationWrapper.__init__(self, env)
        self.encoder = _encoder(encoder)
        self.include_text, self.include_proprio, self._instruction = include_text, include_proprio, instruction
        self._feat = StepFeaturizer(self.encoder, 1, include_text)
        proprio = check_kitchen_space(env.observation_space, need_mask=self._feat.needs_mask,
                                      need_proprio=include_proprio)
        self.observation_space = feature_space(self.encoder, proprio, include_text)
        if not self._feat.needs_mask and hasattr(env.unwrapped, "render_mask"):
            env.unwrapped.render_mask = False  # the mask is dropped here: skip its segmentation pass

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._feat.start([0], [_instruction_of(self.env, self._instruction)], *_frames(obs))
        return self.observation(obs), info

    def observation(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        image, text = self._feat.features([0], *_frames(observation))
        proprio = observation["proprio"] if self.include_proprio else None
        return _assemble(image, proprio, text, self.observation_space)[0]


class EncoderVectorObservation(VectorObservationWrapper):
    """Vector-env version of :class:`EncoderObservation`: one batched encoder pass per step.

    Instructions come from the sub-envs (``env.get_attr("instruction")``) at each (auto)reset, or from
    ``instructions`` (one string, or one per sub-env).
    """

    def __init__(self, env: VectorEnv, encoder: Any, *, include_proprio: bool = True,
                 include_text: bool = True, instructions: str | Sequence[str] | None = None) -> None:
        super().__init__(env)
        self.encoder = _encoder(encoder)
        self.include_text, self.include_proprio = include_text, include_proprio
        self._override = [instructions] * env.num_envs if isinstance(instructions, str) else instructions
        self._feat = StepFeaturizer(self.encoder, env.num_envs, include_text)
        proprio = check_kitchen_space(env.single_observation_space, need_mask=self._feat.needs_mask,
                                      need_proprio=include_proprio)
        self.single_observation_space = feature_space(self.encoder, proprio, include_text)
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)
        self._ended = np.zeros(env.num_envs, dtype=bool)
        if not self._feat.needs_mask:
            _skip_masks(env)

    def _instructions(self, idx: Sequence[int]) -> list[str]:
        if self._override is not None:
            return [self._override[i] for i in idx]
        texts = self.env.get_attr("instruction")
        return [texts[i] for i in idx]

    def _start(self, idx: np.ndarray, obs: dict[str, np.ndarray]) -> None:
        if len(idx):
            rgb, mask = _frames(obs, batched=True)
            self._feat.start(list(idx), self._instructions(list(idx)), rgb[idx], None if mask is None else mask[idx])

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        reset_mask = (options or {}).get("reset_mask")
        idx = np.flatnonzero(reset_mask) if reset_mask is not None else np.arange(self.num_envs)
        self._start(idx, obs)
        self._ended[idx] = False
        return self.observations(obs), info

    def step(self, actions: Any):
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        if self.env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP) == AutoresetMode.NEXT_STEP:
            self._start(np.flatnonzero(self._ended), obs)  # these sub-envs were reset by this step
        self._ended = np.logical_or(terminations, truncations)
        return self.observations(obs), rewards, terminations, truncations, infos

    def observations(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        image, text = self._feat.features(range(self.num_envs), *_frames(observations, batched=True))
        proprio = observations["proprio"] if self.include_proprio else None
        return _assemble(image, proprio, text, self.single_observation_space)
