"""Encode demonstration episodes once per encoder and cache the frozen features on disk (``.npz``).

Encoding every frame of every demo is the most expensive offline step of a run (a ViT pass per frame, and for
Robotic-CLIP an adapter + text-tower pass per frame), and it does not depend on the training seed, the LIV head
or BC. So it is done once per (encoder, dataset) and reused by every later run.

Cache key: a SHA-1 over (cache format, encoder name, weight source, the encoder's ``fingerprint`` (weights +
preprocessing, from the encoder contract), the dataset's identity (its ``rclip.json`` content), the encoder's
preprocessing (input size, mean/std, ...), the dataset's image size and the text mode, and for augmented views
of the frames (``kitchen --augment``, ``data.views``) the views' spec; without views the key is what it always
was). Any change of weights or data gives a new file; stale files are never read. A corrupt file is recomputed
with a warning.

Per episode (:class:`EpisodeFeatures`): image features (T+1, D); text features (T+1, D) for frame-dependent
encoders (row t from the episode's first frame and frame t) else (1, D) (the instruction alone);
proprioception (T+1, 9); actions (T, 9). Rows come from :func:`rclip_policy.encoders.featurize.encode_episode`,
the rule the gymnasium wrappers, the evaluation agent and the LIV reward apply online. Features are the encoder's
raw outputs; the LIV head is applied later, so one cache serves every head.
"""

from __future__ import annotations

import json
import time
import warnings
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from rclip_policy.common.hashing import config_hash
from rclip_policy.common.io import atomic_path
from rclip_policy.common.locks import entry_lock
from rclip_policy.data.episodes import Episode
from rclip_policy.encoders.digest import state_digest
from rclip_policy.encoders.featurize import TEXT_FIRST_CURRENT, TEXT_INSTRUCTION, encode_episode, text_mode
from rclip_policy.encoders.contract import declared

__all__ = ["CACHE_FORMAT", "EpisodeFeatures", "CacheResult", "text_mode", "encoder_digest", "dataset_identity",
           "cache_key", "encode_episodes", "cached_features", "cached_dataset_features", "CacheWarning",
           "TEXT_INSTRUCTION", "TEXT_FIRST_CURRENT"]

# Bump when the stored layout or the way features are computed changes. 2: keyed on the encoder contract's
# fingerprint (weights + preprocessing) instead of a state-dict digest.
CACHE_FORMAT = 2


class CacheWarning(UserWarning):
    """A cache file could not be read and is being recomputed."""


@dataclass
class EpisodeFeatures:
    """Frozen-encoder features of one episode (raw encoder outputs, before any LIV head).

    Attributes:
        task: task slug.
        instruction: the language instruction.
        seed: the reset seed of the episode.
        image: (T+1, D) image features.
        text: (T+1, D) frame-dependent text features, or (1, D) instruction features.
        proprio: (T+1, 9) proprioception.
        actions: (T, 9) expert actions.
    """

    task: str
    instruction: str
    seed: int
    image: np.ndarray
    text: np.ndarray
    proprio: np.ndarray
    actions: np.ndarray

    @property
    def length(self) -> int:
        return len(self.actions)


@dataclass
class CacheResult:
    """What :func:`cached_features` returns.

    Attributes:
        features: one entry per episode, in the episodes' order.
        hit: True when the features were read from ``path``, False when they were computed (and written).
        path: the cache file.
        key: the full cache key (hex SHA-1).
        seconds: wall time of the call (loading or encoding).
    """

    features: list[EpisodeFeatures]
    hit: bool
    path: Path
    key: str
    seconds: float


# ------------------------------------------------------------------------------------------------ cache key
def encoder_digest(encoder: Any) -> str:
    """The encoder's contract ``fingerprint`` (weights + preprocessing); ``state_digest`` for modules without one."""
    fingerprint = getattr(encoder, "fingerprint", None)
    if fingerprint:
        return str(fingerprint)
    if isinstance(encoder, torch.nn.Module):
        return state_digest(encoder)
    raise ValueError(f"encoder {getattr(encoder, 'name', encoder)!r} has no fingerprint; the feature cache needs one "
                     "(see rclip_policy.encoders.contract)")


def dataset_identity(dataset_dir: str | Path) -> str:
    """The identity of a demo dataset: its ``rclip.json`` sidecar (task, config, seeds, lengths)."""
    meta = Path(dataset_dir) / "rclip.json"
    try:
        return json.dumps(json.loads(meta.read_text()), sort_keys=True)
    except (OSError, json.JSONDecodeError) as err:
        raise FileNotFoundError(f"{dataset_dir} has no readable rclip.json ({err}); is it a demo dataset?") from err


def _preprocess_config(encoder: Any) -> dict[str, Any]:
    fn = getattr(encoder, "preprocess_config", None)
    return fn() if callable(fn) else {"image_size": getattr(encoder, "image_size", None)}


def cache_key(encoder: Any, dataset_id: str, image_size: int | None = None,
              views: dict[str, Any] | None = None) -> str:
    """Content hash of everything the cached features depend on (see the module docstring); ``views``: the
    augmented views' spec (``DemoAugment.feature_identity()``), None for the frames as recorded."""
    parts = {
        "format": CACHE_FORMAT,
        "encoder": getattr(encoder, "name", type(encoder).__name__),
        "weights": str(getattr(encoder, "weights", "")),
        "state": encoder_digest(encoder),
        "dataset": dataset_id,
        "preprocess": _preprocess_config(encoder),
        "image_size": image_size,
        "text_mode": text_mode(encoder),
    }
    if views is not None:  # only then: the keys of the frames as recorded stay the ones already on disk
        parts["views"] = views
    return config_hash(parts, length=None, algorithm="sha1")


# ------------------------------------------------------------------------------------------------- encoding
def _encode_one(encoder: Any, ep: Episode, batch_size: int, text_cache: dict[str, np.ndarray]) -> EpisodeFeatures:
    image, text = encode_episode(encoder, ep.instruction, ep.rgb, ep.mask if declared(encoder).needs_mask else None,
                                 batch_size, text_cache)
    return EpisodeFeatures(ep.task, ep.instruction, int(ep.seed), image, text, np.asarray(ep.proprio, np.float32),
                           np.asarray(ep.actions, np.float32))


def encode_episodes(encoder: Any, episodes: Sequence[Episode], batch_size: int = 64,
                    progress: bool = False) -> list[EpisodeFeatures]:
    """Encode episodes with a frozen encoder, ``batch_size`` frames per forward pass (no caching)."""
    text_cache: dict[str, np.ndarray] = {}
    bar = tqdm(episodes, desc=f"encode {getattr(encoder, 'name', '')}", unit="ep", disable=not progress, leave=False)
    return [_encode_one(encoder, ep, batch_size, text_cache) for ep in bar]


# -------------------------------------------------------------------------------------------------- storage
def _save(path: Path, feats: Sequence[EpisodeFeatures], key: str) -> None:
    """Write all episodes as concatenated arrays + lengths, atomically (temp file + ``os.replace``)."""
    meta = {"key": key, "format": CACHE_FORMAT,
            "episodes": [{"task": f.task, "instruction": f.instruction, "seed": f.seed} for f in feats]}
    arrays = {
        "image": np.concatenate([f.image for f in feats]),
        "text": np.concatenate([f.text for f in feats]),
        "text_rows": np.array([len(f.text) for f in feats], np.int64),
        "proprio": np.concatenate([f.proprio for f in feats]),
        "actions": np.concatenate([f.actions for f in feats]),
        "lengths": np.array([f.length for f in feats], np.int64),
        "meta": np.array(json.dumps(meta)),
    }
    with atomic_path(path, suffix=".npz") as tmp:  # np.savez appends .npz to names without it
        np.savez(tmp, **arrays)


def _split(arr: np.ndarray, sizes: np.ndarray) -> list[np.ndarray]:
    return np.split(arr, np.cumsum(sizes)[:-1]) if len(sizes) else []


def _load(path: Path, key: str) -> list[EpisodeFeatures]:
    """Read a cache file; ValueError when its content does not match ``key`` or is inconsistent."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        if meta.get("key") != key or meta.get("format") != CACHE_FORMAT:
            raise ValueError("cache key mismatch")
        lengths, text_rows = z["lengths"], z["text_rows"]
        image, text = _split(z["image"], lengths + 1), _split(z["text"], text_rows)
        proprio, actions = _split(z["proprio"], lengths + 1), _split(z["actions"], lengths)
    eps = meta["episodes"]
    if not (len(eps) == len(lengths) == len(image) == len(text)):
        raise ValueError("cache file holds inconsistent episode counts")
    return [EpisodeFeatures(e["task"], e["instruction"], int(e["seed"]), i, t, p, a)
            for e, i, t, p, a in zip(eps, image, text, proprio, actions)]


def cached_features(encoder: Any, episodes: Sequence[Episode] | Callable[[], Sequence[Episode]],
                    cache_dir: str | Path, dataset_id: str, *, image_size: int | None = None,
                    batch_size: int = 64, progress: bool = False, label: str = "features",
                    views: dict[str, Any] | None = None) -> CacheResult:
    """Features of ``episodes`` from the cache, or encoded and cached.

    Args:
        encoder: a frozen encoder (``encode_image``, ``encode_text``, ``text_depends_on_frames``, ...).
        episodes: the episodes, or a zero-argument loader called only on a cache miss (so a hit never reads
            the frames).
        cache_dir: folder of the cache files.
        dataset_id: the identity of the episodes' dataset (``dataset_identity(dir)``, or any string that
            changes whenever the episodes do).
        image_size: the frames' size (part of the key).
        batch_size: frames per encoder pass.
        progress: show a progress bar while encoding.
        label: readable prefix of the file name (e.g. the dataset folder's name).
        views: when ``episodes`` are augmented views of the dataset's (``data.views.DemoViews``), their spec
            (``DemoAugment.feature_identity()``): part of the key.

    Safe to call from several processes at once: on a miss one encodes (holding the entry's lock,
    ``common.locks.entry_lock``) and the others wait and read its file (``hit`` True for them).
    """
    t0 = time.perf_counter()
    key = cache_key(encoder, dataset_id, image_size, views)
    safe = "".join(c if c.isalnum() or c in "-_." else "-" for c in f"{getattr(encoder, 'name', 'enc')}-{label}")
    path = Path(cache_dir) / f"{safe}-{key[:16]}.npz"
    seen = _stamp(path)
    feats = _read(path, key) if seen else None
    if feats is not None:  # a hit needs no lock (files are replaced atomically)
        return CacheResult(feats, True, path, key, time.perf_counter() - t0)
    with entry_lock(path, f"features {path.name}"):  # one encoder per entry; other processes wait, then read
        if _stamp(path) not in (None, seen):  # written while we waited
            feats = _read(path, key)
            if feats is not None:
                return CacheResult(feats, True, path, key, time.perf_counter() - t0)
        eps = episodes() if callable(episodes) else episodes
        feats = encode_episodes(encoder, eps, batch_size, progress)
        _save(path, feats, key)
    return CacheResult(feats, False, path, key, time.perf_counter() - t0)


def _stamp(path: Path) -> tuple[int, int, int] | None:
    """(inode, size, mtime) of a cache file, None when absent: tells whether another process rewrote it."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


def _read(path: Path, key: str) -> list[EpisodeFeatures] | None:
    """The cached features, or None (with a ``CacheWarning``) when the file is unreadable."""
    try:
        return _load(path, key)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, json.JSONDecodeError) as err:
        warnings.warn(f"feature cache {path} is unreadable ({type(err).__name__}: {err}); recomputing",
                      CacheWarning, stacklevel=3)
        return None


def cached_dataset_features(encoder: Any, dataset_dir: str | Path, cache_dir: str | Path, *,
                            batch_size: int = 64, progress: bool = False) -> CacheResult:
    """``cached_features`` for a demo dataset folder written by ``collect_demos`` (loaded only on a miss)."""
    from rclip_policy.data.demos import load_demos  # noqa: PLC0415 - pulls in minari only when needed

    dataset_dir = Path(dataset_dir)
    ident = dataset_identity(dataset_dir)
    image_size = json.loads(ident).get("config", {}).get("image_size")
    return cached_features(encoder, lambda: load_demos(dataset_dir), cache_dir, ident, image_size=image_size,
                           batch_size=batch_size, progress=progress, label=dataset_dir.name)
