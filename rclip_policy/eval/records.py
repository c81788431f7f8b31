"""Per-run records: one JSON file per (encoder, task, seed, config), written atomically, for resumable sweeps.

Layout: ``<out_dir>/<run_id>/record.json``. A record is written only once the run has finished (via a
temporary file in the same directory and ``os.replace``, so a crash never leaves a half-written record), which
makes "the record exists and parses" the definition of done.

A *bundle* (``records.jsonl``, one record per line) carries a whole table's records in one small file: the
table builder writes one next to the tables it publishes, so a committed table can be rebuilt, re-aggregated or
extended without the run folders (which stay out of git).
"""

from __future__ import annotations

import json
import platform
import re
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field, fields
from importlib import metadata
from pathlib import Path
from typing import Any

from rclip_policy.common.errors import RecordError
from rclip_policy.common.hashing import config_hash as _config_hash
from rclip_policy.common.io import atomic_write_text
from rclip_policy.common.rows import policy_row
from rclip_policy.common.provenance import git_commit, machine_facts  # git_commit re-exported: records have always offered it
from rclip_policy.eval.evaluations import evaluation_files, merge_evaluations

__all__ = ["RECORD_NAME", "BUNDLE_NAME", "BUNDLE_SUFFIX", "RecordError", "RunRecord", "write_record", "read_record",
           "finished", "write_bundle", "read_bundle", "restore_bundle", "load_records", "with_evaluations", "run_id", "config_hash", "record_path", "is_done",
           "collect_versions", "git_commit"]

RECORD_NAME = "record.json"
BUNDLE_NAME = "records.jsonl"  # the bundle a published table folder holds
BUNDLE_SUFFIX = ".jsonl"
SCHEMA_VERSION = 1
_REQUIRED = ("encoder", "task", "seed", "config", "commit", "versions", "outcomes")
_VERSIONED = ("torch", "numpy", "scipy", "gymnasium", "gymnasium-robotics", "mujoco", "stable-baselines3",
              "open-clip-torch", "rclip-bench")


@dataclass
class RunRecord:
    """Everything needed to rebuild the tables for one run.

    Attributes:
        encoder: encoder name (``expert`` / ``proprio`` for the ceiling / floor rows).
        task: task slug.
        seed: training seed.
        config: the full run configuration (JSON-able).
        commit: git commit of the code that produced the run.
        versions: package versions and the machine (CPU model and cores, OS, GL backend: ``collect_versions``).
        outcomes: per evaluation episode, success or not (of the checkpoint named in ``which_checkpoint``).
        eval_curve: (step, success rate) pairs during training.
        timings: wall-clock seconds per phase (e.g. ``encode``, ``train``, ``eval``).
        best_success: best success rate over training evaluations.
        final_success: success rate of the final checkpoint.
        which_checkpoint: ``best`` or ``final``: the checkpoint ``outcomes`` were measured with.
        run_id: the run's id (``run_id(...)``); also its directory name.
        schema: record format version.
    """

    encoder: str
    task: str
    seed: int
    config: dict[str, Any]
    commit: str
    versions: dict[str, str]
    outcomes: list[bool]
    eval_curve: list[tuple[int, float]] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    best_success: float = float("nan")
    final_success: float = float("nan")
    which_checkpoint: str = "best"
    run_id: str = ""
    schema: int = SCHEMA_VERSION

    @property
    def success(self) -> float:
        """Success rate over ``outcomes`` (NaN for none)."""
        return sum(self.outcomes) / len(self.outcomes) if self.outcomes else float("nan")

    @property
    def shift(self) -> str | None:
        """The visual shift of a shifted re-test (``details.shift``, e.g. ``camera=0.003``); None for a canonical run."""
        return (self.config.get("details") or {}).get("shift")

    @property
    def row(self) -> str:
        """The table row this record belongs to: ``encoder`` plus its policy-side options (``rows.policy_row``)."""
        return policy_row(self.encoder, self.config)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["eval_curve"] = [[int(s), float(v)] for s, v in self.eval_curve]
        d["outcomes"] = [bool(o) for o in self.outcomes]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "<dict>") -> RunRecord:
        """Validate and build; raises ``RecordError`` naming ``source`` and the offending field."""
        if not isinstance(d, dict):
            raise RecordError(f"{source}: expected a JSON object, got {type(d).__name__}")
        missing = [k for k in _REQUIRED if k not in d]
        if missing:
            raise RecordError(f"{source}: incomplete record, missing field(s) {', '.join(missing)}")
        known = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        _check_types(kw, source)
        kw["eval_curve"] = [(int(s), float(v)) for s, v in kw.get("eval_curve", [])]
        return cls(**kw)


def _check_types(kw: dict[str, Any], source: str) -> None:
    expect = {"encoder": str, "task": str, "seed": int, "config": dict, "commit": str, "versions": dict,
              "outcomes": list, "eval_curve": list, "timings": dict, "best_success": (int, float),
              "final_success": (int, float), "which_checkpoint": str, "run_id": str, "schema": int}
    for k, typ in expect.items():
        if k in kw and not isinstance(kw[k], typ):
            raise RecordError(f"{source}: field {k!r} has type {type(kw[k]).__name__}")
    if not all(isinstance(o, bool) for o in kw["outcomes"]):
        raise RecordError(f"{source}: field 'outcomes' must hold booleans")
    if any(not isinstance(p, list) or len(p) != 2 for p in kw.get("eval_curve", [])):
        raise RecordError(f"{source}: field 'eval_curve' must hold [step, success] pairs")
    if kw.get("which_checkpoint", "best") not in ("best", "final"):
        raise RecordError(f"{source}: which_checkpoint must be 'best' or 'final'")


def write_record(path: str | Path, record: RunRecord) -> Path:
    """Write ``record`` as JSON at ``path`` atomically (temp file in the same dir, fsync, ``os.replace``)."""
    return atomic_write_text(path, json.dumps(record.to_dict(), indent=2, sort_keys=True, allow_nan=True))


def write_bundle(path: str | Path, records: Iterable[RunRecord]) -> Path:
    """Write ``records`` as a bundle at ``path`` (JSON lines, sorted by run id), atomically."""
    lines = [json.dumps(r.to_dict(), sort_keys=True, allow_nan=True) for r in sorted(records, key=lambda r: r.run_id)]
    return atomic_write_text(path, "".join(line + "\n" for line in lines))


def read_bundle(path: str | Path) -> list[RunRecord]:
    """Read a bundle; ``RecordError`` naming the file and line when a line is unreadable or incomplete."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise RecordError(f"{path}: cannot read record bundle ({e})") from e
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            data = json.loads(line)
        except json.JSONDecodeError as e:
            raise RecordError(f"{path}:{i}: cannot read run record ({e})") from e
        out.append(RunRecord.from_dict(data, source=f"{path}:{i}"))
    return out


def restore_bundle(bundle: str | Path, records_dir: str | Path) -> tuple[list[str], list[str]]:
    """Write each record of ``bundle`` back as ``records_dir/<run_id>/record.json``, so ``kitchen`` / ``sweep``
    with that output folder count those runs as finished and a committed table grows in a later session or on
    another machine. A run whose valid record is already there is left alone (the run folder wins, as in
    ``load_records``). Returns (restored, kept) run ids; ``RecordError`` for a bad bundle or a record without
    a run id. Only records travel: a restored run has no saved policy, so ``evaluate`` asks for a rerun."""
    records = read_bundle(bundle)
    nameless = [i for i, r in enumerate(records, 1) if not r.run_id]
    if nameless:
        raise RecordError(f"{bundle}: record(s) {nameless} have no run_id; cannot place them in a run folder")
    restored, kept = [], []
    for rec in records:
        if is_done(records_dir, rec.run_id):
            kept.append(rec.run_id)
        else:
            write_record(record_path(records_dir, rec.run_id), rec)
            restored.append(rec.run_id)
    return restored, kept


def read_record(path: str | Path) -> RunRecord:
    """Read one record file; ``RecordError`` (naming the file) when it is unreadable or incomplete."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RecordError(f"{path}: cannot read run record ({e})") from e
    return RunRecord.from_dict(data, source=str(path))


def load_records(run_dirs: Iterable[str | Path]) -> list[RunRecord]:
    """Load records from record files, bundles (``*.jsonl``), run directories (holding ``record.json``) or sweep
    directories (searched recursively for ``record.json`` and ``records.jsonl``). A run id met twice (say a
    bundle and the run folder it came from) counts once, the record file winning. A record file comes with the
    evaluation records beside it merged in (``eval.evaluations``: extra test episodes of ``rclip-bench
    evaluate``). A shifted re-test (a shift table's ``shifted.jsonl``) is told apart by its shift
    (``details.shift``): one run's re-tests under two shifts are two records, which ``--where shift=...`` picks
    (``eval.select``). Sorted by (encoder, task, seed, run_id); ``RecordError`` on a bad file."""
    files: set[Path] = set()
    by_id: dict[tuple[str, str | None], RunRecord] = {}
    for entry in run_dirs:
        entry = Path(entry)
        if entry.is_file() and entry.suffix == BUNDLE_SUFFIX:
            by_id.update((_identity(r), r) for r in read_bundle(entry))
        elif entry.is_file():
            files.add(entry)
        elif (entry / RECORD_NAME).is_file():
            files.add(entry / RECORD_NAME)
        elif entry.is_dir():
            files.update(entry.rglob(RECORD_NAME))
            for bundle in sorted(entry.rglob(BUNDLE_NAME)):
                by_id.update((_identity(r), r) for r in read_bundle(bundle))
        else:
            raise RecordError(f"{entry}: no such record file or directory")
    by_id.update((_identity(r), r) for r in (with_evaluations(read_record(f), f) for f in sorted(files)))
    return sorted(by_id.values(), key=lambda r: (r.encoder, r.task, r.seed, r.run_id))


def _identity(rec: RunRecord) -> tuple[str, str | None]:
    """What makes two records one: the run id, and the shift of a shifted re-test (None for a canonical record)."""
    return rec.run_id, rec.shift


def with_evaluations(rec: RunRecord, record_file: str | Path) -> RunRecord:
    """``rec`` (read from ``record_file``) merged with the evaluation records beside that file."""
    files = evaluation_files(Path(record_file).parent)
    return merge_evaluations(rec, [(str(p), read_record(p)) for p in files])


def config_hash(config: dict[str, Any], length: int = 10) -> str:
    """Stable short hash of a JSON-able config (key order does not matter): ``common.hashing.config_hash``."""
    return _config_hash(config, length)


def run_id(encoder: str, task: str, seed: int, config_hash: str) -> str:
    """Directory-safe id ``<encoder>__<task>__s<seed>__<hash>`` (``__`` only ever separates the parts)."""
    def safe(s: str) -> str:
        s = re.sub(r"[^A-Za-z0-9._+-]+", "-", str(s))
        return re.sub(r"_{2,}", "_", s).strip("-_") or "x"

    return f"{safe(encoder)}__{safe(task)}__s{int(seed)}__{safe(config_hash)}"


def record_path(out_dir: str | Path, rid: str) -> Path:
    """Where the record of run ``rid`` lives under ``out_dir``."""
    return Path(out_dir) / rid / RECORD_NAME


def finished(path: Path) -> RunRecord | None:
    """The record (or evaluation file) at ``path`` when it exists and reads; None otherwise (a damaged file is
    redone)."""
    if not path.is_file():
        return None
    try:
        return read_record(path)
    except RecordError:
        return None


def is_done(out_dir: str | Path, run_id: str) -> bool:
    """True when the run's record exists and is valid. A corrupt record counts as not done (the rerun
    overwrites it); records are written atomically, so this only happens after outside damage."""
    return finished(record_path(out_dir, run_id)) is not None


def collect_versions(packages: Iterable[str] = _VERSIONED) -> dict[str, str]:
    """Python and package versions (``"absent"`` for packages not installed), and the machine
    (``provenance.machine_facts``: CPU model and cores, OS, GL backend)."""
    out = {"python": platform.python_version()} | machine_facts()
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    return out
