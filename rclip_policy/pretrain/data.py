"""The pretraining data recipe of the shipped encoders: what is rendered, how much, with which seeds.

``render_pretraining_data(root, size)`` renders (or reuses, through the content-keyed cache) four datasets:
training scenes (randomised), held-out scenes (canonical kitchen: no appearance randomisation or camera jitter,
unseen seeds), training action clips and held-out clips (unseen seeds). ``size="smoke"`` renders a few of each
for tests and CI.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path

from rclip_policy.pretrain.cache import build_shards
from rclip_policy.pretrain.clips import CLIP_SEED_OFFSET, ClipRecipe, clip_shard_maker
from rclip_policy.pretrain.scenes import SceneRecipe, scene_shard_maker

__all__ = ["DataSize", "SIZES", "PretrainData", "render_pretraining_data"]

HELDOUT_CLIP_SEED_OFFSET = 3_500_000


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


def render_pretraining_data(root: Path | str, size: str = "full", exclude: tuple[str, ...] = (), progress: bool = True) -> PretrainData:
    """Render (or reuse) the pretraining data; ``exclude`` leaves tasks' clips out (zero-shot check)."""
    s, root = SIZES[size], Path(root)
    scene = SceneRecipe(image_size=s.image_size)
    canon = replace(scene, canonical=True)
    clips = ClipRecipe(scene=replace(scene, arm_noise=0.0), exclude=tuple(sorted(exclude)))
    heldout_clips = replace(clips, exclude=())  # held-out clips cover every action, excluded ones included
    return PretrainData(
        scenes=build_shards("scenes", {**asdict(scene), "n": s.scenes_per_shard, "seed": 1}, s.scene_shards,
                            scene_shard_maker(scene, s.scenes_per_shard), root, progress),
        heldout_scenes=build_shards("scenes-heldout", {**asdict(canon), "n": s.heldout_scenes_per_shard, "seed": 2},
                                    s.heldout_scene_shards, scene_shard_maker(canon, s.heldout_scenes_per_shard), root, progress),
        clips=build_shards("clips", {**asdict(clips), "n": s.clips_per_shard, "seed": 3, "offset": CLIP_SEED_OFFSET},
                           s.clip_shards, clip_shard_maker(clips, s.clips_per_shard, CLIP_SEED_OFFSET), root, progress),
        heldout_clips=build_shards("clips-heldout", {**asdict(heldout_clips), "n": s.clips_per_shard, "seed": 4, "offset": HELDOUT_CLIP_SEED_OFFSET},
                                   s.heldout_clip_shards, clip_shard_maker(heldout_clips, s.clips_per_shard, HELDOUT_CLIP_SEED_OFFSET), root, progress),
    )
