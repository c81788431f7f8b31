"""Robustness tables: success per encoder x visual shift next to the canonical column, with the drop from
canonical and its PAIRED interval (``rclip-bench shift-table RUNS --out results/kitchen-shifts``).

Inputs are the run folders' records (canonical, with their canonical evaluations merged: ``load_records``) and
their shifted evaluation files (``eval-<K>-<N>-<checkpoint>-<shift slug>.json``, ``rclip-bench evaluate
--shift``), which are never merged into the canonical record; here each run's files of one shift are merged per
test seed into one shifted record of that run.

A cell (encoder, shift): ``success`` is the mean over runs (task x training seed) of the shifted success rate,
``canonical`` the same of the canonical records; ``drop`` is ``stats.paired_difference(shifted, canonical)`` over
the (task, test seed) episodes both have (each averaged over training seeds first; test episodes resampled
within tasks, the same for both), so it is conditional on the trained policies, and negative when the shift
hurts; ``retained`` is shifted over canonical success on those episodes (``stats.paired_ratio``, with the same
paired interval; a second table in ``shifts.md``, and ``shifts.csv``). The proprio floor row
shows what a policy that never looks gets: only the kettle shift can move it.

``robustness.md`` / ``.csv`` (``eval.robustness``) compare the drops of every two encoders per shift: is any
encoder's policy measurably more robust?
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rclip_policy.common.io import atomic_write_text
from rclip_policy.common.rows import CEILING, FLOOR, row_label, row_role
from rclip_policy.eval.evaluations import shifted_evaluation_files
from rclip_policy.eval.records import BUNDLE_NAME, RECORD_NAME, RecordError, RunRecord, \
    load_records, read_bundle, read_record, write_bundle
from rclip_policy.eval.robustness import (
    ROBUSTNESS_FIELDS,
    compared_encoders,
    drop_differences,
    robustness_markdown,
    robustness_rows,
)
from rclip_policy.eval.stats import Cell, PairedDifference, episode_means, paired_difference, paired_ratio
from rclip_policy.eval.tables import episode_cells, final_checkpoint_records, write_csv

__all__ = ["SHIFTED_BUNDLE", "ShiftCell", "shifted_records", "shift_cells", "shift_drop_differences",
           "build_shift_tables"]


SHIFTED_BUNDLE = "shifted.jsonl"  # a shift table folder's shifted records (its records.jsonl: the canonical ones)


def _run_dirs(sources: Iterable[str | Path]) -> list[Path]:
    dirs: list[Path] = []
    for src in map(Path, sources):
        if (src / RECORD_NAME).is_file():
            dirs.append(src)
        elif src.is_dir():
            dirs += sorted(p.parent for p in src.rglob(RECORD_NAME))
    return list(dict.fromkeys(dirs))


def _merged(files: Sequence[Path], checkpoint: str) -> tuple[str, RunRecord] | None:
    """(shift label, one record) of a run's shifted files of one shift and ``checkpoint``, per test seed."""
    # the expert ceiling has one "checkpoint" (best): its row is the same for either
    evs = [e for e in map(read_record, files) if e.which_checkpoint == checkpoint or e.encoder == CEILING]
    if not evs:
        return None
    labels = {e.shift for e in evs}
    if len(labels) != 1 or None in labels:
        raise RecordError(f"{files[0].parent}: shifted evaluation files of one slug name shifts {sorted(map(str, labels))}")
    by_seed: dict[int, tuple[bool, int | None]] = {}
    for e in evs:
        d = e.config["details"]
        for s, o, n in zip(d["test_seeds"], e.outcomes, d.get("episode_lengths") or [None] * len(e.outcomes)):
            by_seed.setdefault(int(s), (bool(o), n))  # a seed met twice: the earlier file's outcome
    seeds = sorted(by_seed)
    details = dict(evs[0].config["details"]) | {"test_seeds": seeds,
                                                "episode_lengths": [by_seed[s][1] for s in seeds]}
    rec = replace(evs[0], outcomes=[by_seed[s][0] for s in seeds], config=evs[0].config | {"details": details})
    return labels.pop(), rec


def _bundled(sources: Iterable[str | Path], checkpoint: str) -> list[tuple[str, RunRecord]]:
    """(shift label, record) of the ``shifted.jsonl`` bundles among / under ``sources`` for ``checkpoint``."""
    files: list[Path] = []
    for src in map(Path, sources):
        files += [src] if src.name == SHIFTED_BUNDLE and src.is_file() else \
            sorted(src.rglob(SHIFTED_BUNDLE)) if src.is_dir() else []
    out = []
    for f in dict.fromkeys(files):
        for r in read_bundle(f):
            label = r.shift
            if not label:
                raise RecordError(f"{f}: a shifted record ({r.run_id}) names no shift in config.details.shift")
            if r.which_checkpoint == checkpoint or r.encoder == CEILING:
                out.append((label, r))
    return out


def shifted_records(sources: Iterable[str | Path], checkpoint: str = "best") -> dict[str, list[RunRecord]]:
    """Shift label -> one record per run that was evaluated under it (``checkpoint``: best or final), from the
    run folders' shifted evaluation files and from ``shifted.jsonl`` bundles (a run met in both: the folder's)."""
    found: dict[tuple[str, str], RunRecord] = {}
    for label, rec in _bundled(sources, checkpoint):
        found[(label, rec.run_id)] = rec
    for run_dir in _run_dirs(sources):
        for files in shifted_evaluation_files(run_dir).values():
            if (got := _merged(files, checkpoint)) is not None:
                found[(got[0], got[1].run_id)] = got[1]
    out: dict[str, list[RunRecord]] = {}
    for (label, _), rec in sorted(found.items()):
        out.setdefault(label, []).append(rec)
    return out


def _write_bundles(out: Path, sources: Sequence[str | Path], canonical: Sequence[RunRecord],
                   shifted: dict[str, list[RunRecord]], checkpoint: str) -> dict[str, Path]:
    """The table's inputs beside it: ``records.jsonl`` (canonical, both checkpoints' outcomes inside) and
    ``shifted.jsonl`` (each run's merged shifted records of both checkpoints; the ceiling's once), so the folder
    alone rebuilds the tables (``rclip-bench shift-table FOLDER --out DIR``) once the run folders are gone. ``shifted``:
    the records of ``checkpoint``, already read; only the other checkpoint's are read here."""
    other = shifted_records(sources, "final" if checkpoint == "best" else "best")
    both = [r for recs in shifted.values() for r in recs]
    both += [r for recs in other.values() for r in recs if r.encoder != CEILING]  # the ceiling: in both
    return {"records": write_bundle(out / BUNDLE_NAME, canonical), "shifted": write_bundle(out / SHIFTED_BUNDLE, both)}


@dataclass(frozen=True)
class ShiftCell:
    """One (encoder, shift) cell; fractions. ``canonical``: over all the canonical runs' episodes;
    ``canonical_paired``: over the (task, test seed) episodes the shifted runs were tested on too (mean over tasks
    of seed-averaged outcomes); ``drop``: shifted minus canonical on those common episodes, ``ci`` its interval;
    ``retained``: shifted over canonical on them (``stats.paired_ratio``; NaN from a canonical 0), ``retained_ci``
    its interval."""

    encoder: str
    shift: str
    runs: int
    episodes: int
    success: float
    canonical: float
    canonical_paired: float
    drop: float
    ci: tuple[float, float]
    # the ratio of the two means, as paired_ratio gives it; (canonical_paired + drop) / canonical_paired is the same
    # number but for the last bits, which turn a 0.875 into 0.88 instead of 0.87 in the table
    retained: float
    retained_ci: tuple[float, float]

    @property
    def separated(self) -> bool:
        return self.ci[0] > 0 or self.ci[1] < 0


def _mean_success(records: Sequence[RunRecord]) -> float:
    return float(np.mean([r.success for r in records])) if records else float("nan")


def shift_cells(canonical: Sequence[RunRecord], shifted: dict[str, list[RunRecord]], confidence: float = 0.95,
                n_resamples: int = 9999, seed: int = 0) -> list[ShiftCell]:
    """Every (encoder, shift) cell with shifted records, encoders as in ``canonical``."""
    by_enc: dict[str, list[RunRecord]] = {}
    for r in canonical:
        by_enc.setdefault(r.row, []).append(r)
    out = []
    for label, recs in shifted.items():
        cells, canon_cells = _same_run_cells(canonical, recs)
        for enc in by_enc:
            mine = [r for r in recs if r.row == enc]
            if not mine:
                continue
            try:
                drop, ci = paired_difference(cells[enc], canon_cells.get(enc, {}), confidence, n_resamples, seed)
                retained, retained_ci = paired_ratio(cells[enc], canon_cells.get(enc, {}), confidence,
                                                     n_resamples, seed)
            except ValueError:  # no common test episode: nothing to pair
                drop, ci, retained, retained_ci = math.nan, (math.nan, math.nan), math.nan, (math.nan, math.nan)
            out.append(ShiftCell(enc, label, len(mine), sum(len(r.outcomes) for r in mine), _mean_success(mine),
                                 _mean_success(by_enc[enc]), _paired_mean(canon_cells.get(enc, {}), cells[enc]),
                                 drop, ci, retained, retained_ci))
    return out


def _same_run_cells(canonical: Sequence[RunRecord], shifted: Sequence[RunRecord]
                    ) -> tuple[dict[str, dict[str, Cell]], dict[str, dict[str, Cell]]]:
    """``episode_cells`` of one shift's records and of the canonical records of the same runs."""
    # the SAME runs (encoder, task, training seed): a run without this shift's evaluation (e.g. a seed trained
    # later) must not enter its drop
    runs = {(r.row, r.task, r.seed) for r in shifted}
    return episode_cells(shifted), episode_cells([r for r in canonical if (r.row, r.task, r.seed) in runs])


def shift_drop_differences(canonical: Sequence[RunRecord], shifted: dict[str, list[RunRecord]],
                           confidence: float = 0.95, n_resamples: int = 9999,
                           seed: int = 0) -> dict[str, list[PairedDifference]]:
    """Shift label (sorted) -> ``robustness.drop_differences`` of its encoders but the floor and the ceiling
    (sorted by name), on the canonical outcomes of the same runs."""
    out = {}
    for label in sorted(shifted):
        cells, canon_cells = _same_run_cells(canonical, shifted[label])
        encs = compared_encoders(sorted(cells))
        out[label] = drop_differences({e: cells[e] for e in encs}, canon_cells, confidence, n_resamples, seed)
    return out


def _paired_mean(cells: dict[str, Cell], partner: dict[str, Cell]) -> float:
    """Mean over tasks of ``cells``' seed-averaged outcomes on the test seeds ``partner`` has too."""
    per_task = []
    for task, cell in cells.items():
        mine, theirs = episode_means(cell), episode_means(partner.get(task, {}))
        common = sorted(mine.keys() & theirs.keys())
        if common:
            per_task.append(np.mean([mine[t] for t in common]))
    return float(np.mean(per_task)) if per_task else math.nan


def _pct(x: float) -> str:
    return "–" if math.isnan(x) else f"{100 * x:.1f}%"


def _pp(x: float) -> str:
    return "–" if math.isnan(x) else f"{round(100 * x, 1) + 0.0:+.1f}"


def _grid(encoders: list[str], shifts: list[str], cells: dict[tuple[str, str], ShiftCell],
          cell: Callable[[ShiftCell], str], lead: tuple[str, Callable[[str], str]] | None = None) -> list[str]:
    """Markdown rows of an encoder x shift table: ``cell(c)`` per cell (`–` where none), after an optional
    ``lead`` column (its header, and its text per encoder)."""
    head = ["encoder", *([lead[0]] if lead else []), *shifts]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for enc in encoders:
        row = [row_label(enc), *([lead[1](enc)] if lead else [])]
        row += ["–" if (c := cells.get((enc, sh))) is None else cell(c) for sh in shifts]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _markdown(encoders: list[str], shifts: list[str], cells: dict[tuple[str, str], ShiftCell],
              canonical: dict[str, list[RunRecord]], confidence: float) -> str:
    drops = _grid(encoders, shifts, cells,
                  lambda c: f"{_pct(c.success)} ({_pp(c.drop)} pp [{_pp(c.ci[0])}, {_pp(c.ci[1])}])"
                            f"{' *' if c.separated else ''}",
                  ("canonical", lambda enc: f"{_pct(_mean_success(canonical[enc]))} (n={len(canonical[enc])})"))
    note = (f"\nCells: shifted success (mean over runs), then the drop from canonical in percentage points with its "
            f"paired {100 * confidence:g}% bootstrap interval over the test episodes both were run on (same test "
            "seeds; outcomes averaged over training seeds first); `*`: the interval excludes 0. n: runs.\n")
    retained = _grid(encoders, shifts, cells, lambda c: f"{_ratio(c.retained)} [{_ratio(c.retained_ci[0])}, "
                                                        f"{_ratio(c.retained_ci[1])}] (n={c.episodes})")
    retained_note = (f"\nCells: shifted over canonical success on the same test episodes, with its paired "
                     f"{100 * confidence:g}% bootstrap interval (the episodes resampled within tasks, once for both; "
                     "`–` for a canonical 0, or an interval left open when over 1% of resamples have no canonical "
                     "success). 1 means the shift costs nothing. n: shifted episodes.\n")
    return ("\n".join(drops) + "\n" + note + "\n## Retained fraction\n\n" + "\n".join(retained) + "\n"
            + retained_note)


def _ratio(x: float) -> str:
    return "–" if math.isnan(x) else f"{x:.2f}"


def build_shift_tables(sources: Sequence[str | Path], out_dir: str | Path, checkpoint: str = "best",
                       confidence: float = 0.95, n_resamples: int = 9999, seed: int = 0) -> dict[str, Path]:
    """Write ``shifts.md``, ``shifts.csv``, ``robustness.md``, ``robustness.csv`` and the input bundles
    (``records.jsonl``, ``shifted.jsonl``) into ``out_dir``; returns their paths (keys ``md``, ``csv``,
    ``robustness_md``, ``robustness_csv``, ``records``, ``shifted``). ``RecordError`` when the sources
    hold no record, ``ValueError`` for a bad ``checkpoint``."""
    if checkpoint not in ("best", "final"):
        raise ValueError(f"checkpoint must be best or final, got {checkpoint!r}")
    all_canonical = load_records([src for src in sources if Path(src).name != SHIFTED_BUNDLE])
    if not all_canonical:
        raise RecordError(f"no run records under {', '.join(map(str, sources))}")
    canonical = final_checkpoint_records(all_canonical) if checkpoint == "final" else all_canonical
    shifted = shifted_records(sources, checkpoint)
    cells = {(c.encoder, c.shift): c for c in shift_cells(canonical, shifted, confidence, n_resamples, seed)}
    by_enc: dict[str, list[RunRecord]] = {}
    for r in canonical:
        by_enc.setdefault(r.row, []).append(r)
    encoders = sorted(by_enc, key=lambda e: (e in (FLOOR, CEILING), e == CEILING, e))
    shifts = sorted(shifted)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = atomic_write_text(out / "shifts.md", f"# Success under visual shifts ({checkpoint} checkpoint)\n\n"
                           + _markdown(encoders, shifts, cells, by_enc, confidence))
    fields = ["encoder", "role", "shift", "runs", "episodes", "success", "canonical_success",
              "canonical_success_same_episodes", "retained", "retained_ci_low", "retained_ci_high", "drop_pp",
              "ci_low_pp", "ci_high_pp", "separated"]
    rows = [{"encoder": c.encoder, "role": row_role(c.encoder), "shift": c.shift, "runs": c.runs, "episodes": c.episodes,
             "success": f"{c.success:.4f}", "canonical_success": f"{c.canonical:.4f}",
             "canonical_success_same_episodes": f"{c.canonical_paired:.4f}", "retained": f"{c.retained:.4f}",
             "retained_ci_low": f"{c.retained_ci[0]:.4f}", "retained_ci_high": f"{c.retained_ci[1]:.4f}",
             "drop_pp": _pp(c.drop), "ci_low_pp": _pp(c.ci[0]), "ci_high_pp": _pp(c.ci[1]),
             "separated": "yes" if c.separated else "no"}
            for enc in encoders for sh in shifts if (c := cells.get((enc, sh))) is not None]
    paths = {"md": md, "csv": write_csv(out / "shifts.csv", fields, rows)}
    pairs = shift_drop_differences(canonical, shifted, confidence, n_resamples, seed)
    paths["robustness_md"] = atomic_write_text(out / "robustness.md",
                                               robustness_markdown(pairs, cells, confidence, checkpoint))
    paths["robustness_csv"] = write_csv(out / "robustness.csv", ROBUSTNESS_FIELDS, robustness_rows(pairs, cells))
    return paths | _write_bundles(out, sources, all_canonical, shifted, checkpoint)
