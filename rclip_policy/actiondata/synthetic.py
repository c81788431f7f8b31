"""Small synthetic datasets in each reader's published layout (tests and smoke runs; no real data needed).

Each video shows one coloured square (the named object) on a grey table moving the way its instruction says
("push the red block to the left": it moves left). ``bad=True`` adds the bad data the preprocessing job must
count and skip: an unreadable video (or frame / HDF5 file) and an instruction that names no object.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rclip_policy.common.errors import UnknownNameError

__all__ = ["SYNTHETIC_ACTIONS", "make_synthetic", "synthetic_frames", "LAYOUTS"]

COLOURS = {"red": (220, 40, 40), "blue": (40, 60, 220), "green": (40, 180, 60), "yellow": (230, 210, 40)}
# (instruction template, SSv2-style template, object noun, motion per frame (dy, dx) in pixels)
SYNTHETIC_ACTIONS = (
    ("push the {c} block to the left", "Pushing [something] from right to left", "block", (0, -4)),
    ("push the {c} block to the right", "Pushing [something] from left to right", "block", (0, 4)),
    ("lift the {c} cup", "Lifting [something] up", "cup", (-3, 0)),
    ("put the {c} bowl down", "Putting [something] down", "bowl", (3, 0)),
)
LAYOUTS = ("ssv2", "bridge", "roboset", "jsonl")
H, W, SIDE = 48, 64, 12


def synthetic_frames(i: int, n_frames: int, seed: int = 0) -> tuple[np.ndarray, str, str, str]:
    """Video ``i``: ((T, H, W, 3) uint8 frames, instruction, SSv2 template, object phrase)."""
    rng = np.random.default_rng([seed, i])
    text, template, noun, (dy, dx) = SYNTHETIC_ACTIONS[i % len(SYNTHETIC_ACTIONS)]
    colour = list(COLOURS)[(i // len(SYNTHETIC_ACTIONS)) % len(COLOURS)]
    y0 = int(rng.integers(H // 2 - 6, H // 2 + 2))
    x0 = int(rng.integers(W // 2 - 6, W // 2 + 2))
    frames = np.full((n_frames, H, W, 3), 128, dtype=np.uint8)
    for t in range(n_frames):
        y = int(np.clip(y0 + dy * t, 0, H - SIDE))
        x = int(np.clip(x0 + dx * t, 0, W - SIDE))
        frames[t, y:y + SIDE, x:x + SIDE] = COLOURS[colour]
    return frames, text.format(c=colour), template, f"{colour} {noun}"


def _write_video(path: Path, frames: np.ndarray, codec: str) -> None:
    import av  # noqa: PLC0415

    with av.open(str(path), "w") as out:
        stream = out.add_stream(codec, rate=12)
        stream.width, stream.height, stream.pix_fmt = frames.shape[2], frames.shape[1], "yuv420p"
        for f in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def _write_images(folder: Path, frames: np.ndarray, pattern: str) -> None:
    from PIL import Image  # noqa: PLC0415

    folder.mkdir(parents=True, exist_ok=True)
    for t, f in enumerate(frames):
        Image.fromarray(f).save(folder / pattern.format(t), quality=95)


def _ssv2(root: Path, n: int, t: int, seed: int, bad: bool) -> Path:
    (root / "20bn-something-something-v2").mkdir(parents=True, exist_ok=True)
    rows = []
    for i in range(n):
        frames, text, template, obj = synthetic_frames(i, t, seed)
        _write_video(root / "20bn-something-something-v2" / f"{1000 + i}.webm", frames, "libvpx")
        rows.append({"id": str(1000 + i), "label": text, "template": template, "placeholders": [obj]})
    if bad:
        (root / "20bn-something-something-v2" / "9998.webm").write_bytes(b"not a video")
        rows.append({"id": "9998", "label": "push the red block", "template": "Pushing [something]",
                     "placeholders": ["red block"]})
        frames, *_ = synthetic_frames(0, t, seed)
        _write_video(root / "20bn-something-something-v2" / "9999.webm", frames, "libvpx")
        rows.append({"id": "9999", "label": "Pretending to do something", "template": "Pretending to do something",
                     "placeholders": []})
    (root / "labels").mkdir(exist_ok=True)
    (root / "labels" / "train.json").write_text(json.dumps(rows))
    return root


def _bridge(root: Path, n: int, t: int, seed: int, bad: bool) -> Path:
    base = root / "rss" / "toykitchen" / "synthetic_task" / "00" / "2023-01-01_00-00-00" / "raw" / "traj_group0"
    for i in range(n):
        frames, text, *_ = synthetic_frames(i, t, seed)
        _write_images(base / f"traj{i}" / "images0", frames, "im_{}.jpg")
        (base / f"traj{i}" / "lang.txt").write_text(f"{text}\nconfidence: 1\n")
    if bad:
        _write_images(base / f"traj{n}" / "images0", synthetic_frames(0, t, seed)[0], "im_{}.jpg")
        (base / f"traj{n}" / "images0" / f"im_{t - 1}.jpg").write_bytes(b"broken jpeg")  # the last frame is always read
        (base / f"traj{n}" / "lang.txt").write_text("push the red block to the left\n")
        _write_images(base / f"traj{n + 1}" / "images0", synthetic_frames(0, t, seed)[0], "im_{}.jpg")
        (base / f"traj{n + 1}" / "lang.txt").write_text("open it\n")  # an action, no object
    return root


def _roboset(root: Path, n: int, t: int, seed: int, bad: bool) -> Path:
    import h5py  # noqa: PLC0415

    folder = root / "synthetic_kitchen" / "scene_1"
    folder.mkdir(parents=True, exist_ok=True)
    mapping = {}
    for a, (text, *_) in enumerate(SYNTHETIC_ACTIONS):
        idx = [i for i in range(n) if i % len(SYNTHETIC_ACTIONS) == a]
        if not idx:
            continue
        name = f"task{a}_scene_1_20230307-144708.h5"
        with h5py.File(folder / name, "w") as f:
            for trial, i in enumerate(idx):
                frames, instruction, *_ = synthetic_frames(i, t, seed)
                f.create_dataset(f"Trial{trial}/data/rgb_top", data=frames)
                mapping[f"task{a}_"] = instruction  # one colour per task file: the instruction of its videos
        if len({synthetic_frames(i, t, seed)[1] for i in idx}) > 1:
            raise ValueError("synthetic RoboSet: one instruction per task file; use n <= 4 x len(COLOURS)")
    if bad:
        (folder / "broken_scene_1_20230307-144708.h5").write_bytes(b"not hdf5")
    (root / "instructions.json").write_text(json.dumps(mapping))
    return root


def _jsonl(root: Path, n: int, t: int, seed: int, bad: bool) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    lines = []
    for i in range(n):
        frames, text, *_ = synthetic_frames(i, t, seed)
        if i % 2:
            _write_images(root / f"clip{i}", frames, "{:04d}.png")
            lines.append({"path": f"clip{i}", "instruction": text})
        else:
            _write_video(root / f"clip{i}.mp4", frames, "mpeg4")
            lines.append({"path": f"clip{i}.mp4", "instruction": text})
    if bad:
        lines.append({"path": "missing.mp4", "instruction": "lift the red cup"})
    (root / "manifest.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    return root / "manifest.jsonl"


def make_synthetic(layout: str, root: Path, n_videos: int = 4, n_frames: int = 6, seed: int = 0,
                   bad: bool = True) -> Path:
    """Write a synthetic dataset in ``layout`` under ``root`` -> the path to hand to its reader."""
    writers = {"ssv2": _ssv2, "bridge": _bridge, "roboset": _roboset, "jsonl": _jsonl}
    if layout not in writers:
        raise UnknownNameError(f"unknown layout {layout!r}; valid layouts: {', '.join(LAYOUTS)}")
    return writers[layout](Path(root), n_videos, n_frames, seed, bad)
