"""Settings groups: which records may share one table or one power plan.

A table compares rows (encoders, planning rows) on the same protocol; records made with other demo counts,
horizons, mount shifts, or planning records beside BC ones, would be pooled into one mean without a word. The
*protocol settings* (``PROTOCOL``) are the settings that must agree for two records to be comparable; the row's
own settings (encoder, weights, head, seed, task) may differ. A record without a setting (the expert has no demos)
fits every group.

:func:`settings_groups` splits records by the protocol settings that take more than one value;
:func:`check_one_group` refuses a mix, naming the groups as ``--where`` clauses (``eval.select``) that pick each.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

from rclip_policy.eval.records import RunRecord
from rclip_policy.eval.select import Where, settings_of, where_flags

__all__ = ["PROTOCOL", "MixedSettingsError", "settings_groups", "check_one_group"]

# settings that define the protocol a record was made under (dotted config paths, as ``--where`` takes them)
PROTOCOL = ("protocol", "expert", "scene", "demos", "noise", "horizon", "episode_length", "mount_shift", "multitask",
            "train_tasks", "image_size", "camera", "val_episodes", "test_seed_offset", "bc.steps", "bc.hidden",
            "mppi.samples", "mppi.horizon", "mppi.iterations", "warm_start.kind", "shift")


class MixedSettingsError(ValueError):
    """Records of more than one settings group where one table (or power plan) was asked for."""


def _key(value: object) -> str:
    return json.dumps(value, sort_keys=True)


def settings_groups(records: Sequence[RunRecord]) -> dict[tuple[Where, ...], list[RunRecord]]:
    """Records by the values of the protocol settings that differ between them: ``{((path, value), ...):
    records}``; one group with the key ``()`` when they agree. A record without one of those settings joins
    every group that agrees with it on the others."""
    seen = [settings_of(r) for r in records]
    varying = [p for p in PROTOCOL if len({_key(s[p]) for s in seen if p in s}) > 1]
    if not varying:
        return {(): list(records)}
    keys: dict[str, tuple[Where, ...]] = {}
    for s in seen:
        if all(p in s for p in varying):
            where = tuple((p, s[p]) for p in varying)
            keys.setdefault(_key(where), where)
    groups: dict[tuple[Where, ...], list[RunRecord]] = {w: [] for w in keys.values()}
    for r, s in zip(records, seen):
        for where, members in groups.items():
            if all(p not in s or _key(s[p]) == _key(v) for p, v in where):
                members.append(r)
    return groups


def check_one_group(records: Sequence[RunRecord], what: str = "one table") -> None:
    """``MixedSettingsError`` when ``records`` hold more than one settings group, listing each with its record
    count and the ``--where`` flags that pick it."""
    groups = settings_groups(records)
    if len(groups) < 2:
        return
    listed = "; ".join(f"{where_flags(w)} ({len(rs)} records)" for w, rs in groups.items())
    raise MixedSettingsError(f"these records were made under {len(groups)} different settings, which {what} would "
                             f"pool into one mean; pick one group: {listed}")
