"""Choosing records by their settings: ``--where mount_shift=0.1`` on ``rclip-bench table`` / ``power``.

A sweep over a setting (``--mount-shift 0.04,0.1``) writes every grid point's records into one run folder; a
table holds one setting per (encoder, task, seed) cell. A *where* clause ``PATH=VALUE`` keeps the records whose
``config`` has that value at that path: a top-level key (``mount_shift``, ``demos``, ``weights``) or a dotted one
(``bc.steps``, ``liv.loss.gamma``). Values are read as JSON (``0.1``, ``50``, ``true``, ``[256, 256]``), else as
text (``camera=default``); numbers match numbers within 1e-9. ``config.details`` holds results, not settings,
and is never matched.

:func:`distinguishing_settings` goes the other way: the settings that tell groups of records apart (the grid
points of a sweep, two records that collide in one cell), as the where clauses that would pick each group.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

from rclip_policy.common.rows import CEILING, FLOOR
from rclip_policy.envs.scenes import DEFAULT_SCENE
from rclip_policy.eval.records import RunRecord
from rclip_policy.experts.versions import ORIGINAL_EXPERT, has_versions

__all__ = ["Where", "settings_of", "parse_where", "matches", "select_records", "distinguishing_settings",
           "where_flags"]

Where = tuple[str, Any]  # (dotted config path, value)
_RESULTS = "details"  # config.details: outcomes, curves, timings of the run, not what it was asked to do


def settings_of(record: RunRecord) -> dict[str, Any]:
    """The record's settings as ``{dotted path: value}`` (nested dicts flattened, ``details`` left out but for a
    shifted re-test's ``shift``, e.g. ``camera=0.003``: ``--where shift=camera=0.003`` picks those records).

    A record without ``expert`` was made by the original scripted expert (run ids leave v1 out): where a version
    changes its task's script it gets ``expert: v1``, so it never pools with v2's records of that task; on the
    tasks no version changes it has none, and fits a table of either version (``eval.groups``). Likewise a
    kitchen encoder row without ``scene`` was rendered in the default scene (``scene: v1``), so it never pools with
    another scene's; the floor and ceiling rows see no frames and have none."""
    out: dict[str, Any] = {"expert": ORIGINAL_EXPERT} if has_versions(record.task) else {}
    if record.encoder not in (FLOOR, CEILING):
        out["scene"] = DEFAULT_SCENE

    def walk(node: Mapping[str, Any], prefix: str) -> None:
        for key, value in node.items():
            path = f"{prefix}{key}"
            if isinstance(value, Mapping):
                walk(value, path + ".")
            else:
                out[path] = value

    walk({k: v for k, v in record.config.items() if k != _RESULTS}, "")
    if record.shift:  # a shifted re-test (`evaluate --shift`, a shift table's shifted.jsonl): its shift is a setting
        out["shift"] = record.shift
    return out


def parse_where(items: Sequence[str]) -> list[Where]:
    """``["mount_shift=0.1", "camera=default"]`` -> ``[("mount_shift", 0.1), ("camera", "default")]``."""
    out = []
    for item in items:
        path, sep, text = item.partition("=")
        if not sep or not path.strip():
            raise ValueError(f"--where {item!r}: expected SETTING=VALUE, e.g. mount_shift=0.1 or bc.steps=20000")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text  # plain text: camera=default, weights=shipped:robotic-mini
        out.append((path.strip(), value))
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def matches(settings: Mapping[str, Any], where: Sequence[Where]) -> bool:
    """Whether ``settings`` (a record's :func:`settings_of`) has every clause's value (a missing path: no)."""
    return all(path in settings and _same(settings[path], value) for path, value in where)


def select_records(records: Sequence[RunRecord], where: Sequence[Where]) -> list[RunRecord]:
    """The records matching every clause; a path no record has, or a clause nothing matches, is an error that
    lists what the records do hold."""
    seen = [settings_of(r) for r in records]
    for path, value in where:
        values = [s[path] for s in seen if path in s]
        if not values:
            known = sorted({p for s in seen for p in s})
            raise ValueError(f"--where {path}=...: no record has the setting {path!r}; "
                             f"settings in these records: {', '.join(known)}")
        if not any(_same(v, value) for v in values):
            present = sorted({json.dumps(v) for v in values})
            raise ValueError(f"--where {path}={json.dumps(value)}: no record has it; "
                             f"values of {path} in these records: {', '.join(present)}")
    kept = [r for r, settings in zip(records, seen) if matches(settings, where)]
    if not kept:
        raise ValueError(f"no record matches every --where clause together ({where_flags(where)})")
    return kept


def distinguishing_settings(groups: Mapping[str, Sequence[RunRecord]]) -> dict[str, list[Where]]:
    """Per group, the settings that are the same for every record of the group and not for all groups: the where
    clauses that pick that group. Settings that vary inside a group (the encoder, its weights) are left out."""
    constant: dict[str, dict[str, Any]] = {}
    for label, recs in groups.items():
        common: dict[str, Any] | None = None
        for r in recs:
            s = settings_of(r)
            common = dict(s) if common is None else {p: v for p, v in common.items()
                                                     if p in s and _same(s[p], v)}
        constant[label] = common or {}
    paths = set.intersection(*(set(c) for c in constant.values())) if constant else set()
    differing = sorted(p for p in paths if len({json.dumps(c[p], sort_keys=True) for c in constant.values()}) > 1)
    return {label: [(p, constant[label][p]) for p in differing] for label in groups}


def where_flags(where: Sequence[Where]) -> str:
    """``--where mount_shift=0.1 --where camera=default``: clauses as command-line flags."""
    return " ".join(f"--where {p}={v if isinstance(v, str) else json.dumps(v, separators=(',', ':'))}"
                    for p, v in where)
