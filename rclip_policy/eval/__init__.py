"""The reporting side of evaluation: per-run records, success statistics, result tables (neither torch nor MuJoCo,
so a table rebuilds on a machine without them; ``tests/test_layers.py`` checks it). What runs episodes and caches
features is :mod:`rclip_policy.rollouts`.

Submodules: ``stats`` (bootstrap CIs, IQM, aggregates, pairwise differences; scipy only), ``records`` (atomic JSON
run records for resumable sweeps), ``evaluations`` (extra test episodes merged into a record), ``tables``
(Markdown / CSV rebuilt from records), ``plots`` (their figures), ``compare`` (two record sets side by side),
``power``, ``shift_tables`` / ``robustness``, ``plan_progress``, ``select``, ``table_notes``.

The names below are imported on first use, so ``rclip_policy.eval.records`` loads without scipy (the CLI's
argument checks import it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rclip_policy.common.lazy import lazy_exports

_EXPORTS = {
    "RecordError": "records", "RunRecord": "records", "config_hash": "records", "is_done": "records",
    "load_records": "records", "run_id": "records", "write_record": "records",
    "AggregateStats": "stats", "CellStats": "stats", "aggregate_over_tasks": "stats", "cell_stats": "stats",
    "iqm": "stats", "build_tables": "tables", "summarize": "tables",
}
__all__ = list(_EXPORTS)

if TYPE_CHECKING:
    from rclip_policy.eval.records import RecordError, RunRecord, config_hash, is_done, load_records, run_id, write_record
    from rclip_policy.eval.stats import AggregateStats, CellStats, aggregate_over_tasks, cell_stats, iqm
    from rclip_policy.eval.tables import build_tables, summarize


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
