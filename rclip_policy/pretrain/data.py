"""The pretraining data recipe of the shipped encoders: what is rendered, how much, with which seeds.

``render_pretraining_data(root, size)`` renders (or reuses, through the content-keyed cache) four datasets:
training scenes (randomised), held-out scenes (canonical kitchen: no appearance randomisation or camera jitter,
unseen seeds), training action clips and held-out clips (unseen seeds). ``size="smoke"`` renders a few of each
for tests and CI.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from rclip_policy.common.seeds import CLIP_SEED_OFFSET, HELDOUT_CLIP_SEED_OFFSET
from rclip_policy.envs.scenes import DEFAULT_SCENE
from rclip_policy.pretrain.cache import build_shards, dataset_folder
from rclip_policy.pretrain.clips import ClipRecipe, clip_shard_maker
from rclip_policy.pretrain.scenes import SceneRecipe, scene_shard_maker

__all__ = ["DataSize", "SIZES", "PretrainData", "render_pretraining_data", "pretraining_data_folders",
           "render_scenes", "recipe_key"]


@dataclass(frozen=True)
class DataSize:
    """Shard counts and sizes of one build size.

    Attributes:
        scene_shards / scenes_per_shard: training scenes.
        heldout_scene_shards / heldout_scenes_per_shard: canonical held-out scenes.
        clip_shards / clips_per_shard: training clips (cycling over the actions).
        heldout_clip_shards: held-out clip shards (same clips per shard).
        image_size: render size (encoders resize to their own input size).
    """

    scene_shards: int
    scenes_per_shard: int
    heldout_scene_shards: int
    heldout_scenes_per_shard: int
    clip_shards: int
    clips_per_shard: int
    heldout_clip_shards: int
    image_size: int = 128


SIZES: dict[str, DataSize] = {
    "full": DataSize(48, 125, 4, 100, 100, 6, 10),
    "smoke": DataSize(1, 12, 1, 8, 1, 6, 1, image_size=64),
}


@dataclass(frozen=True)
class PretrainData:
    """Folders of the four rendered datasets (each loadable with ``cache.load_shards``)."""

    scenes: Path
    heldout_scenes: Path
    clips: Path
    heldout_clips: Path


def recipe_key(recipe: SceneRecipe | ClipRecipe, meta: dict[str, Any]) -> dict[str, Any]:
    """The content key of a dataset rendered with ``recipe``: its fields and ``meta``, without the scene version
    when it is the default (``SceneRecipe.scene_version``), so the folders of earlier renders stay theirs."""
    key = asdict(recipe)
    for d in (key, key.get("scene")):  # a SceneRecipe's own field, or a ClipRecipe's scene's
        if isinstance(d, dict) and d.get("scene_version") == DEFAULT_SCENE:
            del d["scene_version"]
        if isinstance(d, dict) and d.get("texture") == 0.0:  # added with build v5: absent from older keys
            del d["texture"]
    return {**key, **meta}


def _render_job(kind: str, recipe: Any, meta: dict[str, Any], shards: int, per_shard: int, offset: int | None,
                root: Path, progress: bool) -> Path:
    """One dataset's ``build_shards`` (top level, so a worker process can run it from picklable arguments)."""
    maker = (scene_shard_maker(recipe, per_shard) if offset is None else clip_shard_maker(recipe, per_shard, offset))
    return build_shards(kind, recipe_key(recipe, meta), shards, maker, root, progress)


def _jobs(size: str, exclude: tuple[str, ...], camera_jitter: float, scene_version: str,
          texture: float = 0.0) -> dict[str, tuple]:
    """field -> (kind, recipe, extra key fields, shards, items per shard, clip seed offset or None)."""
    s = SIZES[size]
    scene = SceneRecipe(image_size=s.image_size, camera_jitter=camera_jitter, scene_version=scene_version,
                        texture=texture)
    # jitter unused: one held-out set for all
    canon = SceneRecipe(image_size=s.image_size, canonical=True, scene_version=scene_version)
    clips = ClipRecipe(scene=replace(scene, arm_noise=0.0), exclude=tuple(sorted(exclude)))
    # held-out clips cover every action, excluded ones included, and no surface recolouring (Gate 3 stays comparable
    # across builds)
    heldout_clips = replace(clips, exclude=(), scene=replace(clips.scene, texture=0.0))
    return {
        "heldout_scenes": ("scenes-heldout", canon, {"n": s.heldout_scenes_per_shard, "seed": 2},
                           s.heldout_scene_shards, s.heldout_scenes_per_shard, None),
        "scenes": ("scenes", scene, {"n": s.scenes_per_shard, "seed": 1}, s.scene_shards, s.scenes_per_shard, None),
        "heldout_clips": ("clips-heldout", heldout_clips,
                          {"n": s.clips_per_shard, "seed": 4, "offset": HELDOUT_CLIP_SEED_OFFSET},
                          s.heldout_clip_shards, s.clips_per_shard, HELDOUT_CLIP_SEED_OFFSET),
        "clips": ("clips", clips, {"n": s.clips_per_shard, "seed": 3, "offset": CLIP_SEED_OFFSET},
                  s.clip_shards, s.clips_per_shard, CLIP_SEED_OFFSET),
    }


def pretraining_data_folders(root: Path | str, size: str = "full", exclude: tuple[str, ...] = (),
                             camera_jitter: float = 0.0, scene: str = DEFAULT_SCENE,
                             texture: float = 0.0) -> PretrainData:
    """The folders :func:`render_pretraining_data` renders into (or reuses), without rendering anything."""
    jobs = _jobs(size, exclude, camera_jitter, scene, texture)
    return PretrainData(**{k: dataset_folder(root, kind, recipe_key(recipe, meta))
                           for k, (kind, recipe, meta, *_) in jobs.items()})


def render_pretraining_data(root: Path | str, size: str = "full", exclude: tuple[str, ...] = (), progress: bool = True,
                            workers: int = 1, camera_jitter: float = 0.0, scene: str = DEFAULT_SCENE,
                            texture: float = 0.0) -> PretrainData:
    """Render (or reuse) the pretraining data; ``exclude`` leaves tasks' clips out (zero-shot check);
    ``camera_jitter`` is ``SceneRecipe.camera_jitter`` of the training scenes and clips; the shipped build's is 0
    (the benchmark's fixed camera; ``BuildConfig.camera_jitter`` says why). The held-out scenes are canonical
    whatever it is. ``scene``: the scene version all four datasets are drawn in (``envs.scenes``). ``texture``:
    ``SceneRecipe.texture`` of the training scenes and clips (0: none, builds v1-v4; v5: 0.3).

    ``workers`` > 1 renders the four datasets in that many processes (each dataset's shards are seeded by
    their index, so the result is the same): 2 workers took the full size from ~11 to ~6 min on 2 cores.
    """
    root = Path(root)
    jobs = _jobs(size, exclude, camera_jitter, scene, texture)
    if workers <= 1:
        folders = {k: _render_job(*job, root, progress) for k, job in jobs.items()}
    else:
        # forkserver: GL contexts and torch threads must not be inherited through fork
        ctx = multiprocessing.get_context("forkserver")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = {k: pool.submit(_render_job, *job, root, progress) for k, job in jobs.items()}
            folders = {k: f.result() for k, f in futures.items()}
    return PretrainData(**folders)


def render_scenes(kind: str, recipe: SceneRecipe, per_shard: int, shards: int, seed: int, root: Path | str,
                  progress: bool = True) -> Path:
    """Render (or reuse) one scene dataset under the build's key scheme, so that the build's own datasets are found
    by their kind, recipe and seed (e.g. ``"scenes-heldout"``, the canonical recipe, seed 2)."""
    return _render_job(kind, recipe, {"n": per_shard, "seed": seed}, shards, per_shard, None, Path(root), progress)
