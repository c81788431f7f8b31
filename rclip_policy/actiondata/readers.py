"""Dataset readers: each turns a dataset root in its published layout into :class:`VideoRecord` rows.

=========  ==============================================================================================
``ssv2``   Something-Something V2 as distributed: a folder of ``<id>.webm`` videos
           (``20bn-something-something-v2/`` or ``videos/``) and the label JSON of the split
           (``labels/train.json`` / ``labels/validation.json``, or the older
           ``something-something-v2-<split>.json``): a list of ``{"id", "label", "template",
           "placeholders"}``. The instruction is ``label`` (the template with its placeholders filled in;
           filled in here when only template + placeholders are given); the placeholders are the objects.
``bridge`` BridgeData V2 raw: ``<...>/raw/traj_group<g>/traj<t>/`` folders holding ``images<cam>/im_<i>.jpg``
           and ``lang.txt`` (first line: the instruction; the dataset's own numpy conversion reads it the
           same way). A trajectory without ``lang.txt`` gets an empty instruction (skipped later, counted).
``roboset`` RoboSet HDF5 trajectory files: ``<task>/.../<name>.h5`` with groups ``Trial<i>`` holding
           ``data/rgb_<camera>`` (T, H, W, 3). RoboSet stores no instruction in the file: the published RLDS
           conversion maps path substrings to instructions (``path2instruct``), which ``instructions``
           (a ``{substring: instruction}`` JSON) supplies; without it the file stem's words are used.
``jsonl``  a manifest for anything else: one ``{"path", "instruction"[, "key", "objects"]}`` per line,
           ``path`` (relative to the manifest's folder) a video file or a folder of frame images.
=========  ==============================================================================================
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Callable, Iterator

from rclip_policy.common.errors import UnknownNameError

from .records import VideoRecord

__all__ = ["READERS", "read_dataset", "read_ssv2", "read_bridge", "read_roboset", "read_jsonl", "fill_template",
           "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
VIDEO_SUFFIXES = (".webm", ".mp4", ".avi", ".mkv", ".mov")


def fill_template(template: str, placeholders: list[str]) -> str:
    """SSv2: "Putting [something] into [something]" + ["pen", "cup"] -> "Putting pen into cup"."""
    it = iter(placeholders)
    return re.sub(r"\[[^\]]*\]", lambda m: next(it, m.group(0).strip("[]")), template)


def _numeric_sorted(paths: list[Path]) -> list[Path]:
    """Frame files in their numeric order (im_2 before im_10)."""
    return sorted(paths, key=lambda p: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)])


def _ssv2_labels(root: Path, split: str) -> Path:
    names = {"train": ("train",), "validation": ("validation", "val"), "test": ("test",)}.get(split, (split,))
    for n in names:
        for cand in (root / "labels" / f"{n}.json", root / f"something-something-v2-{n}.json",
                     root / "labels" / f"something-something-v2-{n}.json"):
            if cand.is_file():
                return cand
    raise FileNotFoundError(f"{root}: no SSv2 label file for split {split!r} (labels/{split}.json or "
                            f"something-something-v2-{split}.json)")


def read_ssv2(root: Path, split: str = "train", **_: object) -> Iterator[VideoRecord]:
    """Something-Something V2 (see the module docstring)."""
    root = Path(root)
    videos = next((d for d in (root / "20bn-something-something-v2", root / "videos") if d.is_dir()), root)
    for row in json.loads(_ssv2_labels(root, split).read_text()):
        vid = str(row["id"])
        placeholders = [str(p) for p in row.get("placeholders", [])]
        label = row.get("label") or fill_template(str(row.get("template", "")), placeholders)
        path = next((videos / f"{vid}{s}" for s in VIDEO_SUFFIXES if (videos / f"{vid}{s}").is_file()),
                    videos / f"{vid}.webm")  # a missing video is reported when it is read
        yield VideoRecord(vid, "ssv2", str(label), "video", path, objects=tuple(placeholders))


def read_bridge(root: Path, camera: int = 0, **_: object) -> Iterator[VideoRecord]:
    """BridgeData V2 raw trajectory folders (see the module docstring)."""
    root = Path(root)
    for traj in sorted(root.glob("**/raw/traj_group*/traj*")):
        if not traj.is_dir():
            continue
        lang = traj / "lang.txt"
        text = lang.read_text().splitlines()[0].strip() if lang.is_file() and lang.read_text().strip() else ""
        frames = _numeric_sorted([p for p in (traj / f"images{camera}").glob("im_*") if p.suffix in IMAGE_SUFFIXES])
        yield VideoRecord(str(traj.relative_to(root)), "bridge", text, "frames", traj, frames=tuple(frames))


def _roboset_instruction(path: Path, mapping: dict[str, str]) -> str:
    for key, text in mapping.items():  # first match wins, like the RLDS conversion's path2instruct
        if key in str(path):
            return text
    words = re.sub(r"\d{8}-\d{6}|scene_\d+|_\d+$", " ", path.stem).replace("_", " ").split()
    return " ".join(words)


def read_roboset(root: Path, camera: str = "top", instructions: Path | None = None, **_: object
                 ) -> Iterator[VideoRecord]:
    """RoboSet HDF5 files, one record per ``Trial<i>`` (see the module docstring)."""
    import h5py  # noqa: PLC0415

    root = Path(root)
    mapping = json.loads(Path(instructions).read_text()) if instructions else {}
    for path in sorted(root.glob("**/*.h5")):
        try:
            with h5py.File(path, "r") as f:
                trials = sorted((k for k in f.keys() if k.startswith("Trial")), key=lambda k: int(k[5:] or 0))
        except OSError:  # an unreadable file becomes one record whose read fails (counted, with the reason)
            trials = ["Trial0"]
        text = _roboset_instruction(path.relative_to(root), mapping)
        for trial in trials:
            yield VideoRecord(f"{path.relative_to(root).with_suffix('')}/{trial}", "roboset", text, "h5", path,
                              h5_key=f"{trial}/data/rgb_{camera}")


def read_jsonl(root: Path, **_: object) -> Iterator[VideoRecord]:
    """A JSONL manifest (``root`` is the file, or a folder holding ``manifest.jsonl``)."""
    manifest = Path(root) if Path(root).is_file() else Path(root) / "manifest.jsonl"
    for n, line in enumerate(manifest.read_text().splitlines()):
        if not line.strip():
            continue
        row = json.loads(line)
        path = (manifest.parent / row["path"]).resolve()
        key = str(row.get("key", n))
        objects = tuple(row["objects"]) if "objects" in row else None
        if path.is_dir():
            frames = _numeric_sorted([p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES])
            yield VideoRecord(key, "jsonl", str(row["instruction"]), "frames", path, frames=tuple(frames),
                              objects=objects)
        else:
            yield VideoRecord(key, "jsonl", str(row["instruction"]), "video", path, objects=objects)


READERS: dict[str, Callable[..., Iterator[VideoRecord]]] = {
    "ssv2": read_ssv2, "bridge": read_bridge, "roboset": read_roboset, "jsonl": read_jsonl,
}


def read_dataset(name: str, root: Path, **options: object) -> list[VideoRecord]:
    """All records of a dataset, in a stable order; unknown names list the valid ones."""
    if name not in READERS:
        raise UnknownNameError(f"unknown dataset layout {name!r}; valid layouts: {', '.join(READERS)}")
    if not Path(root).exists():
        raise FileNotFoundError(f"dataset root {root} does not exist")
    return list(READERS[name](Path(root), **options))
