"""Tar shards of preprocessed videos (webdataset layout) and the training-time index over them.

A shard ``shard-NNNNN.tar`` holds, per video, the members ``<key>.json`` (dataset, source, instruction, query,
the kept frames' indices in the video), ``<key>.fTT.jpg`` (the kept frames, ``frame_size`` square, JPEG q95) and
``<key>.mTT.png`` (their binary object masks, 0/255), written with ``webdataset.TarWriter``, so
``webdataset.WebDataset`` reads them too. Beside it, ``shard-NNNNN.json`` is the shard's manifest: the config
tag it was made with, the record keys it covers, per sample the byte offset and size of each member (so a
training step reads just the two frames it draws, without scanning the tar), and every skipped record with its
reason. The manifest is written last, atomically: a shard is done exactly when its manifest exists.

:class:`PairDataset` is the map-style training dataset over all shards of one or more folders: item
``(i, epoch)`` draws ``t1 < t2`` among sample i's kept frames with ``default_rng([seed, epoch, i])``.
"""

from __future__ import annotations

import io
import json
import tarfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from rclip_policy.common.io import atomic_path, atomic_write_json

from .records import sample_pair

__all__ = ["ShardSample", "write_shard", "shard_name", "done_shards", "ShardEntry", "load_index", "PairDataset",
           "decode_member"]


def shard_name(k: int) -> str:
    return f"shard-{k:05d}"


@dataclass
class ShardSample:
    """One preprocessed video: (T, S, S, 3) uint8 frames, (T, S, S) bool masks and its JSON metadata."""

    key: str
    frames: np.ndarray
    masks: np.ndarray
    meta: dict[str, Any]


def write_shard(folder: Path, k: int, samples: Sequence[ShardSample], manifest: dict[str, Any]) -> Path:
    """Write shard ``k`` (tar, then its manifest with member offsets); returns the manifest's path."""
    import webdataset as wds  # noqa: PLC0415 - the `scale` extra

    folder.mkdir(parents=True, exist_ok=True)
    tar = folder / f"{shard_name(k)}.tar"
    with atomic_path(tar, suffix=".tar") as tmp:
        with wds.TarWriter(str(tmp)) as sink:
            for s in samples:
                row: dict[str, Any] = {"__key__": s.key, "json": s.meta}
                for t in range(len(s.frames)):
                    row[f"f{t:02d}.jpg"] = s.frames[t]
                    row[f"m{t:02d}.png"] = s.masks[t].astype(np.uint8) * 255
                sink.write(row)
    members: dict[str, dict[str, list[int]]] = {}
    with tarfile.open(tar) as tf:  # headers only: the byte ranges a training step reads
        for m in tf.getmembers():
            key, _, ext = m.name.partition(".")
            members.setdefault(key, {})[ext] = [m.offset_data, m.size]
    manifest = {**manifest, "shard": tar.name,
                "samples": [{"key": s.key, "n_frames": len(s.frames), "instruction": s.meta["instruction"],
                             "dataset": s.meta["dataset"], "members": members[s.key]} for s in samples]}
    path = folder / f"{shard_name(k)}.json"
    atomic_write_json(path, manifest, indent=None)
    return path


def done_shards(folder: Path) -> dict[int, dict[str, Any]]:
    """The finished shards of a folder: index -> manifest."""
    out = {}
    for js in sorted(Path(folder).glob("shard-*.json")):
        if (js.with_suffix(".tar")).is_file():
            out[int(js.stem.split("-")[1])] = json.loads(js.read_text())
    return out


@dataclass(frozen=True)
class ShardEntry:
    """One training sample's place: its tar, the member byte ranges, frame count, instruction."""

    tar: str
    key: str
    n_frames: int
    instruction: str
    members: dict[str, tuple[int, int]]


def load_index(folders: Iterable[Path]) -> list[ShardEntry]:
    """Every sample of every finished shard under the folders (recursively), in a stable order."""
    entries = []
    for folder in folders:
        manifests = sorted(Path(folder).glob("**/shard-*.json"))
        if not manifests:
            raise FileNotFoundError(f"{folder}: no shard manifests (shard-*.json); run `rclip-bench actiondata "
                                    "masks` first")
        for js in manifests:
            man = json.loads(js.read_text())
            tar = str(js.with_suffix(".tar"))
            for s in man["samples"]:
                entries.append(ShardEntry(tar, s["key"], int(s["n_frames"]), s["instruction"],
                                          {k: (int(v[0]), int(v[1])) for k, v in s["members"].items()}))
    return entries


def decode_member(data: bytes) -> np.ndarray:
    from PIL import Image  # noqa: PLC0415

    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im)


class PairDataset:
    """Map-style dataset: ``ds[(i, epoch)]`` -> dict of a frame pair t1 < t2 of sample i, masks, instruction.

    Open file handles are kept per process (each DataLoader worker has its own)."""

    def __init__(self, entries: Sequence[ShardEntry], seed: int = 0) -> None:
        self.entries, self.seed = list(entries), seed
        self._files: dict[str, Any] = {}

    def __len__(self) -> int:
        return len(self.entries)

    def _read(self, e: ShardEntry, member: str) -> np.ndarray:
        f = self._files.get(e.tar)
        if f is None:
            f = self._files[e.tar] = open(e.tar, "rb")  # noqa: SIM115 - kept open across items
        offset, size = e.members[member]
        f.seek(offset)
        return decode_member(f.read(size))

    def __getitem__(self, item: tuple[int, int]) -> dict[str, Any]:
        i, epoch = item
        e = self.entries[i]
        t1, t2 = sample_pair(e.n_frames, np.random.default_rng([self.seed, epoch, i]))
        return {"rgb_t1": self._read(e, f"f{t1:02d}.jpg"), "mask_t1": self._read(e, f"m{t1:02d}.png") > 127,
                "rgb_t2": self._read(e, f"f{t2:02d}.jpg"), "mask_t2": self._read(e, f"m{t2:02d}.png") > 127,
                "instruction": e.instruction, "t": (t1, t2)}

    def __getstate__(self) -> dict[str, Any]:  # DataLoader workers: no open handles across fork/spawn
        return {**self.__dict__, "_files": {}}
