"""Scores of sampled action sequences: the LIV potential (the protocol) and the oracle (the ceiling).

LIV's reward ``R(o_t, o_t+1; l) = S(phi(o_t+1), psi(l)) - S(phi(o_t), psi(l))``, ``S = cos / (1 - gamma)``, is
potential-based: along a sampled sequence from o_t its (undiscounted, trajopt's gamma 1) sum telescopes to
``S(o_end) - S(o_t)``. So only the LAST frame of each sample is rendered, and the K last frames of an iteration are
encoded in ONE batch. The text features ``psi(l)`` are fixed within a planning step: for frame-dependent text
(Robotic-CLIP) they come from (the episode's first frame, the current frame), as in BC
(``encoders.featurize.StepFeaturizer``), which keeps the identity exact within the step.

The oracle scores ``-(d(q_end) - d(q_t)) / (1 - gamma)`` with ``d`` the task's joint distance to its goal
(``TaskSpec.distance``), on the same scale as the LIV potential so one temperature serves both.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import torch

from rclip_policy.baselines.liv import liv_similarity
from rclip_policy.encoders.featurize import StepFeaturizer
from rclip_policy.encoders.contract import declared

__all__ = ["Scorer", "LIVScorer", "OracleScorer", "check_reward_encoder"]


class Scorer(Protocol):
    """What the planner's rollouts call: ``start`` (episode), ``begin`` (planning step), ``capture`` (a sample's
    final state), ``score`` (all captures of an iteration -> returns)."""

    needs_frames: bool

    def start(self, env: Any, obs: dict) -> None: ...

    def begin(self, env: Any, obs: dict) -> None: ...

    def capture(self, env: Any) -> Any: ...

    def score(self, captures: Sequence[Any]) -> np.ndarray: ...


def check_reward_encoder(encoder: Any) -> None:
    """``ValueError`` unless the encoder's text lives in its image space (the LIV reward is ``cos(image, text)``)."""
    if not declared(encoder).text_in_image_space:
        raise ValueError(
            f"the LIV planning reward cos(image, instruction) needs text features in the image features' space; "
            f"encoder {getattr(encoder, 'name', encoder)!r} has text from {declared(encoder).text_source!r} (image-only "
            "encoders, one-hot codes and another model's text tower have no image-text similarity). Plan with a "
            "CLIP-family encoder (clip, alpha, robotic, ...) or --reward oracle")


class LIVScorer:
    """The telescoped LIV potential of each sample's last frame, encoded in one batch.

    Args:
        encoder: a frozen encoder whose text is in its image space.
        head: the LIV head applied to image and text features (None: raw features, "pre-trained").
        device: where the head runs and features are compared.
        gamma: the LIV discount.
    """

    needs_frames = True

    def __init__(self, encoder: Any, head: torch.nn.Module | None, device: torch.device | str,
                 gamma: float = 0.98) -> None:
        check_reward_encoder(encoder)
        self.encoder, self.head, self.device, self.gamma = encoder, head, torch.device(device), gamma
        self.needs_mask = declared(encoder).needs_mask
        self._feat = StepFeaturizer(encoder, 1)
        self.text: torch.Tensor | None = None
        self.current = 0.0  # S(o_t) of the planning step's start frame

    def _frames(self, obs: dict) -> tuple[np.ndarray, np.ndarray | None]:
        return np.asarray(obs["pixels"])[None], np.asarray(obs["mask"])[None] if self.needs_mask else None

    def _headed(self, feat: torch.Tensor, which: str) -> torch.Tensor:
        feat = feat.float().to(self.device)
        return getattr(self.head, which)(feat) if self.head is not None else feat

    @torch.inference_mode()
    def potentials(self, rgb: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
        """``S(phi(o), psi(l))`` of (K, H, W, 3) frames against the step's text: (K,)."""
        image = self._headed(self._feat.image(rgb, mask), "image")
        return liv_similarity(image, self.text, self.gamma).double().cpu().numpy()

    def start(self, env: Any, obs: dict) -> None:
        self._feat.start([0], [env.instruction], *self._frames(obs))

    @torch.inference_mode()
    def begin(self, env: Any, obs: dict) -> None:
        rgb, mask = self._frames(obs)
        self.text = self._headed(self._feat.text([0], rgb, mask), "text")
        self.current = float(self.potentials(rgb, mask)[0])

    def capture(self, env: Any) -> tuple[np.ndarray, np.ndarray | None]:
        rgb = env.renderer.rgb(env.data)
        return rgb, env.renderer.mask(env.data, env._geoms) if self.needs_mask else None

    def score(self, captures: Sequence[tuple[np.ndarray, np.ndarray | None]]) -> np.ndarray:
        rgb = np.stack([c[0] for c in captures])
        mask = np.stack([c[1] for c in captures]) if self.needs_mask else None
        return self.potentials(rgb, mask) - self.current


class OracleScorer:
    """The privileged ceiling: the decrease of the task's joint distance to the goal, scaled by ``1/(1-gamma)``."""

    needs_frames = False

    def __init__(self, gamma: float = 0.98) -> None:
        self.scale = 1.0 / (1.0 - gamma)
        self.current = 0.0

    def start(self, env: Any, obs: dict) -> None:
        pass

    def begin(self, env: Any, obs: dict) -> None:
        self.current = env.task.distance(env.data.qpos)

    def capture(self, env: Any) -> float:
        return env.task.distance(env.data.qpos)

    def score(self, captures: Sequence[float]) -> np.ndarray:
        return -(np.asarray(captures, dtype=np.float64) - self.current) * self.scale
