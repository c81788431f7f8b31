"""Evaluation bookkeeping: success statistics, per-run records, result tables.

Submodules: ``stats`` (bootstrap CIs, IQM, aggregates; scipy only), ``records`` (atomic JSON run records for
resumable sweeps), ``tables`` (Markdown / CSV / plot rebuilt from records).
"""

from rclip_policy.eval.records import (
    RecordError,
    RunRecord,
    config_hash,
    is_done,
    load_records,
    run_id,
    write_record,
)
from rclip_policy.eval.stats import AggregateStats, CellStats, aggregate_over_tasks, cell_stats, iqm
from rclip_policy.eval.tables import build_tables, summarize

__all__ = [
    "RecordError", "RunRecord", "config_hash", "is_done", "load_records", "run_id", "write_record",
    "AggregateStats", "CellStats", "aggregate_over_tasks", "cell_stats", "iqm",
    "build_tables", "summarize",
]
