"""Demonstration collection with the scripted experts, stored as local Minari datasets.

Collection is resumable: every finished episode is first written atomically to a staging file
(``<out>/.staging/<name>/seed_XXXXXXX.npz``; failed seeds leave a ``.failed`` marker), so an interrupted run
loses at most the episode in progress and a rerun continues where it stopped. When enough successful episodes
exist, they are packed into a Minari dataset (``minari.create_dataset_from_buffers``, hdf5, no JPEG encoding
so masks stay exact) with a ``rclip.json`` sidecar holding the instruction, seeds and collection settings.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
from tqdm.auto import tqdm

from rclip_policy.common.io import atomic_path
from rclip_policy.common.locks import entry_lock
from rclip_policy.common.seeds import EVAL_SEED_OFFSET  # noqa: F401 - re-exported
from rclip_policy.data.episodes import Episode
from rclip_policy.envs.kitchen import DEFAULT_MOUNT_SHIFT, KitchenPixelEnv, ResetRandomization
from rclip_policy.envs.scenes import DEFAULT_SCENE, get_scene
from rclip_policy.envs.tasks import get_task
from rclip_policy.experts.scripted import make_expert
from rclip_policy.experts.versions import DEFAULT_EXPERT, ORIGINAL_EXPERT, demo_expert, get_expert

__all__ = ["DemoConfig", "DatasetError", "collect_demos", "load_demos", "rollout_expert", "dataset_dir", "write_minari",
           "EVAL_SEED_OFFSET"]

# Evaluation episodes use seeds from here on, so they never share a reset with a demonstration.
META_FILE = "rclip.json"


class DatasetError(RuntimeError):
    """A dataset is missing, incomplete or corrupt."""


@dataclass(frozen=True)
class DemoConfig:
    """What to collect.

    Attributes:
        task: task slug.
        episodes: number of successful episodes to keep.
        noise: std of the Gaussian action noise of the expert (on all 9 action dims).
        image_size: square frame size in pixels.
        camera: camera name (see ``rclip_policy.envs.render.CAMERAS``).
        first_seed: reset seed of the first attempt; attempts use consecutive seeds.
        keep_failures: keep unsuccessful episodes too (default: successes only).
        max_attempts: give up after this many seeds (default: 2 x episodes + 10).
        mount_shift: half-width (m) of the reset shift of the robot's mount (``ResetRandomization.mount_xy``);
            named in the dataset name when it is not the default 0.04.
        expert: the scripted expert's version (``experts.versions``); named in the dataset name (``-expertv2``)
            and stored in its metadata when it changes the task's script (``demo_expert``), so the datasets (and
            the features cached from them) of different experts never mix while those collected before versions
            (and those of the tasks a version leaves as they were) keep their names.
        scene: the scene version the frames are rendered in (``envs.scenes``); named in the dataset name
            (``-scene-light-arm``) and stored in its metadata when not the default ``v1`` (the same physics, so the
            same actions and states, but other pixels: the feature caches split), which keeps the names and
            metadata of the datasets made before scene versions.
    """

    task: str
    episodes: int = 50
    noise: float = 0.1
    image_size: int = 128
    camera: str = "default"
    first_seed: int = 0
    keep_failures: bool = False
    max_attempts: int | None = None
    mount_shift: float = DEFAULT_MOUNT_SHIFT
    expert: str = DEFAULT_EXPERT
    scene: str = DEFAULT_SCENE

    def __post_init__(self) -> None:
        get_expert(self.expert)  # an unknown version fails here, listing the valid ones
        get_scene(self.scene)

    @property
    def name(self) -> str:
        """Minari dataset name (without namespace and version)."""
        # Minari names allow letters, digits, '_' and '-' only: noise in hundredths, mount shift in millimetres.
        noise = int(round(self.noise * 100))
        name = f"{self.task}-{self.camera}-{self.image_size}px-noise{noise:03d}-seed{self.first_seed}-n{self.episodes}"
        if self.mount_shift != DEFAULT_MOUNT_SHIFT:  # the default keeps the names of existing datasets
            name += f"-mount{int(round(self.mount_shift * 1000)):03d}mm"
        if self.demo_expert != ORIGINAL_EXPERT:  # the original keeps the names of the datasets made before versions
            name += f"-expert{self.demo_expert}"
        if self.scene != DEFAULT_SCENE:  # the default keeps the names of the datasets made before scene versions
            name += f"-scene-{self.scene}"
        return name

    @property
    def demo_expert(self) -> str:
        """The expert version these episodes depend on (``experts.versions.demo_expert``)."""
        return demo_expert(self.expert, [self.task])

    def meta_config(self) -> dict:
        """The settings stored in the dataset's metadata (which the feature cache's key hashes): the original
        expert's datasets store the same dict as before versions existed."""
        d = asdict(self)
        if self.demo_expert == ORIGINAL_EXPERT:
            del d["expert"]
        if self.scene == DEFAULT_SCENE:
            del d["scene"]
        return d

    def env(self, **kwargs) -> KitchenPixelEnv:
        """The kitchen env these demos are collected in."""
        return KitchenPixelEnv(self.task, image_size=self.image_size, camera=self.camera,
                               randomization=ResetRandomization.with_mount_shift(self.mount_shift),
                               scene=self.scene, **kwargs)

    @property
    def dataset_id(self) -> str:
        return f"rclip/{self.name}-v0"


def dataset_dir(cfg: DemoConfig, out: Path) -> Path:
    return Path(out) / "rclip" / f"{cfg.name}-v0"


@contextlib.contextmanager
def _minari_root(out: Path) -> Iterator[None]:
    # Minari locates datasets only through MINARI_DATASETS_PATH; point it at our folder for the call.
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(out).resolve())
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def rollout_expert(env: KitchenPixelEnv, seed: int, noise: float, expert_version: str = DEFAULT_EXPERT) -> Episode:
    """One expert episode (``expert_version``) from ``env.reset(seed=seed)`` until success or the horizon."""
    obs, _ = env.reset(seed=seed)
    expert = make_expert(env, noise=noise, seed=seed, version=expert_version)
    frames, masks, props, actions, rewards, success = [obs["pixels"]], [obs["mask"]], [obs["proprio"]], [], [], []
    for _ in range(env.horizon):
        action = expert.act()
        obs, reward, terminated, truncated, info = env.step(action)
        frames.append(obs["pixels"]), masks.append(obs["mask"]), props.append(obs["proprio"])
        actions.append(action), rewards.append(reward), success.append(info["success"])
        if terminated or truncated:
            break
    return Episode(
        task=env.task.slug, instruction=env.instruction, seed=seed, rgb=np.stack(frames), mask=np.stack(masks),
        proprio=np.stack(props).astype(np.float32), actions=np.stack(actions).astype(np.float32),
        rewards=np.asarray(rewards, np.float32), success=np.asarray(success, bool),
    )


def stage_paths(staging: Path, seed: int) -> tuple[Path, Path]:
    """The staging file of a kept episode of ``seed`` and the marker of a failed one."""
    return staging / f"seed_{seed:07d}.npz", staging / f"seed_{seed:07d}.failed"


def save_staged(path: Path, ep: Episode) -> None:
    with atomic_path(path, suffix=".npz") as tmp:  # np.savez appends .npz to names without it
        np.savez(tmp, rgb=ep.rgb, mask=ep.mask, proprio=ep.proprio, actions=ep.actions, rewards=ep.rewards,
                 success=ep.success)


_WORKER_ENVS: dict[DemoConfig, KitchenPixelEnv] = {}


def stage_seed(cfg: DemoConfig, staging: Path, seed: int) -> bool:
    """Roll out ``seed`` and stage it (``data.parallel``'s worker body; the env is kept for the next seed); True
    when the episode is kept."""
    env = _WORKER_ENVS.get(cfg) or _WORKER_ENVS.setdefault(cfg, cfg.env())
    ep = rollout_expert(env, seed, cfg.noise, cfg.expert)
    npz, failed = stage_paths(staging, seed)
    if ep.succeeded or cfg.keep_failures:
        save_staged(npz, ep)
        return True
    failed.touch()
    return False


def staged(cfg: DemoConfig, staging: Path, seed: int) -> bool | None:
    """Whether ``seed`` is staged as kept (True), as failed (False, unless failures are kept), or not (None)."""
    npz, failed = stage_paths(staging, seed)
    if npz.exists():
        return True
    return False if failed.exists() and not cfg.keep_failures else None


def _load_staged(path: Path, cfg: DemoConfig, seed: int) -> Episode:
    with np.load(path) as z:
        return Episode(cfg.task, get_task(cfg.task).instruction, seed, **{k: z[k] for k in z.files})


def _stage(cfg: DemoConfig, staging: Path, progress: bool) -> list[Episode]:
    """Collect (or reuse staged) episodes until ``cfg.episodes`` are kept."""
    staging.mkdir(parents=True, exist_ok=True)
    kept: list[Episode] = []
    attempts = cfg.max_attempts or 2 * cfg.episodes + 10
    env: KitchenPixelEnv | None = None
    bar = tqdm(total=cfg.episodes, desc=f"demos {cfg.task}", disable=not progress, unit="ep")
    try:
        for seed in range(cfg.first_seed, cfg.first_seed + attempts):
            if len(kept) >= cfg.episodes:
                break
            npz, failed = stage_paths(staging, seed)
            if npz.exists():
                ep = _load_staged(npz, cfg, seed)
            elif failed.exists() and not cfg.keep_failures:
                continue
            else:
                env = env or cfg.env()
                ep = rollout_expert(env, seed, cfg.noise, cfg.expert)
                if ep.succeeded or cfg.keep_failures:
                    save_staged(npz, ep)
                else:
                    failed.touch()
            if ep.succeeded or cfg.keep_failures:
                kept.append(ep)
                bar.update(1)
    finally:
        bar.close()
        if env is not None:
            env.close()
    if len(kept) < cfg.episodes:
        raise DatasetError(f"only {len(kept)} of {cfg.episodes} episodes succeeded in {attempts} attempts for {cfg.task}")
    return kept


def write_minari(cfg: DemoConfig, episodes: list[Episode], out: Path, seconds: float, name: str | None = None,
                 extra_meta: dict | None = None) -> Path:
    """Pack ``episodes`` (collected with ``cfg``) into the Minari dataset ``rclip/<name>-v0`` under ``out``
    (``name``: ``cfg.name``), with its ``rclip.json`` sidecar (``extra_meta`` added to it); returns its folder."""
    import minari  # noqa: PLC0415 - heavy import, only needed here
    from minari.data_collector import EpisodeBuffer  # noqa: PLC0415

    probe = cfg.env(render_observations=False)
    buffers = [
        EpisodeBuffer(
            id=i, seed=ep.seed, observations={"pixels": ep.rgb, "mask": ep.mask, "proprio": ep.proprio},
            actions=ep.actions, rewards=ep.rewards, terminations=ep.success.copy(),
            truncations=np.r_[np.zeros(ep.length - 1, bool), [not ep.succeeded]], infos={"success": ep.success},
        )
        for i, ep in enumerate(episodes)
    ]
    name = name or cfg.name
    target = Path(out) / "rclip" / f"{name}-v0"
    with _minari_root(out), warnings.catch_warnings():
        # Minari warns about metadata (author e-mail, code permalink, env spec) that a local dataset lacks.
        warnings.simplefilter("ignore", UserWarning)
        if target.exists():
            shutil.rmtree(target)
        minari.create_dataset_from_buffers(
            f"rclip/{name}-v0", buffers, observation_space=probe.observation_space, action_space=probe.action_space,
            algorithm_name=f"rclip scripted expert (noise {cfg.noise:g})" +
                           ("" if cfg.demo_expert == ORIGINAL_EXPERT else f", version {cfg.expert}"),
            author="rclip-bench",
            description=f"{get_task(cfg.task).instruction}: scripted-expert demonstrations", jpeg_encoding=False,
        )
    probe.close()
    meta = {
        "task": cfg.task, "instruction": get_task(cfg.task).instruction, "config": cfg.meta_config(),
        "seeds": [ep.seed for ep in episodes], "steps": [ep.length for ep in episodes], "collect_seconds": seconds,
    } | (extra_meta or {})
    (target / META_FILE).write_text(json.dumps(meta, indent=1))
    return target


def collect_demos(cfg: DemoConfig, out: Path | str = "data/demos", progress: bool = True, workers: int = 1) -> Path:
    """Collect ``cfg.episodes`` expert episodes (resuming staged ones) and return the Minari dataset folder;
    ``workers`` > 1 rolls them out in that many processes (``data.parallel``: the same dataset).

    Safe to call from several processes at once: one collects (holding the dataset's lock,
    ``common.locks.entry_lock``), the others wait and return the same folder."""
    get_task(cfg.task)  # unknown task -> error listing the valid ones, before any work
    out = Path(out)
    target = dataset_dir(cfg, out)
    if (target / META_FILE).exists():
        return target
    # One collector per dataset: a second process (a sweep worker) waits here, then finds the dataset made.
    with entry_lock(target, f"demos {cfg.name}"):
        if (target / META_FILE).exists():
            return target
        t0 = time.perf_counter()
        staging = out / ".staging" / cfg.name
        if workers > 1:
            from rclip_policy.data.parallel import prestage  # noqa: PLC0415 - process pools only when asked

            prestage(cfg, staging, workers, stage_seed, staged, progress)
        episodes = _stage(cfg, staging, progress and workers <= 1)
        path = write_minari(cfg, episodes, out, time.perf_counter() - t0)
        shutil.rmtree(staging, ignore_errors=True)
    return path


def load_demos(path: Path | str) -> list[Episode]:
    """Load a dataset folder written by ``collect_demos`` as typed episodes."""
    path = Path(path)
    meta_file = path / META_FILE
    if not meta_file.exists():
        raise DatasetError(f"{path} is not an rclip demo dataset (no {META_FILE}); create it with `rclip-bench demos`")
    try:
        meta = json.loads(meta_file.read_text())
        import minari  # noqa: PLC0415

        with _minari_root(path.parent.parent):
            ds = minari.load_dataset(f"rclip/{path.name}")
            episodes = [
                Episode(
                    meta["task"], meta["instruction"], int(seed),
                    rgb=e.observations["pixels"], mask=e.observations["mask"], proprio=e.observations["proprio"],
                    actions=e.actions.astype(np.float32), rewards=e.rewards.astype(np.float32),
                    success=np.asarray(e.infos["success"], bool)[-len(e.actions):],
                )
                for e, seed in zip(ds.iterate_episodes(), meta["seeds"])
            ]
            n_stored = ds.total_episodes
    except (OSError, KeyError, ValueError, json.JSONDecodeError) as err:
        raise DatasetError(f"dataset {path} is broken ({type(err).__name__}: {err}); delete it and collect again") from err
    if n_stored != len(meta["seeds"]):
        raise DatasetError(f"dataset {path} holds {n_stored} episodes, its metadata lists {len(meta['seeds'])}")
    return episodes
