"""Evaluation records: more test episodes of a finished run (``rclip-bench evaluate``), merged into its record.

``rclip-bench evaluate`` re-tests a run's saved policy on test seeds ``1_000_000 + K ... + K+N-1`` and writes
``eval-<K>-<N>-<checkpoint>.json`` beside the run's ``record.json``: a ``RunRecord`` (same run id, encoder, task,
seed) whose ``outcomes`` are those episodes' of ``which_checkpoint`` (``best`` / ``final``), with
``details.test_seeds`` naming them. ``load_records`` merges every such file into its run's record per test
seed (``merge_evaluations``), so a table grows in episodes by evaluating with K = the episodes the run already
has, then rebuilding the table:

* merged ``outcomes`` / ``details.test_seeds`` / ``details.episode_lengths``: the best checkpoint's episodes,
  the record's own and the evaluations', one per test seed, in seed order;
* ``details.final_outcomes`` / ``details.final_test_seeds`` / ``details.final_episode_lengths``: the same for the
  final checkpoint (``tables.final_checkpoint_records`` reads ``final_test_seeds``);
* ``details.evaluations``: which files were merged (file, checkpoint, first_episode, episodes, device, commit);
  ``details.recorded_episodes``: how many episodes the record itself had.

An evaluation record's own ``timings``: ``encoder_build`` (0 when an earlier run of the same call built it),
``test_eval`` (this checkpoint's episodes) and ``total`` (the run's whole re-evaluation, all its checkpoints).

A test seed evaluated twice (say K=0 reproducing the record) counts once, the record's own outcome winning; the
settings the run id hashes (``config`` minus ``details``, ``episodes`` included) are left as they were.

Shifted evaluations (``rclip-bench evaluate --shift``, ``envs.shifts``) are written as
``eval-<K>-<N>-<checkpoint>-<shift slug>.json`` (``details.shift``: the shift's label) and are NEVER merged into
the canonical record: ``evaluation_files`` does not list them and ``merge_evaluations`` refuses one;
``shifted_evaluation_files`` finds them for ``eval.shift_tables``.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rclip_policy.common.errors import RecordError

if TYPE_CHECKING:  # records imports this module (load_records merges the evaluations)
    from rclip_policy.eval.records import RunRecord

__all__ = ["EVAL_GLOB", "evaluation_name", "evaluation_files", "shifted_evaluation_files", "merge_evaluations"]

EVAL_GLOB = "eval-*-*-*.json"
_NAME = re.compile(r"^eval-(\d+)-(\d+)-(best|final)\.json$")
_SHIFTED = re.compile(r"^eval-(\d+)-(\d+)-(best|final)-([A-Za-z0-9_.+]+)\.json$")


def evaluation_name(first_episode: int, episodes: int, checkpoint: str, shift_slug: str | None = None) -> str:
    """``eval-<K>-<N>-<checkpoint>.json``: the evaluation of test episodes K .. K+N-1 of one checkpoint;
    ``eval-<K>-<N>-<checkpoint>-<shift_slug>.json`` for a shifted one (``ShiftSet.slug``)."""
    tail = f"-{shift_slug}" if shift_slug else ""
    return f"eval-{int(first_episode)}-{int(episodes)}-{checkpoint}{tail}.json"


def shifted_evaluation_files(run_dir: str | Path) -> dict[str, list[Path]]:
    """Shift slug -> the shifted evaluation records in a run folder, by (first episode, episodes, checkpoint)."""
    found: dict[str, list[tuple[tuple, Path]]] = {}
    for p in Path(run_dir).glob(EVAL_GLOB):
        if m := _SHIFTED.match(p.name):
            found.setdefault(m.group(4), []).append(((int(m.group(1)), int(m.group(2)), m.group(3)), p))
    return {slug: [p for _, p in sorted(v)] for slug, v in sorted(found.items())}


def evaluation_files(run_dir: str | Path) -> list[Path]:
    """The evaluation records in a run folder, by (first episode, episodes, checkpoint)."""
    found = [(tuple(int(x) if x.isdigit() else x for x in m.groups()), p) for p in Path(run_dir).glob(EVAL_GLOB)
             if (m := _NAME.match(p.name))]
    return [p for _, p in sorted(found)]


def _by_seed(seeds: Sequence[int] | None, values: Sequence[Any] | None, what: str) -> dict[int, Any]:
    if seeds is None or values is None:
        return {}
    if len(seeds) != len(values):
        raise RecordError(f"{what}: {len(values)} values for {len(seeds)} test seeds")
    return {int(s): v for s, v in zip(seeds, values)}


def _check(rec: RunRecord, ev: RunRecord, source: str) -> list[int]:
    if (ev.run_id, ev.encoder, ev.task, ev.seed) != (rec.run_id, rec.encoder, rec.task, rec.seed):
        raise RecordError(f"{source}: an evaluation of run {ev.run_id!r}, not of {rec.run_id!r} beside it; move it "
                          "to its own run folder or delete it")
    if ev.shift:
        raise RecordError(f"{source}: a shifted evaluation ({ev.shift}) is not merged into the "
                          "canonical record; name it eval-<K>-<N>-<checkpoint>-<shift slug>.json")
    seeds = (ev.config.get("details") or {}).get("test_seeds")
    if not seeds or len(seeds) != len(ev.outcomes):
        raise RecordError(f"{source}: details.test_seeds must name each of its {len(ev.outcomes)} outcomes")
    return [int(s) for s in seeds]


def merge_evaluations(rec: RunRecord, evals: Sequence[tuple[str, RunRecord]]) -> RunRecord:
    """``rec`` with the episodes of the evaluation records ``(source, record)`` added per test seed (see the
    module docstring); ``rec`` itself when there are none. ``RecordError`` naming the source when one does not
    belong to ``rec`` or ``rec`` has no ``details.test_seeds`` to merge with."""
    if not evals:
        return rec
    d = dict(rec.config.get("details") or {})
    seeds = d.get("test_seeds")
    if not seeds:
        raise RecordError(f"record {rec.run_id}: no details.test_seeds, so its evaluations cannot be merged")
    out = {"best": _by_seed(seeds, rec.outcomes, rec.run_id),
           "final": _by_seed(d.get("final_test_seeds", seeds), d.get("final_outcomes"), rec.run_id)}
    lengths = {"best": _by_seed(seeds, d.get("episode_lengths"), rec.run_id),
               "final": _by_seed(d.get("final_test_seeds", seeds), d.get("final_episode_lengths"), rec.run_id)}
    merged = []
    for source, ev in evals:
        ev_seeds, ev_d = _check(rec, ev, source), ev.config.get("details") or {}
        which = ev.which_checkpoint
        for s, o, n in zip(ev_seeds, ev.outcomes, ev_d.get("episode_lengths") or [None] * len(ev_seeds)):
            if s not in out[which]:  # a seed met twice counts once: the record's (or the earlier file's) outcome
                out[which][s], lengths[which][s] = bool(o), n
        merged.append({"file": Path(source).name, "checkpoint": which, **{k: ev_d.get(k) for k in (
            "first_episode", "episodes", "device")}, "commit": ev.commit})
    best, final = sorted(out["best"]), sorted(out["final"])
    d |= {"test_seeds": best, "episode_lengths": [lengths["best"].get(s) for s in best],
          "best_test_success": sum(out["best"][s] for s in best) / len(best),
          "evaluations": merged, "recorded_episodes": len(rec.outcomes)}
    if final:
        d |= {"final_test_seeds": final, "final_outcomes": [out["final"][s] for s in final],
              "final_episode_lengths": [lengths["final"].get(s) for s in final],
              "final_test_success": sum(out["final"][s] for s in final) / len(final)}
    return replace(rec, config=rec.config | {"details": d}, outcomes=[bool(out["best"][s]) for s in best])
