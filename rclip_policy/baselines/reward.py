"""LIV's language-goal reward, as a pure function, a gymnasium wrapper, and a quality check on demos.

``R(o_t, o_t+1; l) = S(phi(o_t+1), psi(l)) - S(phi(o_t), psi(l))`` with ``S = cos / (1 - gamma)``: a
potential-based reward whose potential is the (scaled) text-frame similarity, so it sums to
``S(o_T, l) - S(o_0, l)`` over an episode when ``psi(l)`` is fixed.

Frame-dependent text encoders (Robotic-CLIP: the action token is built from two frames) have no single
``psi(l)``. ``LIVReward(text_mode="current")`` (default) encodes the text from (o_0, o_t+1) at each step and
scores both frames of the transition against that one embedding; ``text_mode="reset"`` encodes it once from
(o_0, o_0) at reset, which keeps the reward exactly potential-based but ignores progress in the text.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rclip_policy.baselines.liv import liv_similarity
from rclip_policy.encoders.featurize import StepFeaturizer
from rclip_policy.encoders.contract import declared

__all__ = [
    "liv_reward",
    "LIVReward",
    "similarity_curves",
    "reward_quality",
    "plot_similarity_curves",
]


def liv_reward(img_t: torch.Tensor, img_t1: torch.Tensor, text: torch.Tensor, gamma: float = 0.98) -> torch.Tensor:
    """LIV reward of transitions: ``S(img_t1, text) - S(img_t, text)``; (B, D) inputs (broadcasting) -> (B,)."""
    return liv_similarity(img_t1, text, gamma) - liv_similarity(img_t, text, gamma)


class LIVReward(gym.Wrapper):
    """Replace an env's reward by the LIV reward of its pixel observations towards its instruction.

    The env must emit ``Dict(pixels=(H, W, 3) uint8, mask=(H, W) uint8, ...)`` observations and expose the
    instruction at ``env.unwrapped.instruction``. The env's own reward moves to ``info["env_reward"]``; the
    LIV reward (before ``scale``) is also in ``info["liv_reward"]``. Observations pass through unchanged.

    Args:
        env: the pixel env.
        encoder: a ``FrozenEncoder`` (``encode_image``, ``encode_text``, ``encode_text_with_frames``,
            ``text_depends_on_frames``).
        head: optional ``LIVHead`` applied on top of the encoder's features.
        device: where the head runs and features are compared.
        gamma: LIV discount (sets the similarity scale ``1 / (1 - gamma)``).
        use_mask: pass the observation's mask to the image encoder (else None).
        text_mode: ``current`` or ``reset`` for frame-dependent text encoders (see the module docstring).
        scale: multiplies the reward returned to the agent (e.g. ``1 - gamma`` to bring it to cosine units).
    """

    def __init__(self, env: gym.Env, encoder: Any, head: torch.nn.Module | None = None,
                 device: torch.device | str = "cpu", gamma: float = 0.98, use_mask: bool = True,
                 text_mode: str = "current", scale: float = 1.0) -> None:
        if text_mode not in ("current", "reset"):
            raise ValueError(f"text_mode must be 'current' or 'reset', got {text_mode!r}")
        if not declared(encoder).text_in_image_space:
            raise ValueError(
                f"the LIV reward cos(image, instruction) needs text features in the image features' space; encoder "
                f"{getattr(encoder, 'name', encoder)!r} has text from {declared(encoder).text_source!r} (one-hot codes or "
                "another model's text tower have no image-text similarity)")
        super().__init__(env)
        self.encoder, self.head, self.device = encoder, head, torch.device(device)
        self.gamma, self.use_mask, self.text_mode, self.scale = gamma, use_mask, text_mode, scale
        self._feat = StepFeaturizer(encoder, 1)
        self._prev: torch.Tensor | None = None
        self._text: torch.Tensor | None = None

    def _frames(self, obs: dict) -> tuple[np.ndarray, np.ndarray | None]:
        rgb = np.asarray(obs["pixels"])[None]
        mask = np.asarray(obs["mask"])[None] if self.use_mask and "mask" in obs else None
        return rgb, mask

    def _headed(self, feat: torch.Tensor, which: str) -> torch.Tensor:
        feat = feat.float().to(self.device)
        return getattr(self.head, which)(feat) if self.head is not None else feat

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        obs, info = self.env.reset(**kwargs)
        with torch.inference_mode():
            frames = self._frames(obs)
            self._feat.start([0], [self.env.unwrapped.instruction], *frames)
            image, text = self._feat.features([0], *frames)
            self._prev, self._text = self._headed(image, "image"), self._headed(text, "text")
            info["liv_potential"] = float(liv_similarity(self._prev, self._text, self.gamma)[0])
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        if self._prev is None:
            raise RuntimeError("LIVReward.step called before reset")
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        with torch.inference_mode():
            frames = self._frames(obs)
            cur = self._headed(self._feat.image(*frames), "image")
            if self.text_mode == "current":
                self._text = self._headed(self._feat.text([0], *frames), "text")
            r = float(liv_reward(self._prev, cur, self._text, self.gamma)[0])
            info["liv_potential"] = float(liv_similarity(cur, self._text, self.gamma)[0])
        self._prev = cur
        info["env_reward"] = float(env_reward)
        info["liv_reward"] = r
        return obs, self.scale * r, terminated, truncated, info


def _episode_text(text_feats: np.ndarray | Sequence[np.ndarray], i: int) -> np.ndarray:
    tf = np.asarray(text_feats[i], dtype=np.float64)
    return tf[None] if tf.ndim == 1 else tf  # (1, D) broadcasts over frames; (T+1, D) pairs frame by frame


def similarity_curves(img_feats: Sequence[np.ndarray],
                      text_feats: np.ndarray | Sequence[np.ndarray]) -> list[np.ndarray]:
    """Per episode, cosine similarity of each frame to the instruction: list of (T+1,) arrays.

    Args:
        img_feats: per-episode (T+1, D) image features.
        text_feats: (N_ep, D), or per episode a (D,) vector or (T+1, D) frame-dependent text features.
    """
    if len(text_feats) != len(img_feats):
        raise ValueError(f"{len(text_feats)} text entries for {len(img_feats)} episodes")
    curves = []
    for i, img in enumerate(img_feats):
        img = np.asarray(img, dtype=np.float64)
        txt = _episode_text(text_feats, i)
        num = np.sum(img * txt, axis=-1)
        curves.append(num / (np.linalg.norm(img, axis=-1) * np.linalg.norm(txt, axis=-1)))
    return curves


def reward_quality(img_feats: Sequence[np.ndarray],
                   text_feats: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
    """Per-episode Spearman rho between text-frame similarity and time (1 = similarity rises monotonically).

    A constant similarity curve has no defined rank correlation and gives NaN.
    """
    # Imported here: scipy.stats takes ~1 s to import, and every pipeline process imports this module (through
    # rclip_policy.baselines) while only the reward report calls this function.
    from scipy import stats  # noqa: PLC0415

    rhos = []
    for curve in similarity_curves(img_feats, text_feats):
        with warnings.catch_warnings():  # constant curves: NaN is the documented answer, not a warning
            warnings.simplefilter("ignore", stats.ConstantInputWarning)
            rhos.append(float(stats.spearmanr(np.arange(len(curve)), curve).statistic))
    return np.asarray(rhos)


def plot_similarity_curves(curves: Sequence[np.ndarray], path: str | Path, labels: Sequence[str] | None = None,
                           title: str | None = None) -> Path:
    """Save text-frame similarity curves against normalised time (0 = first frame, 1 = last) as a PNG."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4))
    FigureCanvasAgg(fig)  # Agg canvas without pyplot, so no global backend switch
    ax = fig.add_subplot()
    for i, curve in enumerate(curves):
        x = np.linspace(0.0, 1.0, len(curve))
        ax.plot(x, curve, label=None if labels is None else labels[i], alpha=0.8)
    ax.set_xlabel("episode progress (t / T)")
    ax.set_ylabel("cos(image, instruction)")
    if title:
        ax.set_title(title)
    if labels is not None:
        ax.legend(fontsize="small")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path
