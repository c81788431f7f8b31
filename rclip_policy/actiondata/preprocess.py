"""The masking job: records -> query -> frames -> GroundingDINO + SAM masks -> tar shards (resumable, sharded).

Records (one dataset's, in the reader's stable order) are cut into shards of ``videos_per_shard``; shard k goes to
process ``k % world`` (``RANK`` / ``WORLD_SIZE`` from ``torchrun``, one GPU each; no process group is needed).
A shard whose manifest exists is skipped when it was made with the same settings and the same records, and refused
(naming what changed) when not, so a rerun after a crash or a preemption continues. Bad data never stops the job:
each skipped record is listed in its shard's manifest with its reason (``empty instruction``, ``no action word``,
``no object``, ``unreadable: ...``, ``empty mask ...``) and counted in ``manifest.json``, the folder's summary that
every process rewrites (atomically) when it finishes.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from tqdm.auto import tqdm

from rclip_policy.common.io import atomic_write_json
from rclip_policy.pretrain.loop import TrainingStateError, tag_changes

from .masking import GroundedSam, MaskerConfig
from .queries import query_report, record_query
from .records import FrameReadError, VideoRecord, read_frames
from .shards import ShardSample, done_shards, shard_name, write_shard

__all__ = ["PreprocessConfig", "ShardMismatchError", "process_record", "preprocess", "write_summary", "dist_rank"]

SHARD_FORMAT = 1


class ShardMismatchError(TrainingStateError):
    """An existing shard was made with other settings or records than this run's (the message names them)."""


@dataclass(frozen=True)
class PreprocessConfig:
    """Masking-job settings (all of them are in each shard's tag).

    Attributes:
        frames_per_video: frames kept per video, spread from first to last (the paper masks all; see
            :mod:`.records`).
        frame_size: stored frames and masks are resized straight to this square (as CLIP's preprocessing does).
        videos_per_shard: records per shard (~2.5 MB per video at the defaults: 256 -> ~0.6 GB shards).
        min_mask_frames: a video needs this many kept frames with a non-empty mask (frames without are dropped).
        tagger: query-extraction tagger ("auto", "rules", "spacy", "nltk").
        masker: GroundingDINO + SAM settings.
        models: what the masks were made with (recorded: e.g. the checkpoint folders' names).
    """

    frames_per_video: int = 8
    frame_size: int = 224
    videos_per_shard: int = 256
    min_mask_frames: int = 2
    tagger: str = "auto"
    masker: MaskerConfig = field(default_factory=MaskerConfig)
    models: str = ""

    def tag(self) -> dict[str, Any]:
        return {"format": SHARD_FORMAT, **asdict(self)}


def dist_rank() -> tuple[int, int]:
    """(rank, world size) from torchrun's environment; (0, 1) outside it."""
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


def _resize(frames: np.ndarray, masks: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    from PIL import Image  # noqa: PLC0415

    rgb = np.stack([np.asarray(Image.fromarray(f).resize((size, size), Image.BICUBIC)) for f in frames])
    m = np.stack([np.asarray(Image.fromarray(x.astype(np.uint8) * 255).resize((size, size), Image.NEAREST)) > 127
                  for x in masks])
    return rgb, m


def process_record(record: VideoRecord, masker: GroundedSam, cfg: PreprocessConfig
                   ) -> tuple[ShardSample | None, str | None]:
    """One record -> (sample, None) or (None, the reason it is skipped)."""
    if not record.instruction.strip():
        return None, "empty instruction"
    rq = record_query(record, cfg.tagger)
    if not rq.query.action_words:
        return None, "no action word"
    if not rq.objects:
        return None, "no object"
    try:
        frames, idx = read_frames(record, cfg.frames_per_video)
    except FrameReadError as e:
        return None, f"unreadable: {e}"
    masks = masker.masks(frames, rq.objects)
    frames, masks = _resize(frames, masks, cfg.frame_size)
    keep = [t for t in range(len(frames)) if masks[t].any()]
    if len(keep) < cfg.min_mask_frames:
        return None, f"empty mask ({len(keep)} of {len(frames)} frames have one; {cfg.min_mask_frames} needed)"
    meta = {"key": record.key, "dataset": record.dataset, "source": str(record.path),
            "instruction": record.instruction, "query": rq.to_dict(), "frame_indices": [idx[t] for t in keep]}
    return ShardSample(record.sample_key, frames[keep], masks[keep], meta), None


def _check_existing(man: dict[str, Any], k: int, tag: dict[str, Any], keys: list[str]) -> None:
    changes = tag_changes(man.get("tag", {}), tag)
    if man.get("records") != keys:
        changes.append(f"records of shard {k}: {len(man.get('records', []))} saved, {len(keys)} now, or different")
    if changes:
        raise ShardMismatchError(f"shard {shard_name(k)} was made with other settings or records: "
                                 f"{'; '.join(changes)}. Use another --out, or delete the folder to start over.")


def preprocess(records: Sequence[VideoRecord], masker: GroundedSam, cfg: PreprocessConfig, out: Path, *,
               rank: int = 0, world: int = 1, progress: bool = True) -> dict[str, Any]:
    """Make this process's shards under ``out`` (skipping finished ones); returns the folder's summary."""
    out = Path(out)
    tag = cfg.tag()
    n_shards = (len(records) + cfg.videos_per_shard - 1) // cfg.videos_per_shard
    done = done_shards(out)
    mine = [k for k in range(n_shards) if k % world == rank]
    bar = tqdm(total=sum(min(cfg.videos_per_shard, len(records) - k * cfg.videos_per_shard) for k in mine),
               desc=f"masks (rank {rank})", unit="video", disable=not progress)
    for k in mine:
        chunk = records[k * cfg.videos_per_shard:(k + 1) * cfg.videos_per_shard]
        keys = [r.sample_key for r in chunk]
        if k in done:
            _check_existing(done[k], k, tag, keys)
            bar.update(len(chunk))
            continue
        samples, skipped = [], []
        for r in chunk:
            sample, reason = process_record(r, masker, cfg)
            if sample is not None:
                samples.append(sample)
            else:
                skipped.append({"key": r.key, "dataset": r.dataset, "reason": reason})
            bar.update(1)
        write_shard(out, k, samples, {"tag": tag, "records": keys, "skipped": skipped})
    bar.close()
    return write_summary(out, records, cfg)


def _reason_kind(reason: str) -> str:
    return reason.split(":")[0].split(" (")[0]


def write_summary(out: Path, records: Sequence[VideoRecord], cfg: PreprocessConfig) -> dict[str, Any]:
    """``manifest.json``: shards done / expected, samples, frames, skip counts by reason, the query report."""
    done = done_shards(out)
    n_shards = (len(records) + cfg.videos_per_shard - 1) // cfg.videos_per_shard
    reasons = Counter(_reason_kind(s["reason"]) for m in done.values() for s in m["skipped"])
    summary = {
        "tag": cfg.tag(), "records": len(records), "shards_expected": n_shards, "shards_done": len(done),
        "complete": len(done) == n_shards,
        "samples": sum(len(m["samples"]) for m in done.values()),
        "frames": sum(s["n_frames"] for m in done.values() for s in m["samples"]),
        "skipped": sum(len(m["skipped"]) for m in done.values()), "skipped_by_reason": dict(reasons),
        "shards": [f"{shard_name(k)}.tar" for k in sorted(done)],
        "queries": query_report(records, cfg.tagger),
    }
    atomic_write_json(Path(out) / "manifest.json", summary)
    return summary


def read_summary(out: Path) -> dict[str, Any]:
    return json.loads((Path(out) / "manifest.json").read_text())
