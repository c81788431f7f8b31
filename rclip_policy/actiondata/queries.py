"""Query extraction per record (:func:`record_query`) and the per-dataset report of how many instructions are usable.

The action words come from :func:`rclip_policy.encoders.query.extract_query` (a real part-of-speech tagger when one
is installed, else its rules). The objects are the ones the dataset itself names when it names any (SSv2's
placeholders are exactly the objects of the label), else the tagger's object phrases. A record is *usable* for
training when it has at least one action word (the tokens the adapter replaces) and at least one object (what the
masks cover).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Iterable

from rclip_policy.encoders.query import Query, extract_query

from .records import VideoRecord

__all__ = ["RecordQuery", "record_query", "query_report", "query_report_markdown"]


@dataclass(frozen=True)
class RecordQuery:
    """A record's query: the tagger's :class:`Query` and the object phrases masking uses."""

    query: Query
    objects: tuple[str, ...]

    @property
    def usable(self) -> bool:
        return bool(self.query.action_words) and bool(self.objects)

    def to_dict(self) -> dict[str, object]:
        return {"action": list(self.query.action_words), "objects": list(self.objects), "tagger": self.query.tagger}


def record_query(record: VideoRecord, tagger: str = "auto") -> RecordQuery:
    q = extract_query(record.instruction, tagger=tagger)
    return RecordQuery(q, tuple(record.objects) if record.objects is not None else tuple(q.object_phrases))


def query_report(records: Iterable[VideoRecord], tagger: str = "auto") -> dict[str, dict[str, object]]:
    """Per dataset: videos, with an action word, with >= 1 object, usable (both), the tagger, top actions."""
    out: dict[str, dict[str, object]] = {}
    actions: dict[str, Counter] = {}
    for r in records:
        rq = record_query(r, tagger)
        row = out.setdefault(r.dataset, {"videos": 0, "with_action": 0, "with_object": 0, "usable": 0,
                                         "tagger": rq.query.tagger})
        row["videos"] += 1
        row["with_action"] += bool(rq.query.action_words)
        row["with_object"] += bool(rq.objects)
        row["usable"] += rq.usable
        actions.setdefault(r.dataset, Counter())[rq.query.action or "(none)"] += 1
    for name, row in out.items():
        row["top_actions"] = dict(actions[name].most_common(10))
    return out


def query_report_markdown(report: dict[str, dict[str, object]]) -> str:
    lines = ["| dataset | videos | action word | >= 1 object | usable | tagger |", "|---|---|---|---|---|---|"]
    for name, r in report.items():
        n = max(1, int(r["videos"]))
        pct = lambda k: f"{r[k]} ({100 * int(r[k]) / n:.1f}%)"  # noqa: E731
        lines.append(f"| {name} | {r['videos']} | {pct('with_action')} | {pct('with_object')} | {pct('usable')} "
                     f"| {r['tagger']} |")
    return "\n".join(lines)
