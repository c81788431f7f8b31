"""Encode demonstration episodes once per encoder and cache the frozen features on disk (``.npz``).

Encoding every frame of every demo is the most expensive offline step of a run (a ViT pass per frame, and for
Robotic-CLIP an adapter + text-tower pass per frame), and it does not depend on the training seed, the LIV head
or BC. So it is done once per (encoder, dataset) and reused by every later run.

Cache key: a SHA-1 over (cache format, encoder name, weight source, a digest of the encoder's ``state_dict``,
the dataset's identity (its ``rclip.json`` content), the encoder's preprocessing (input size, mean/std, ...),
the dataset's image size and the text mode). Any change of weights or data gives a new file; stale files are
never read. A corrupt file is recomputed with a warning.

Per episode (:class:`EpisodeFeatures`): image features (T+1, D); text features (T+1, D) for frame-dependent
encoders (row t from the episode's first frame and frame t, see :func:`frame_text`) else (1, D) (the
instruction alone); proprioception (T+1, 9); actions (T, 9). Features are the encoder's raw (L2-normalised)
outputs; the LIV head is applied later, so one cache serves every head.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
import warnings
import weakref
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from rclip_policy.data.episodes import Episode

__all__ = ["CACHE_FORMAT", "EpisodeFeatures", "CacheResult", "text_mode", "encoder_digest", "dataset_identity",
           "cache_key", "encode_episodes", "cached_features", "cached_dataset_features", "first_frame_state",
           "frame_text", "CacheWarning"]

CACHE_FORMAT = 1  # bump when the stored layout or the way features are computed changes
TEXT_INSTRUCTION = "instruction"  # text features from the instruction alone, (1, D) per episode
TEXT_FIRST_CURRENT = "frames:first,current"  # frame-dependent text from (first frame, frame t), (T+1, D)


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
_DIGESTS: "weakref.WeakKeyDictionary[torch.nn.Module, str]" = weakref.WeakKeyDictionary()


def text_mode(encoder: Any) -> str:
    """How the encoder's text features are computed (part of the cache key and of the stored layout)."""
    return TEXT_FIRST_CURRENT if getattr(encoder, "text_depends_on_frames", False) else TEXT_INSTRUCTION


def encoder_digest(encoder: torch.nn.Module) -> str:
    """SHA-1 over the encoder's ``state_dict`` (names, dtypes, shapes, bytes); computed once per encoder object.

    Frozen encoders never change after building, so memoising on the object is safe (and saves ~0.2 s of
    hashing ~70 MB per lookup).
    """
    if encoder in _DIGESTS:
        return _DIGESTS[encoder]
    h = hashlib.sha1()
    for name, tensor in sorted(encoder.state_dict().items()):
        t = tensor.detach().to("cpu").contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        # view as bytes: numpy has no bfloat16, and the raw bytes are what we want to compare anyway
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    _DIGESTS[encoder] = h.hexdigest()
    return _DIGESTS[encoder]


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


def cache_key(encoder: torch.nn.Module, dataset_id: str, image_size: int | None = None) -> str:
    """Content hash of everything the cached features depend on (see the module docstring)."""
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
    return hashlib.sha1(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


# ------------------------------------------------------------------------------------------------- encoding
def _to_numpy(x: Any) -> np.ndarray:
    return x.detach().float().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, np.float32)


def first_frame_state(encoder: Any, rgb: np.ndarray, mask: np.ndarray) -> Any:
    """What a frame-dependent encoder needs of the episodes' first frames ((B,H,W,3), (B,H,W)).

    Robotic-CLIP exposes the adapter output (``encode_frame_embedding``): computing it once per episode halves
    the adapter passes. Other frame-dependent encoders keep the frames themselves.
    """
    if hasattr(encoder, "encode_frame_embedding"):
        return encoder.encode_frame_embedding(rgb, mask)
    return (np.asarray(rgb), np.asarray(mask))


def frame_text(encoder: Any, texts: Sequence[str], first: Any, rgb: np.ndarray, mask: np.ndarray) -> torch.Tensor:
    """(B, D) text features of ``texts`` from each row's first-frame state (``first_frame_state``) and the
    current frames. Used both to cache demo features and in rollouts, so training and evaluation agree."""
    if hasattr(encoder, "encode_frame_embedding"):
        current = encoder.encode_frame_embedding(rgb, mask)
        return encoder.encode_text_with_frame_embeddings(list(texts), first, current)
    rgb_a, mask_a = first
    return encoder.encode_text_with_frames(list(texts), rgb_a, mask_a, rgb, mask)


def _rows(state: Any, n: int) -> Any:
    """The first-frame state of ONE episode repeated for ``n`` rows."""
    if isinstance(state, torch.Tensor):
        return state.expand(n, -1)
    rgb, mask = state
    return np.repeat(rgb, n, axis=0), np.repeat(mask, n, axis=0)


def _encode_one(encoder: Any, ep: Episode, batch_size: int, text_cache: dict[str, np.ndarray]) -> EpisodeFeatures:
    images, texts = [], []
    frame_dependent = text_mode(encoder) == TEXT_FIRST_CURRENT
    first = first_frame_state(encoder, ep.rgb[:1], ep.mask[:1]) if frame_dependent else None
    for lo in range(0, len(ep.rgb), batch_size):
        rgb, mask = ep.rgb[lo:lo + batch_size], ep.mask[lo:lo + batch_size]
        images.append(_to_numpy(encoder.encode_image(rgb, mask)))
        if frame_dependent:
            texts.append(_to_numpy(frame_text(encoder, [ep.instruction] * len(rgb), _rows(first, len(rgb)), rgb, mask)))
    if not frame_dependent:
        if ep.instruction not in text_cache:  # frame-free text: one pass per distinct instruction
            text_cache[ep.instruction] = _to_numpy(encoder.encode_text([ep.instruction]))
        texts = [text_cache[ep.instruction]]
    return EpisodeFeatures(ep.task, ep.instruction, int(ep.seed), np.concatenate(images).astype(np.float32),
                           np.concatenate(texts).astype(np.float32), np.asarray(ep.proprio, np.float32),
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
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp.npz")
    os.close(fd)
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    except BaseException:  # no half-written temp file left behind, whatever interrupted us
        Path(tmp).unlink(missing_ok=True)
        raise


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
                    batch_size: int = 64, progress: bool = False, label: str = "features") -> CacheResult:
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
    """
    t0 = time.perf_counter()
    key = cache_key(encoder, dataset_id, image_size)
    safe = "".join(c if c.isalnum() or c in "-_." else "-" for c in f"{getattr(encoder, 'name', 'enc')}-{label}")
    path = Path(cache_dir) / f"{safe}-{key[:16]}.npz"
    if path.exists():
        try:
            return CacheResult(_load(path, key), True, path, key, time.perf_counter() - t0)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, json.JSONDecodeError) as err:
            warnings.warn(f"feature cache {path} is unreadable ({type(err).__name__}: {err}); recomputing",
                          CacheWarning, stacklevel=2)
    eps = episodes() if callable(episodes) else episodes
    feats = encode_episodes(encoder, eps, batch_size, progress)
    _save(path, feats, key)
    return CacheResult(feats, False, path, key, time.perf_counter() - t0)


def cached_dataset_features(encoder: Any, dataset_dir: str | Path, cache_dir: str | Path, *,
                            batch_size: int = 64, progress: bool = False) -> CacheResult:
    """``cached_features`` for a demo dataset folder written by ``collect_demos`` (loaded only on a miss)."""
    from rclip_policy.data.demos import load_demos  # noqa: PLC0415 - pulls in minari only when needed

    dataset_dir = Path(dataset_dir)
    ident = dataset_identity(dataset_dir)
    image_size = json.loads(ident).get("config", {}).get("image_size")
    return cached_features(encoder, lambda: load_demos(dataset_dir), cache_dir, ident, image_size=image_size,
                           batch_size=batch_size, progress=progress, label=dataset_dir.name)
