"""CI smoke: the real ``rclip-bench kitchen`` command, in-process, on one evaluation episode.

Real demos (2, rendered), the shipped default encoder when its weights are in the package (else ``random``), LIV
head, BC, rendered validation and test rollouts, records on disk, then ``rclip-bench table`` rebuilds the tables.
Budget (2 shared CPU cores): ~90 rendered demo steps + 4 evaluations of one <= 120-step episode: 40-120 s.
"""

from __future__ import annotations

import json
import time

import pytest
from typer.testing import CliRunner

from rclip_policy.cli import app
from rclip_policy.encoders import weights_available
from rclip_policy.eval.records import load_records

# Deselected by default; CI runs it on its own (.ci/run: pytest -m heavy tests/test_pipeline_smoke.py).
pytestmark = [pytest.mark.heavy, pytest.mark.timeout(600)]

ENCODER = "robotic" if weights_available("shipped:robotic-mini") else "random"


def test_kitchen_cli_smoke(tmp_path) -> None:
    runner = CliRunner()
    args = [
        "kitchen", "--encoder", ENCODER, "--task", "switch_on_light", "--demos", "2", "--episodes", "1",
        "--val-episodes", "1", "--steps", "20", "--eval-every", "10", "--liv-steps", "5", "--image-size", "64",
        "--out", str(tmp_path / "runs"), "--data-dir", str(tmp_path / "demos"), "--cache-dir", str(tmp_path / "cache"),
    ]
    t0 = time.perf_counter()
    res = runner.invoke(app, args, env={"COLUMNS": "200"})
    print(f"kitchen CLI smoke ({ENCODER}): {time.perf_counter() - t0:.1f} s")
    assert res.exit_code == 0, res.output
    assert "switch_on_light" in res.output and ENCODER in res.output
    assert "Best checkpoint" in res.output and "Final checkpoint" in res.output and "± 0.0" not in res.output
    assert f"records: {tmp_path / 'runs' / 'records'}/ (1 new)" in res.output
    assert "demos: " in res.output and f"feature cache: {tmp_path / 'cache'}/" in res.output

    records = load_records([tmp_path / "runs" / "records"])
    assert len(records) == 1
    rec = records[0]
    assert (rec.encoder, rec.task, rec.seed) == (ENCODER, "switch_on_light", 0)
    assert len(rec.outcomes) == 1 and len(rec.config["details"]["final_outcomes"]) == 1
    assert [s for s, _ in rec.eval_curve] == [10, 20]
    assert {"demos", "encode", "liv", "bc", "val_eval", "test_eval"} <= set(rec.timings)

    # A rerun finds the finished record and does no work.
    t1 = time.perf_counter()
    again = runner.invoke(app, args, env={"COLUMNS": "200"})
    assert again.exit_code == 0 and time.perf_counter() - t1 < 30
    assert "reusing 1 finished run record" in again.output and "all 1 reused" in again.output
    assert [r.run_id for r in load_records([tmp_path / "runs" / "records"])] == [rec.run_id]

    tables = runner.invoke(app, ["table", str(tmp_path / "runs")])
    assert tables.exit_code == 0, tables.output
    md = (tmp_path / "runs" / "tables").glob("*.md")
    assert any("switch_on_light" in p.read_text() for p in md)
    json.dumps(rec.to_dict())  # the record is plain JSON
