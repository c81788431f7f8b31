"""Stable hashes: of JSON-able configs (the one way run ids, cache keys, fingerprints and build tags are derived)
and of files (checkpoint integrity)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import MISSING, fields, is_dataclass
from pathlib import Path
from typing import Any

__all__ = ["stable_json", "config_hash", "file_sha256", "identity_fields"]


def stable_json(obj: Any, compact: bool = True) -> str:
    """Canonical JSON (sorted keys; non-JSON values through ``str``): equal configs, equal strings.

    ``compact=False`` keeps ``json.dumps``' default ``", "`` / ``": "`` separators, which the keys written before
    this module existed (pretraining data folders, shipped build tags, fingerprints) were hashed with.
    """
    separators = (",", ":") if compact else (", ", ": ")
    return json.dumps(obj, sort_keys=True, separators=separators, default=str)


def config_hash(obj: Any, length: int | None = 10, algorithm: str = "sha256", compact: bool = True) -> str:
    """Hex digest of ``stable_json(obj, compact)`` (key order does not matter), cut to ``length`` (None: all).

    ``algorithm`` and ``compact`` exist so that keys already stored (run ids: sha256 compact; pretraining data and
    checkpoint names: sha1 with default separators) keep their values; new keys use the defaults.
    """
    digest = hashlib.new(algorithm, stable_json(obj, compact).encode()).hexdigest()
    return digest if length is None else digest[:length]


def identity_fields(cfg: Any) -> dict[str, Any]:
    """The part of a config dataclass that a run id hashes, JSON-able (tuples as lists, nested configs alike).

    The class names its identity in two class attributes: ``IDENTITY`` (fields always hashed: those the stored
    run ids were made with) and ``NOT_IDENTITY`` (never hashed, e.g. a seed that the run id holds on its own).
    Any other field enters only when set away from its default, so a field added with a default keeps every
    stored run id, while a run that changes it still gets a new one.
    """
    named, never = set(type(cfg).IDENTITY), set(getattr(type(cfg), "NOT_IDENTITY", ()))
    out: dict[str, Any] = {}
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        default = f.default_factory() if f.default_factory is not MISSING else f.default  # type: ignore[misc]
        if f.name in never or (f.name not in named and default is not MISSING and value == default):
            continue
        out[f.name] = _json_value(value)
    return out


def _json_value(value: Any) -> Any:
    if is_dataclass(value) and not isinstance(value, type):
        return identity_fields(value)
    return list(value) if isinstance(value, tuple) else value


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
