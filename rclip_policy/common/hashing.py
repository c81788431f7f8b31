"""Stable hashes of JSON-able configs: the one way run ids, cache keys and build tags are derived."""

from __future__ import annotations

import hashlib
import json
from typing import Any

__all__ = ["stable_json", "config_hash"]


def stable_json(obj: Any) -> str:
    """Canonical JSON (sorted keys, no spaces; non-JSON values through ``str``): equal configs, equal strings."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def config_hash(obj: Any, length: int | None = 10, algorithm: str = "sha256") -> str:
    """Hex digest of ``stable_json(obj)`` (key order does not matter), cut to ``length`` characters (None: all).

    ``algorithm`` exists only so that keys already written with SHA-1 (feature caches, pretraining shards) keep
    their values; new keys use SHA-256.
    """
    digest = hashlib.new(algorithm, stable_json(obj).encode()).hexdigest()
    return digest if length is None else digest[:length]
