"""Content-keyed, resumable shards of rendered data.

A dataset is ``<root>/<kind>-<key>/shard_XXXXX.npz`` plus ``manifest.json``; the key is a hash of the recipe
(everything that changes the data, including ``DATA_VERSION``). Shard ``i`` is generated from its own RNG
(``seed``, ``i``), so a resumed generation produces the same bytes as an uninterrupted one. Shards are written
atomically; a rerun skips the ones that exist.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import numpy as np
from tqdm.auto import tqdm

from rclip_policy.common.hashing import config_hash
from rclip_policy.common.io import atomic_path, atomic_write_text

__all__ = ["DATA_VERSION", "content_key", "dataset_folder", "build_shards", "load_shards"]

DATA_VERSION = 3  # bump when the generators change what they render (2: no MSAA/skybox; 3: material-colour fix)


def content_key(recipe: dict[str, Any]) -> str:
    """12 hex digits of SHA-1 over the recipe (with ``DATA_VERSION``) as sorted JSON, with ``json.dumps``' default
    separators (``compact=False``): the keys of the stored datasets, and with them the shipped checkpoints' build
    tags, were made that way."""
    return config_hash({"version": DATA_VERSION, **recipe}, length=12, algorithm="sha1", compact=False)


def dataset_folder(root: str | Path, kind: str, recipe: dict[str, Any]) -> Path:
    """Where :func:`build_shards` keeps the dataset of ``kind`` and ``recipe`` (nothing is rendered)."""
    return Path(root) / f"{kind}-{content_key(recipe)}"


def build_shards(
    kind: str,
    recipe: dict[str, Any],
    num_shards: int,
    make_shard: Callable[[np.random.Generator, int], dict[str, np.ndarray]],
    root: Path,
    progress: bool = True,
) -> Path:
    """Generate the missing shards of a dataset; returns its folder."""
    folder = dataset_folder(root, kind, recipe)
    manifest = {"kind": kind, "recipe": recipe, "num_shards": num_shards}
    atomic_write_text(folder / "manifest.json", json.dumps(manifest, indent=1, default=str))
    todo = [i for i in range(num_shards) if not (folder / f"shard_{i:05d}.npz").exists()]
    seed = int(recipe.get("seed", 0))
    for i in tqdm(todo, desc=f"render {kind}", disable=not progress, unit="shard"):
        arrays = make_shard(np.random.default_rng([seed, i]), i)
        with atomic_path(folder / f"shard_{i:05d}.npz", suffix=".npz") as tmp:
            np.savez(tmp, **arrays)
    return folder


def load_shards(folder: Path) -> dict[str, np.ndarray]:
    """Concatenate every shard's arrays (shards must all exist)."""
    folder = Path(folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    parts: dict[str, list[np.ndarray]] = {}
    for i in range(manifest["num_shards"]):
        path = folder / f"shard_{i:05d}.npz"
        if not path.exists():
            raise FileNotFoundError(f"{path} is missing: rerun the generation to resume it")
        with np.load(path, allow_pickle=False) as z:
            for k in z.files:
                parts.setdefault(k, []).append(z[k])
    return {k: np.concatenate(v) for k, v in parts.items()}
