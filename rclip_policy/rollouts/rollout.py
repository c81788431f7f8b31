"""Closed-loop evaluation of BC policies (and of the scripted expert) in the pixel kitchen.

Seeds: test episodes reset with ``EVAL_SEED_OFFSET + i`` (1_000_000 + i), the periodic validation during
training with ``VAL_SEED_OFFSET + i`` (2_000_000 + i), demonstrations with 0, 1, ... So best-checkpoint
selection never sees a test reset, and neither sees a demonstration's.

Features at test time are built exactly as for training: both go through
``rclip_policy.encoders.featurize`` (image features of the frame + mask; text of the instruction once per
episode, or per step from (first frame, current frame) for frame-dependent encoders (Robotic-CLIP)); then
``head.image`` / ``head.text`` and proprioception; the policy acts deterministically (``BCPolicy.act``: the mean action, clipped to [-1, 1]).

Speed: rendering (RGB ~60%, segmentation mask ~35%) costs 0.07-0.16 s per step on a small shared CPU and
dominates; physics is ~3 ms and a Mini encoder pass ~16 ms. :class:`KitchenEvaluator` therefore builds each
task's envs once (GL context + MuJoCo model: ~1-4 s and ~0.6 GB each) and reuses them for every evaluation,
skips rendering for agents that do not look at pixels (proprio BC, the expert: ~50x faster), and can step
``n_envs`` envs in lock-step so the encoder sees one batch per step (worth ~5% with the Mini encoders).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from tqdm.auto import tqdm

from rclip_policy.common.seeds import VAL_SEED_OFFSET, eval_seeds, val_seeds
from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization
from rclip_policy.envs.scenes import DEFAULT_SCENE, get_scene
from rclip_policy.envs.shifts import ShiftSet, as_shift_set
from rclip_policy.encoders.featurize import StepFeaturizer
from rclip_policy.encoders.contract import declared

__all__ = ["VAL_SEED_OFFSET", "eval_seeds", "val_seeds", "Agent", "FeatureAgent", "ExpertAgent", "RolloutResult",
           "KitchenEvaluator", "write_video"]

Obs = dict[str, np.ndarray]  # one kitchen observation: pixels, mask, proprio

class Agent(Protocol):
    """What :meth:`KitchenEvaluator.evaluate` drives: per-slot episode state, batched actions."""

    uses_pixels: bool
    uses_mask: bool

    def reset(self, envs: Sequence[KitchenPixelEnv], obs: Sequence[Obs], seeds: Sequence[int]) -> None:
        """New episodes in slots 0..k-1 with their first observations."""

    def act(self, slots: Sequence[int], obs: Sequence[Obs]) -> np.ndarray:
        """(len(slots), 9) actions for the still-running ``slots`` and their current observations."""


class FeatureAgent:
    """A BC policy over ``[head.image(image feats), head.text(text feats), proprio]`` (``BCDataset.inputs`` order).

    Args:
        policy: the BC policy (``BCPolicy``; ``act`` takes numpy features).
        encoder: the frozen encoder, or None for the proprio-only policy (no pixels needed then).
        head: the LIV head (``image`` / ``text`` methods), or None for raw features.
        device: where the head runs; encoder outputs are moved there.
    """

    def __init__(self, policy: Any, encoder: Any | None, head: torch.nn.Module | None = None,
                 device: torch.device | str = "cpu") -> None:
        self.policy, self.encoder, self.head, self.device = policy, encoder, head, torch.device(device)
        self.uses_pixels = encoder is not None
        self.uses_mask = encoder is not None and declared(encoder).needs_mask
        self._feat: StepFeaturizer | None = None

    def _head(self, x: torch.Tensor, which: str) -> torch.Tensor:
        x = x.float().to(self.device)
        return getattr(self.head, which)(x) if self.head is not None else x

    @torch.no_grad()
    def reset(self, envs: Sequence[KitchenPixelEnv], obs: Sequence[Obs], seeds: Sequence[int]) -> None:
        if self.encoder is None:
            return
        if self._feat is None or self._feat.n_slots < len(envs):  # kept across episodes: text cache stays warm
            self._feat = StepFeaturizer(self.encoder, len(envs))
        self._feat.start(range(len(envs)), [env.instruction for env in envs], *_frames(obs, self.uses_mask))

    @torch.no_grad()
    def features(self, slots: Sequence[int], obs: Sequence[Obs]) -> np.ndarray:
        """(len(slots), in_dim) policy inputs for the current observations."""
        proprio = _stack(obs, "proprio").astype(np.float32)
        if self.encoder is None:
            return proprio
        image, text = self._feat.features(slots, *_frames(obs, self.uses_mask))
        image, text = self._head(image, "image"), self._head(text, "text")
        return np.concatenate([image.cpu().numpy(), text.cpu().numpy(), proprio], axis=1).astype(np.float32)

    def act(self, slots: Sequence[int], obs: Sequence[Obs]) -> np.ndarray:
        return np.asarray(self.policy.act(self.features(slots, obs)), np.float32).reshape(len(slots), -1)


class ExpertAgent:
    """The scripted expert (privileged state), the ceiling row: ``make_expert(env, noise, seed, version)`` per
    episode (``version``: ``experts.versions``; None: the default)."""

    uses_pixels = False
    uses_mask = False

    def __init__(self, noise: float = 0.0, version: str | None = None) -> None:
        self.noise = float(noise)
        self.version = version
        self._experts: list[Any] = []

    def reset(self, envs: Sequence[KitchenPixelEnv], obs: Sequence[Obs], seeds: Sequence[int]) -> None:
        from rclip_policy.experts import DEFAULT_EXPERT, make_expert  # noqa: PLC0415 - IK code, for this row only

        version = self.version or DEFAULT_EXPERT
        self._experts = [make_expert(env, noise=self.noise, seed=seed, version=version)
                         for env, seed in zip(envs, seeds)]

    def act(self, slots: Sequence[int], obs: Sequence[Obs]) -> np.ndarray:
        return np.stack([self._experts[s].act() for s in slots]).astype(np.float32)


def _stack(obs: Sequence[Obs], key: str) -> np.ndarray:
    return np.stack([o[key] for o in obs])


def _frames(obs: Sequence[Obs], with_mask: bool) -> tuple[np.ndarray, np.ndarray | None]:
    return _stack(obs, "pixels"), (_stack(obs, "mask") if with_mask else None)


@dataclass
class RolloutResult:
    """Outcomes of one evaluation of an agent on one task.

    Attributes:
        task: task slug.
        seeds: the reset seeds, one per episode.
        successes: per episode, whether ``info["success"]`` was reached.
        lengths: per episode, the number of steps taken.
        seconds: wall time of the evaluation.
        video: path of the first episode's video, when one was asked for.
    """

    task: str
    seeds: list[int]
    successes: list[bool]
    lengths: list[int]
    seconds: float
    video: Path | None = None

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.successes)) if self.successes else float("nan")


def _mp4_plugin() -> str | None:
    """imageio's mp4 writer, if its backend is installed (asking imageio to guess probes every plugin)."""
    import importlib.util  # noqa: PLC0415

    if importlib.util.find_spec("imageio_ffmpeg") is not None:
        return "FFMPEG"
    return "pyav" if importlib.util.find_spec("av") is not None else None


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: int = 12) -> Path:
    """Write frames as mp4 when an ffmpeg/pyav backend is installed, else as a GIF (Pillow); returns the path."""
    import imageio.v3 as iio  # noqa: PLC0415

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stack = np.stack(frames).astype(np.uint8)
    plugin = _mp4_plugin() if path.suffix.lower() == ".mp4" else None
    if plugin is not None:
        # imageio's pyav writer hands PyAV codec=None unless told one; mpeg4 takes odd frame sizes (libx264 does not)
        iio.imwrite(path, stack, fps=fps, plugin=plugin, **({"codec": "mpeg4"} if plugin == "pyav" else {}))
        return path
    path = path.with_suffix(".gif")
    iio.imwrite(path, stack, duration=1000.0 / fps, loop=0, plugin="pillow")
    return path


class KitchenEvaluator:
    """Keeps one pool of kitchen envs per task alive across evaluations and rolls agents out in them.

    Agents with ``uses_pixels = False`` (proprio BC, the expert) run in envs that do not render (~50x faster),
    unless a video is asked for; agents with ``uses_mask = False`` in envs that skip the segmentation pass.

    Args:
        image_size: frame size (must match the demos' so features agree).
        camera: camera name.
        n_envs: envs stepped in lock-step per task (batched encoder passes); 1 = one episode at a time.
        horizon: episode length override (None: the task's horizon).
        randomization: the envs' reset randomisation (must match the demos' for a fair test).
        shift: an evaluation-time shift of every env (``envs.shifts``; a ``ShiftSet``, its text, or None).
        scene: the scene version drawn (``envs.scenes``; must match the demos').
    """

    def __init__(self, image_size: int = 128, camera: str = "default", n_envs: int = 1,
                 horizon: int | None = None, randomization: ResetRandomization = ResetRandomization(),
                 shift: ShiftSet | str | None = None, scene: str = DEFAULT_SCENE) -> None:
        self.image_size, self.camera, self.horizon = int(image_size), camera, horizon
        self.scene = get_scene(scene).name
        self.randomization = randomization
        self.shift = as_shift_set(shift)
        self.n_envs = max(1, int(n_envs))
        self._pools: dict[tuple[str, bool, bool], list[KitchenPixelEnv]] = {}

    def envs(self, task: str, n: int, render: bool = True, mask: bool = True) -> list[KitchenPixelEnv]:
        """The first ``n`` envs of the (task, render, mask) pool, building missing ones."""
        pool = self._pools.setdefault((task, render, mask), [])
        while len(pool) < n:
            pool.append(KitchenPixelEnv(task, image_size=self.image_size, camera=self.camera, horizon=self.horizon,
                                        randomization=self.randomization, render_observations=render,
                                        render_mask=mask, shift=self.shift, scene=self.scene))
        return pool[:n]

    def evaluate(self, agent: Agent, task: str, seeds: Sequence[int], video: str | Path | None = None,
                 progress: bool = False, desc: str | None = None) -> RolloutResult:
        """Roll ``agent`` out once per seed; episodes run ``n_envs`` at a time in lock-step."""
        t0 = time.perf_counter()
        seeds = [int(s) for s in seeds]
        render = bool(agent.uses_pixels or video is not None)
        successes, lengths, frames = [False] * len(seeds), [0] * len(seeds), []
        bar = tqdm(total=len(seeds), desc=desc or f"eval {task}", unit="ep", disable=not progress, leave=False)
        try:
            for lo in range(0, len(seeds), self.n_envs):
                chunk = seeds[lo:lo + self.n_envs]
                # Mask-free encoders skip the segmentation pass (~30 ms of a ~75 ms rendered step).
                envs = self.envs(task, len(chunk), render, bool(agent.uses_mask))
                record = frames if (video is not None and lo == 0) else None
                ok, steps = self._run_chunk(agent, envs, chunk, record)
                successes[lo:lo + len(chunk)], lengths[lo:lo + len(chunk)] = ok, steps
                bar.update(len(chunk))
        finally:
            bar.close()
        path = write_video(frames, video) if video is not None and frames else None
        return RolloutResult(task, seeds, successes, lengths, time.perf_counter() - t0, path)

    @staticmethod
    def _run_chunk(agent: Agent, envs: Sequence[KitchenPixelEnv], seeds: Sequence[int],
                   frames: list[np.ndarray] | None) -> tuple[list[bool], list[int]]:
        """Episodes ``seeds`` in ``envs`` (one each) until every one terminated or was truncated."""
        obs = [env.reset(seed=s)[0] for env, s in zip(envs, seeds)]
        agent.reset(envs, obs, seeds)
        if frames is not None:
            frames.append(obs[0]["pixels"])
        success, steps = [False] * len(envs), [0] * len(envs)
        active = list(range(len(envs)))
        while active:
            actions = agent.act(active, [obs[i] for i in active])
            still = []
            for i, action in zip(active, actions):
                obs[i], _, terminated, truncated, info = envs[i].step(action)
                steps[i] += 1
                success[i] = success[i] or bool(info["success"])
                if frames is not None and i == 0:
                    frames.append(obs[0]["pixels"])
                if not (terminated or truncated):
                    still.append(i)
            active = still
        return success, steps

    def close(self) -> None:
        """Close every env (GL contexts included)."""
        for pool in self._pools.values():
            for env in pool:
                env.close()
        self._pools.clear()

    def __enter__(self) -> KitchenEvaluator:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
