"""The planning table's progress companion (``eval.plan_progress``): hand-made final distances, values by hand."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from rclip_policy.eval.plan_progress import episode_progress, progress_rows, start_distance
from rclip_policy.eval.records import RunRecord
from rclip_policy.eval.tables import build_tables


def _plan_record(encoder: str, task: str, finals: list[float], success: list[bool], seed: int = 0) -> RunRecord:
    details = {"final_distances": finals, "test_seeds": [1_000_000 + i for i in range(len(finals))]}
    return RunRecord(encoder, task, seed, {"protocol": "plan-1", "details": details}, "c", {}, success,
                     run_id=f"{encoder}-{task}-{seed}")


def test_start_distance_is_the_goal_norm_of_the_object_at_rest() -> None:
    # microwave: one joint, goal -0.75; light: (-0.69, -0.05) -> sqrt(0.4761 + 0.0025)
    assert start_distance("open_microwave") == pytest.approx(0.75)
    assert start_distance("switch_on_light") == pytest.approx(np.sqrt(0.4786))


def test_episode_progress_by_hand() -> None:
    # untouched, half-way, at the goal, pushed away by a quarter of the start distance
    np.testing.assert_allclose(episode_progress([0.75, 0.375, 0.0, 0.9375], 0.75), [0.0, 0.5, 1.0, -0.25])
    with pytest.raises(ValueError, match="positive"):
        episode_progress([0.1], 0.0)


def test_progress_rows_pool_seeds_and_count_moved_episodes() -> None:
    recs = [_plan_record("oracle", "open_microwave", [0.33, 0.75], [False, False], seed=0),
            _plan_record("oracle", "open_microwave", [0.72, 0.0], [False, True], seed=1),  # 4% (not moved), 100%
            _plan_record("clip (pre-trained)", "open_microwave", [0.75, 0.75], [False, False])]
    rows = {r["encoder"]: r for r in progress_rows(recs, label=lambda e: e.upper())}
    oracle = rows["oracle"]
    assert oracle["row"] == "ORACLE" and oracle["episodes"] == 4
    # (0.56 + 0 + 0.04 + 1) / 4 = 0.4; moved: 0.56 and 1.0 (0.04 is under the 5% bar)
    assert oracle["mean_progress"] == pytest.approx(0.4) and oracle["moved"] == 2
    assert oracle["mean_final_distance"] == pytest.approx((0.33 + 0.75 + 0.72 + 0.0) / 4)
    assert rows["clip (pre-trained)"]["mean_progress"] == 0.0 and rows["clip (pre-trained)"]["moved"] == 0


def test_build_tables_writes_progress_for_planning_records_only(tmp_path) -> None:
    plan = [_plan_record("oracle", "slide_cabinet", [0.185, 0.37], [True, False]),
            _plan_record("robotic (pre-trained)", "slide_cabinet", [0.37, 0.37], [False, False]),
            _plan_record("clip (pre-trained)", "slide_cabinet", [0.3701, 0.37], [False, False])]  # pushed 0.01% back
    paths = build_tables(plan, tmp_path / "plan", n_resamples=99)
    text = paths["progress_md"].read_text()
    assert text.startswith("Planned episodes") and "start: slide_cabinet 0.37" in text
    assert "| robotic (pre-trained) | 0.0% (0/2) |" in text
    assert "| oracle reward (ceiling) | 25.0% (1/2) |" in text  # (0.5 + 0) / 2
    assert "| clip (pre-trained) | 0.0% (0/2) |" in text  # rounds to zero without a sign
    with paths["progress_csv"].open() as f:
        assert {r["encoder"]: float(r["mean_progress"]) for r in csv.DictReader(f)} == {
            "oracle": 0.25, "robotic (pre-trained)": 0.0, "clip (pre-trained)": -0.0001}
    bc = RunRecord("clip", "slide_cabinet", 0, {"details": {}}, "c", {}, [True], run_id="bc")
    assert "progress_md" not in build_tables([bc], tmp_path / "bc", n_resamples=99)
