"""One action video (:class:`VideoRecord`): where its frames are, how they are read, and frame sampling.

A record's frames live in one of three containers (``VideoRecord.container``):

* ``"video"``: a video file (SSv2's ``.webm``, any format FFmpeg reads), decoded with PyAV;
* ``"frames"``: an ordered list of image files (BridgeData V2's ``images0/im_*.jpg``), read with Pillow;
* ``"h5"``: an ``(T, H, W, 3)`` uint8 dataset inside an HDF5 file (RoboSet's ``Trial<i>/data/rgb_top``), h5py.

Frame choice. Preprocessing keeps ``k`` frames per video, spread evenly from the first to the last
(:func:`stored_frame_indices`); every training step then draws two of them, ``t1 < t2``, afresh per video
(:func:`sample_pair`, seeded per (seed, epoch, video)), which is the paper's "two frames t1 < t2 of the same video"
over the kept frames. The paper masks every frame of every video; we keep ``k`` (default 8) to bound the disk.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["VideoRecord", "FrameReadError", "stored_frame_indices", "sample_pair", "read_frames", "CONTAINERS"]

CONTAINERS = ("video", "frames", "h5")


class FrameReadError(RuntimeError):
    """A record's frames cannot be read (missing or corrupt file, too few frames); the message says which."""


@dataclass(frozen=True)
class VideoRecord:
    """One video and its instruction.

    Attributes:
        key: unique id within its dataset (used, prefixed with the dataset, as the shard sample key).
        dataset: the reader's name ("ssv2", "bridge", "roboset", "jsonl").
        instruction: the language instruction (SSv2: the label with its placeholders filled in).
        container: "video", "frames" or "h5" (see the module docstring).
        path: the video file, the HDF5 file, or the frame folder.
        frames: the ordered image files ("frames" container only).
        h5_key: the dataset path inside the HDF5 file ("h5" only).
        objects: object phrases the dataset itself names (SSv2's placeholders; () when it names none there);
            None for datasets that name no objects (the tagger's are used).
    """

    key: str
    dataset: str
    instruction: str
    container: str
    path: Path
    frames: tuple[Path, ...] = ()
    h5_key: str = ""
    objects: tuple[str, ...] | None = None

    @property
    def sample_key(self) -> str:
        """The shard key: dataset + key with characters webdataset treats specially ('.', '/') replaced."""
        return f"{self.dataset}-{self.key}".replace(".", "_").replace("/", "_")


def stored_frame_indices(n_frames: int, k: int) -> list[int]:
    """``min(k, n)`` frame indices spread evenly over ``[0, n - 1]`` (first and last included when k >= 2)."""
    if n_frames < 1:
        return []
    k = min(k, n_frames)
    if k == 1:
        return [0]
    return sorted({int(round(i * (n_frames - 1) / (k - 1))) for i in range(k)})


def sample_pair(n: int, rng: np.random.Generator) -> tuple[int, int]:
    """Two positions ``t1 < t2`` drawn uniformly among ``n >= 2`` frames."""
    if n < 2:
        raise ValueError(f"a frame pair needs at least 2 frames, got {n}")
    t1, t2 = sorted(rng.choice(n, size=2, replace=False).tolist())
    return int(t1), int(t2)


def _decode_video(path: Path) -> list[np.ndarray]:
    import av  # noqa: PLC0415 - the `scale` extra

    try:
        with av.open(str(path)) as container:
            return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    except (av.error.FFmpegError, OSError, IndexError, ValueError) as e:  # IndexError: no video stream
        raise FrameReadError(f"{path}: cannot decode video ({type(e).__name__}: {e})") from e


def _read_images(paths: Sequence[Path]) -> list[np.ndarray]:
    from PIL import Image, UnidentifiedImageError  # noqa: PLC0415

    out = []
    for p in paths:
        try:
            with Image.open(p) as im:
                out.append(np.asarray(im.convert("RGB")))
        except (OSError, UnidentifiedImageError) as e:
            raise FrameReadError(f"{p}: cannot read frame ({type(e).__name__}: {e})") from e
    return out


def _open_h5(record: VideoRecord) -> tuple[Any, Any]:
    """(open h5py file, the record's frame dataset); the caller closes the file."""
    import h5py  # noqa: PLC0415

    try:
        f = h5py.File(record.path, "r")
        return f, f[record.h5_key]
    except (OSError, KeyError) as e:
        raise FrameReadError(f"{record.path}:{record.h5_key}: cannot read ({type(e).__name__}: {e})") from e


def read_frames(record: VideoRecord, k: int) -> tuple[np.ndarray, list[int]]:
    """The record's ``k`` stored frames (:func:`stored_frame_indices`) -> ((T, H, W, 3) uint8, their indices).

    Raises :class:`FrameReadError` for anything unreadable (the preprocessing job counts and skips it)."""
    if record.container == "video":  # decoded whole: SSv2 clips are a few seconds of 240p
        frames = _decode_video(record.path)
        idx = stored_frame_indices(len(frames), k)
        chosen = [frames[i] for i in idx]
    elif record.container == "frames":
        idx = stored_frame_indices(len(record.frames), k)
        chosen = _read_images([record.frames[i] for i in idx])
    elif record.container == "h5":
        f, ds = _open_h5(record)
        try:
            idx = stored_frame_indices(int(ds.shape[0]), k)
            chosen = [np.asarray(ds[i]) for i in idx]
        except (OSError, ValueError, IndexError) as e:  # a truncated file, a dataset that is not (T, H, W, 3)
            raise FrameReadError(f"{record.path}:{record.h5_key}: cannot read frames ({type(e).__name__}: {e})") from e
        finally:
            f.close()
    else:
        raise ValueError(f"unknown container {record.container!r}; valid: {', '.join(CONTAINERS)}")
    if len(chosen) < 2:
        raise FrameReadError(f"{record.path}: {len(chosen)} frame(s); a training pair needs at least 2")
    if len({c.shape for c in chosen}) != 1 or chosen[0].ndim != 3 or chosen[0].shape[-1] != 3:
        raise FrameReadError(f"{record.path}: frames are not all (H, W, 3) of one size")
    return np.stack(chosen).astype(np.uint8), idx
