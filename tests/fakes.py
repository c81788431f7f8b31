"""Test doubles shared by several test files: fake encoders (the encoder contract) and fake kitchen envs.

Encoders follow :mod:`rclip_policy.encoders.contract` (``check_encoder`` passes on each, see test_fakes.py):

- :class:`FakeEncoder`: deterministic colour/mask statistics through a seeded linear map; text from a seed per
  string. ``FakeEncoder(frame_text=True)`` is the frame-dependent variant (Robotic-CLIP-like: the text moves by
  half the image change between the two frames). Subclasses replace ``image_features`` / ``text_features`` /
  ``frame_text_features`` and keep the contract's bookkeeping (attributes, fingerprint, call counters).
- :class:`SceneStateEncoder`: features by construction for the encoder-build gates' synthetic scenes.

Envs have the kitchen env's interface (``Dict(pixels, mask, proprio)``, an ``instruction``, seeded, short
episodes) without MuJoCo: :class:`FakeKitchenEnv` (random frames) and :class:`FakePixelEnv` (a 1-d progress
rendered as a grey level).

Plain helpers of the encoder and pipeline tests: :data:`TINY` (the random RCLIP-Tiny weight spec), :data:`TEXTS`,
:func:`frames` (random frames and square masks), :func:`randomize_alpha`; :func:`episode` (a synthetic demo
episode), :func:`episode_features` (cached-feature episodes of :data:`FEATURE_DIM`), :func:`tiny_run_config`
(a ``KitchenRunConfig`` of a few steps under a tmp dir), :func:`fake_saved_run`; :func:`seeded_record` (a
hand-made run record on test seeds from :data:`EVAL0`, canonical or shifted, for the table tests);
:func:`experiment_module` (an ``experiments/`` script imported as a module, for its tests).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from gymnasium import spaces
from torch import nn

from rclip_policy.encoders.digest import state_digest

if TYPE_CHECKING:
    from rclip_policy.data.episodes import Episode
    from rclip_policy.rollouts.feature_cache import EpisodeFeatures
    from rclip_policy.eval.records import RunRecord
    from rclip_policy.pipeline import KitchenRunConfig

__all__ = ["committed_weights", "FakeEncoder", "SceneStateEncoder", "FakeKitchenEnv", "FakePixelEnv", "TINY", "TEXTS", "frames",
           "randomize_alpha", "FEATURE_DIM", "episode", "episode_features", "tiny_run_config", "fake_saved_run",
           "EVAL0", "seeded_record", "experiment_module"]


class FakeEncoder(nn.Module):
    """A deterministic, contract-complete stand-in for a ``FrozenEncoder`` (CPU, no weights to load).

    Attributes beyond the contract: ``image_calls`` (frames encoded), ``text_calls`` (``encode_text`` calls),
    ``masks`` (the ``mask`` argument of every ``encode_image`` call), ``seed`` (of the linear map: another seed
    is another encoder, with another fingerprint and state digest).
    """

    name = "fake"
    weights = "test"
    uses_mask = True
    has_text = True
    text_in_image_space = True  # a CLIP-like fake: its text shares the image space (declared, as the shipped ones)

    def __init__(self, frame_text: bool = False, seed: int = 0, embed_dim: int = 8) -> None:
        super().__init__()
        self.embed_dim = int(embed_dim)
        self.text_depends_on_frames = bool(frame_text)
        self.seed = seed
        with torch.random.fork_rng(devices=[]):  # seeded weights without disturbing the caller's RNG
            torch.manual_seed(seed)
            self.lin = nn.Linear(4, self.embed_dim)
        self.image_calls = 0
        self.text_calls = 0
        self.masks: list[Any] = []

    # -- contract bookkeeping ----------------------------------------------------------------------------
    @property
    def text_dim(self) -> int:
        return self.embed_dim

    @property
    def device(self) -> torch.device:
        return torch.device("cpu")

    @property
    def fingerprint(self) -> str:
        parts = {"class": type(self).__name__, "state": state_digest(self), "config": self.config()}
        return hashlib.sha1(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:16]

    def config(self) -> dict[str, Any]:
        """What, besides the weights, makes two fakes different encoders."""
        return {"seed": self.seed, "embed_dim": self.embed_dim, "frame_text": self.text_depends_on_frames,
                "preprocess": self.preprocess_config()}

    def preprocess_config(self) -> dict[str, Any]:
        return {"image_size": 16}

    # -- the contract's calls ----------------------------------------------------------------------------
    @torch.no_grad()
    def encode_image(self, rgb: Any, mask: Any = None) -> torch.Tensor:
        self.image_calls += len(rgb)
        self.masks.append(mask)
        return self.image_features(np.asarray(rgb), None if mask is None else np.asarray(mask))

    @torch.no_grad()
    def encode_text(self, texts: Sequence[str]) -> torch.Tensor:
        self.text_calls += 1
        return self.text_features(list(texts))

    @torch.no_grad()
    def encode_text_with_frames(self, texts: Sequence[str], rgb_a: Any, mask_a: Any, rgb_b: Any,
                                mask_b: Any) -> torch.Tensor:
        if not self.text_depends_on_frames:
            return self.encode_text(texts)
        return self.frame_text_features(list(texts), rgb_a, mask_a, rgb_b, mask_b)

    # -- the features (what subclasses replace) ----------------------------------------------------------
    def image_features(self, rgb: np.ndarray, mask: np.ndarray | None) -> torch.Tensor:
        """Per-frame colour means and mask coverage through the seeded map (unit vectors)."""
        x = torch.as_tensor(rgb, dtype=torch.float32).mean(dim=(1, 2)) / 255.0
        cover = np.zeros(len(rgb), np.float32) if mask is None else mask.reshape(len(mask), -1).mean(1)
        m = torch.as_tensor(cover, dtype=torch.float32)[:, None]
        return F.normalize(torch.tanh(self.lin(torch.cat([x, m], 1) * 4 - 2)), dim=-1)

    def text_features(self, texts: list[str]) -> torch.Tensor:
        """A unit vector per text, seeded by its characters."""
        gens = [torch.Generator().manual_seed(sum(map(ord, t))) for t in texts]
        return F.normalize(torch.stack([torch.randn(self.embed_dim, generator=g) for g in gens]), dim=-1)

    def frame_text_features(self, texts: list[str], rgb_a: Any, mask_a: Any, rgb_b: Any,
                            mask_b: Any) -> torch.Tensor:
        """The text moved by half the image change from frame a to frame b."""
        delta = self.encode_image(rgb_b, mask_b) - self.encode_image(rgb_a, mask_a)
        return F.normalize(self.text_features(texts) + 0.5 * delta, dim=-1)


class SceneStateEncoder(FakeEncoder):
    """Features by construction for the gates' synthetic scenes: one-hot of each object's state.

    ``rgb[:, 0, k, 0]`` holds object k's state and a mask whose first row covers only column k asks about
    object k; the text of a state caption (or of the naming prompt) is the matching one-hot.
    ``wrong_object`` flips that object's state (a gate must then fail on it).
    """

    def __init__(self, wrong_object: int | None = None) -> None:
        from rclip_policy.pretrain.objects import OBJECTS  # noqa: PLC0415 - only the gate tests need pretrain

        self.n_objects = len(OBJECTS)
        super().__init__(embed_dim=2 * self.n_objects)
        self.wrong = wrong_object

    def config(self) -> dict[str, Any]:
        return {**super().config(), "wrong_object": self.wrong}

    def _text(self, t: str) -> torch.Tensor:
        from rclip_policy.pretrain.gates import NAMING_PROMPT  # noqa: PLC0415
        from rclip_policy.pretrain.objects import OBJECTS  # noqa: PLC0415
        from rclip_policy.pretrain.scenes import state_caption  # noqa: PLC0415

        v = torch.zeros(self.embed_dim)
        for k in range(self.n_objects):
            if t == state_caption(k, True):
                v[2 * k] = 1
            elif t == state_caption(k, False):
                v[2 * k + 1] = 1
            elif t == NAMING_PROMPT.format(OBJECTS[k].name):
                v[2 * k] = 1
        return v

    def text_features(self, texts: list[str]) -> torch.Tensor:
        return torch.stack([self._text(t) for t in texts])

    def image_features(self, rgb: np.ndarray, mask: np.ndarray | None) -> torch.Tensor:
        k_obj = self.n_objects
        out = torch.zeros(len(rgb), self.embed_dim)
        for j in range(len(rgb)):
            covered = np.flatnonzero(mask[j][0, :k_obj]) if mask is not None else np.arange(k_obj)
            if len(covered) == 1:
                out[j, 2 * covered[0]] = 1
                continue
            for k in range(k_obj):
                on = bool(rgb[j, 0, k, 0]) != (k == self.wrong)
                out[j, 2 * k + (0 if on else 1)] = 1
        return F.normalize(out, dim=-1)


class FakeKitchenEnv(gym.Env):
    """The kitchen env's interface: Dict(pixels, mask, proprio), an ``instruction``, seeded, short episodes.

    Frames, masks (a random square) and proprioception are random draws from the env's seeded RNG; reward 0,
    never terminates, truncates after ``horizon`` steps. Subclasses replace ``_obs`` / ``_reset_state`` /
    ``_advance`` for other dynamics.
    """

    metadata = {"render_modes": []}

    def __init__(self, size: int = 24, horizon: int = 5, instruction: str = "open microwave",
                 proprio_bound: float = np.inf) -> None:
        self.size, self.horizon, self.instruction = size, horizon, instruction
        self.observation_space = spaces.Dict({
            "pixels": spaces.Box(0, 255, (size, size, 3), np.uint8),
            "mask": spaces.Box(0, 1, (size, size), np.uint8),
            # unbounded by default (feature wrappers must pass such bounds on); check_env warns on inf bounds
            "proprio": spaces.Box(-proprio_bound, proprio_bound, (9,), np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (9,), np.float32)
        self._t = 0

    def _obs(self) -> dict[str, np.ndarray]:
        pixels = self.np_random.integers(0, 256, (self.size, self.size, 3), dtype=np.uint8)
        mask = np.zeros((self.size, self.size), np.uint8)
        y, x = self.np_random.integers(0, self.size // 2, 2)
        mask[y:y + self.size // 3, x:x + self.size // 3] = 1
        proprio = self.np_random.normal(size=9).astype(np.float32)
        return {"pixels": pixels, "mask": mask, "proprio": proprio}

    def _reset_state(self) -> None:
        """Draw the episode's start state (after the RNG is seeded)."""

    def _advance(self, action: np.ndarray) -> float:
        """Apply ``action``; return the step's reward."""
        return 0.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._reset_state()
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        reward = self._advance(np.asarray(action))
        self._t += 1
        return self._obs(), reward, False, self._t >= self.horizon, {}


class FakePixelEnv(FakeKitchenEnv):
    """A 1-d 'progress' x in [0, 1] rendered as a uniform grey image of level round(255 x); reward x.

    Reset draws x from U(0, 0.3); a step adds 0.1 * mean(action). The mask covers the left half.
    """

    def __init__(self, size: int = 6, horizon: int = 4, instruction: str = "open microwave") -> None:
        super().__init__(size, horizon, instruction, proprio_bound=10.0)
        self.x = 0.0

    def _obs(self) -> dict[str, np.ndarray]:
        level = np.uint8(round(255 * self.x))
        mask = np.zeros((self.size, self.size), np.uint8)
        mask[:, : self.size // 2] = 1
        return {"pixels": np.full((self.size, self.size, 3), level, np.uint8), "mask": mask,
                "proprio": np.full(9, self.x, np.float32)}

    def _reset_state(self) -> None:
        self.x = float(self.np_random.uniform(0.0, 0.3))

    def _advance(self, action: np.ndarray) -> float:
        self.x = float(np.clip(self.x + 0.1 * float(np.mean(action)), 0.0, 1.0))
        return self.x


# ------------------------------------------------------------------------------------------- encoder helpers
TINY = "random:RCLIP-Tiny"
TEXTS = ["open microwave", "switch on light", "microwave"]


def frames(b: int = 3, h: int = 40, w: int = 48, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (b, h, w, 3), dtype=np.uint8)
    mask = np.zeros((b, h, w), np.uint8)
    for i in range(b):
        y, x = rng.integers(0, h // 2), rng.integers(0, w // 2)
        mask[i, y:y + h // 3, x:x + w // 3] = 1
    return rgb, mask


def randomize_alpha(encoder, seed: int = 1) -> None:
    with torch.no_grad():
        g = torch.Generator().manual_seed(seed)
        w = encoder.model.visual.conv1_alpha.weight
        w.copy_(torch.randn(w.shape, generator=g) * 0.05)


# ------------------------------------------------------------------------------------------ pipeline helpers
FEATURE_DIM = 8  # FakeEncoder's default embed_dim


def episode(seed: int, t: int = 5, size: int = 16, task: str = "switch_on_light") -> Episode:
    from rclip_policy.data.episodes import Episode  # noqa: PLC0415 - only the pipeline tests need it

    rng = np.random.default_rng(seed)
    return Episode(
        task=task, instruction="switch on light", seed=seed,
        rgb=rng.integers(0, 256, (t + 1, size, size, 3), dtype=np.uint8),
        mask=rng.integers(0, 2, (t + 1, size, size), dtype=np.uint8),
        proprio=rng.normal(size=(t + 1, 9)).astype(np.float32),
        actions=np.tanh(rng.normal(size=(t, 9))).astype(np.float32),
        rewards=np.zeros(t, np.float32), success=np.r_[np.zeros(t - 1, bool), [True]],
    )


def episode_features(n: int = 3, t: int = 8) -> list[EpisodeFeatures]:
    from rclip_policy.rollouts.feature_cache import EpisodeFeatures  # noqa: PLC0415

    rng = np.random.default_rng(0)

    def unit(rows: int) -> np.ndarray:
        x = rng.normal(size=(rows, FEATURE_DIM)).astype(np.float32)
        return x / np.linalg.norm(x, axis=1, keepdims=True)

    return [EpisodeFeatures("switch_on_light", "switch on light", i, unit(t + 1), unit(1),
                            rng.normal(size=(t + 1, 9)).astype(np.float32),
                            np.tanh(rng.normal(size=(t, 9))).astype(np.float32)) for i in range(n)]


def tiny_run_config(tmp_path: Path, **kw) -> KitchenRunConfig:
    from rclip_policy.pipeline import KitchenRunConfig  # noqa: PLC0415

    base = dict(encoder="proprio", tasks=("switch_on_light",), demos=2, episodes=2, val_episodes=1, steps=6,
                eval_every=3, liv_steps=3, image_size=32, horizon=3, out=tmp_path / "runs",
                data_dir=tmp_path / "demos", cache_dir=tmp_path / "cache")
    return KitchenRunConfig(**(base | kw))


def fake_saved_run(tmp_path: Path, monkeypatch, **kw):
    """(record, run folder) of a tiny BC run on the frame-dependent fake encoder (``tiny_run_config``, encoder
    name ``random``), with its saved policy; needs conftest's ``fake_demos``."""
    import rclip_policy.encoders as encoders  # noqa: PLC0415
    from rclip_policy.eval.records import record_path  # noqa: PLC0415
    from rclip_policy.pipeline import run_kitchen  # noqa: PLC0415

    monkeypatch.setattr(encoders, "build_target", lambda *a, **k: FakeEncoder(frame_text=True))
    (rec,) = run_kitchen(tiny_run_config(tmp_path, encoder="random", **kw), progress=False)
    return rec, record_path(tmp_path / "runs" / "records", rec.run_id).parent


# ------------------------------------------------------------------------------------------ record helpers
EVAL0 = 1_000_000  # the first test (reset) seed of a run


def seeded_record(encoder: str, seed: int, outcomes: Sequence[bool], task: str = "open_microwave", first: int = 0,
                  shift: str | None = None) -> RunRecord:
    """A hand-made record of run (encoder, task, training seed ``seed``) on test seeds ``EVAL0 + first`` onwards,
    one per outcome; with ``shift`` (its label) the run's shifted evaluation instead (same run id)."""
    from rclip_policy.eval.records import RunRecord  # noqa: PLC0415

    details: dict[str, Any] = {"test_seeds": [EVAL0 + first + i for i in range(len(outcomes))]}
    if shift is not None:
        details["shift"] = shift
    return RunRecord(encoder=encoder, task=task, seed=seed, config={"details": details}, commit="x", versions={},
                     outcomes=[bool(o) for o in outcomes], run_id=f"{encoder}-{task}-s{seed}")


# ------------------------------------------------------------------------------------------ experiment scripts
_EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


@contextmanager
def experiment_module(script: str, name: str) -> Iterator[ModuleType]:
    """``experiments/<script>`` imported as module ``name``, registered in ``sys.modules`` while in use (dataclasses
    look their module up) and removed afterwards."""
    spec = importlib.util.spec_from_file_location(name, _EXPERIMENTS / script)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(name, None)


def committed_weights(config: dict[str, Any]) -> str | None:
    """The weight spec that makes a committed record's run again: its ``shipped:<name>`` pinned to the build whose
    fingerprint it holds (``shipped:clip-mini@v2``; the weights folder holds a later build now), any other spec as
    it is. Skips the test where that build's files are only in git history and this is not a git checkout."""
    import pytest  # noqa: PLC0415

    from rclip_policy.common.errors import MissingWeightsError  # noqa: PLC0415
    from rclip_policy.encoders.versions import BUILDS  # noqa: PLC0415
    from rclip_policy.encoders.weights import weights_fingerprint  # noqa: PLC0415

    spec = config.get("weights")
    if not spec or not spec.startswith("shipped:") or "@" in spec:
        return spec
    for version in reversed(list(BUILDS)):  # the newest first: it is in the weights folder, the others in git
        try:
            if weights_fingerprint(f"{spec}@{version}") == config.get("weights_fingerprint"):
                return f"{spec}@{version}"
        except MissingWeightsError:
            pytest.skip(f"build {version}'s files are only in git history, and this is not a git checkout")
    raise AssertionError(f"no shipped build has the fingerprint {config.get('weights_fingerprint')} of {spec}")
