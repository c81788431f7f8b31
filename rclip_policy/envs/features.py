"""Observation wrappers that turn kitchen pixels into frozen-encoder features (for SB3 / BC policies).

The wrapped env's observation must be ``Dict(pixels=Box(0,255,(H,W,3),uint8), mask=Box(0,1,(H,W),uint8),
proprio=Box(-inf,inf,(P,),float32))`` and its instruction ``env.unwrapped.instruction`` (a str). The new observation
is a flat ``Box(float32)`` (features in [-1, 1], proprio with the env's bounds)::

    concat[ image features (D) , proprio (P, optional) , text features (D, optional) ]

Text features are computed once per episode (at reset; cached per instruction string), except for encoders whose
text depends on frames (Robotic-CLIP): their text is recomputed every step from the episode's **first** frame (t1)
and the **current** frame (t2) with their masks; the first frame's adapter output is cached at reset.

:class:`EncoderVectorObservation` is the vector-env version: it encodes the whole batch of sub-env observations
in one forward pass per step (and handles gymnasium's NEXT_STEP autoreset: a sub-env that ended is reset inside
the following ``step``, whose observation then starts its new episode).
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorObservationWrapper
from gymnasium.vector.utils import batch_space

from rclip_policy.encoders.base import FrozenEncoder

__all__ = ["EncoderObservation", "EncoderVectorObservation", "feature_space", "check_kitchen_space"]


def _encoder(encoder: FrozenEncoder | str) -> FrozenEncoder:
    if isinstance(encoder, str):
        from rclip_policy.encoders import build_encoder

        return build_encoder(encoder)
    if not isinstance(encoder, FrozenEncoder):
        raise TypeError(f"encoder must be a FrozenEncoder or a registry name, got {type(encoder).__name__}")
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


def feature_space(encoder: FrozenEncoder, proprio: spaces.Box | None, include_text: bool) -> spaces.Box:
    """Box of ``concat[image features, proprio?, text features?]``; features are unit vectors, so in [-1, 1]."""
    unit = np.ones(encoder.embed_dim, np.float32)
    low, high = [-unit], [unit]
    if proprio is not None:
        low.append(proprio.low.astype(np.float32))
        high.append(proprio.high.astype(np.float32))
    if include_text:
        low.append(-unit)
        high.append(unit)
    return spaces.Box(np.concatenate(low), np.concatenate(high), dtype=np.float32)


def _assemble(image: torch.Tensor, proprio: Any, text: torch.Tensor | None) -> np.ndarray:
    """(N, D) image, (N, P) proprio or None, (N, D) text or None -> (N, size) float32 array."""
    parts = [image.clamp(-1.0, 1.0)]  # unit vectors; the clamp only absorbs float rounding (|x| = 1 + 1e-7)
    if proprio is not None:
        parts.append(torch.as_tensor(np.asarray(proprio, np.float32), device=image.device).reshape(len(image), -1))
    if text is not None:
        parts.append(text.clamp(-1.0, 1.0))
    return torch.cat(parts, dim=1).cpu().numpy().astype(np.float32)


class _TextFeatures:
    """Per-episode text features of a batch of slots (one slot per env), shared by both wrappers."""

    def __init__(self, encoder: FrozenEncoder, n: int) -> None:
        self.encoder = encoder
        self.instructions: list[str] = [""] * n
        self.cache: dict[str, torch.Tensor] = {}
        self.first_embed: torch.Tensor | None = None  # Robotic-CLIP: adapter output of each slot's first frame
        # Any other frame-dependent encoder: keep the first frames and call encode_text_with_frames.
        self.cached_adapter = hasattr(encoder, "encode_frame_embedding")
        self.first_frames: list[tuple[np.ndarray, np.ndarray | None]] = [(None, None)] * n  # type: ignore[list-item]

    def start(self, idx: Sequence[int], instructions: Sequence[str], pixels: np.ndarray, mask: np.ndarray | None):
        """New episodes in slots ``idx`` whose first observation is ``pixels``/``mask`` (rows = idx)."""
        for i, text in zip(idx, instructions):
            self.instructions[i] = text
        if self.encoder.text_depends_on_frames and not self.cached_adapter:
            for row, i in enumerate(idx):
                self.first_frames[i] = (pixels[row].copy(), None if mask is None else mask[row].copy())
        elif self.encoder.text_depends_on_frames:
            s = self.encoder.encode_frame_embedding(pixels, mask)
            if self.first_embed is None:
                self.first_embed = torch.zeros(len(self.instructions), s.shape[1], dtype=s.dtype, device=s.device)
            self.first_embed[list(idx)] = s
        else:
            missing = sorted({t for t in instructions if t not in self.cache})
            if missing:
                for t, f in zip(missing, self.encoder.encode_text(missing)):
                    self.cache[t] = f

    def features(self, pixels: np.ndarray, mask: np.ndarray | None) -> torch.Tensor:
        """(N, D) text features for the current observations of all slots."""
        if self.encoder.text_depends_on_frames and not self.cached_adapter:
            first_rgb = np.stack([f[0] for f in self.first_frames])
            first_mask = None if mask is None else np.stack([f[1] for f in self.first_frames])
            return self.encoder.encode_text_with_frames(self.instructions, first_rgb, first_mask, pixels, mask)
        if self.encoder.text_depends_on_frames:
            current = self.encoder.encode_frame_embedding(pixels, mask)
            return self.encoder.encode_text_with_frame_embeddings(self.instructions, self.first_embed, current)
        return torch.stack([self.cache[t] for t in self.instructions])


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
        encoder: a FrozenEncoder or a registry name (built with defaults).
        include_proprio: append the proprioception vector.
        include_text: append the instruction's text features.
        instruction: overrides ``env.unwrapped.instruction``.
    """

    def __init__(self, env: gym.Env, encoder: FrozenEncoder | str, *, include_proprio: bool = True,
                 include_text: bool = True, instruction: str | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, encoder=encoder if isinstance(encoder, str) else encoder.name,
                                                 include_proprio=include_proprio, include_text=include_text,
                                                 instruction=instruction)
        gym.ObservationWrapper.__init__(self, env)
        self.encoder = _encoder(encoder)
        self.include_text, self.include_proprio, self._instruction = include_text, include_proprio, instruction
        proprio = check_kitchen_space(env.observation_space, need_mask=True, need_proprio=include_proprio)
        self.observation_space = feature_space(self.encoder, proprio, include_text)
        self._text = _TextFeatures(self.encoder, 1)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if self.include_text:
            self._text.start([0], [_instruction_of(self.env, self._instruction)], obs["pixels"][None],
                             obs["mask"][None])
        return self.observation(obs), info

    def observation(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        pixels, mask = observation["pixels"][None], observation["mask"][None]
        text = self._text.features(pixels, mask) if self.include_text else None
        proprio = observation["proprio"] if self.include_proprio else None
        return _assemble(self.encoder.encode_image(pixels, mask), proprio, text)[0]


class EncoderVectorObservation(VectorObservationWrapper):
    """Vector-env version of :class:`EncoderObservation`: one batched encoder pass per step.

    Instructions come from the sub-envs (``env.get_attr("instruction")``) at each (auto)reset, or from
    ``instructions`` (one string, or one per sub-env).
    """

    def __init__(self, env: VectorEnv, encoder: FrozenEncoder | str, *, include_proprio: bool = True,
                 include_text: bool = True, instructions: str | Sequence[str] | None = None) -> None:
        super().__init__(env)
        self.encoder = _encoder(encoder)
        self.include_text, self.include_proprio = include_text, include_proprio
        self._override = [instructions] * env.num_envs if isinstance(instructions, str) else instructions
        proprio = check_kitchen_space(env.single_observation_space, need_mask=True, need_proprio=include_proprio)
        self.single_observation_space = feature_space(self.encoder, proprio, include_text)
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)
        self._text = _TextFeatures(self.encoder, env.num_envs)
        self._ended = np.zeros(env.num_envs, dtype=bool)

    def _instructions(self, idx: Sequence[int]) -> list[str]:
        if self._override is not None:
            return [self._override[i] for i in idx]
        texts = self.env.get_attr("instruction")
        return [texts[i] for i in idx]

    def _start(self, idx: np.ndarray, obs: dict[str, np.ndarray]) -> None:
        if self.include_text and len(idx):
            self._text.start(list(idx), self._instructions(list(idx)), obs["pixels"][idx], obs["mask"][idx])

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
        pixels, mask = observations["pixels"], observations["mask"]
        text = self._text.features(pixels, mask) if self.include_text else None
        proprio = observations["proprio"] if self.include_proprio else None
        return _assemble(self.encoder.encode_image(pixels, mask), proprio, text)
