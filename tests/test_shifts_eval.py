"""Shifted evaluations of saved policies (``evaluate_runs(shift=...)``, ``rclip-bench evaluate --shift``,
``kitchen --eval-shift``), their own files that never merge into the canonical record, and the robustness table
(``eval.shift_tables``) on hand-made records. Tiny: the fake encoder, synthetic demos, 32 px, 3-step horizons."""

from __future__ import annotations

import csv
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from rclip_policy.cli import app
from rclip_policy.cli.sweep import _estimate_line
from rclip_policy.eval.evaluations import evaluation_files, evaluation_name, merge_evaluations
from rclip_policy.eval.records import RecordError, RunRecord, load_records, read_record, write_record
from rclip_policy.eval.shift_tables import build_shift_tables, shift_cells, shifted_records
from rclip_policy.eval.tables import build_tables
from rclip_policy.pipeline import evaluate_runs, planned_runs, run_kitchen
from rclip_policy.pipeline.grid import GridPoint
from rclip_policy.pipeline.ray_units import SweepOptions
from rclip_policy.pipeline.sweep import plan_sweep

from fakes import EVAL0, fake_saved_run, seeded_record
from fakes import tiny_run_config as _tiny


_fake_run = fake_saved_run  # (record, run folder) of a tiny saved run on the fake encoder


def test_evaluate_shift_writes_its_own_file_and_leaves_the_table(tmp_path, fake_demos, saved_run_no_val,
                                                                 action_log) -> None:
    rec, run_dir = saved_run_no_val.record, saved_run_no_val.run_dir  # a copy of a run trained once (conftest)
    table_before = build_tables(load_records([tmp_path / "runs"]), tmp_path / "t0", n_resamples=99)
    canonical = evaluate_runs([run_dir], episodes=2, checkpoint="best", progress=False)
    plain_actions = [a.copy() for a in action_log]
    action_log.clear()
    (ev,) = evaluate_runs([run_dir], episodes=2, checkpoint="best", shift="light=0.5,camera=0.05", progress=False)
    assert ev.path.name == "eval-0-2-best-camera0.05+light0.5.json" and not ev.reused
    d = ev.record.config["details"]
    assert d["shift"] == "camera=0.05,light=0.5" and d["test_seeds"] == [EVAL0, EVAL0 + 1]
    assert ev.record.run_id == rec.run_id and ev.overlap == 0
    # the policy looks at pixels, so the shift changes what it does (from the same reset)
    assert len(action_log) and not all(np.array_equal(a, b) for a, b in zip(action_log, plain_actions))
    # never merged: the canonical files and tables are as before
    assert [p.name for p in evaluation_files(run_dir)] == [canonical[0].path.name]
    table_after = build_tables(load_records([tmp_path / "runs"]), tmp_path / "t1", n_resamples=99)
    for key in ("main_md",):
        assert table_after[key].read_text() == table_before[key].read_text()
    assert evaluate_runs([run_dir], episodes=2, checkpoint="best", shift="camera=0.05,light=0.5",
                         progress=False)[0].reused
    with pytest.raises(RecordError, match="not merged into the canonical record"):
        merge_evaluations(rec, [(str(ev.path), read_record(ev.path))])


def test_a_blind_policy_is_not_moved_by_a_visual_shift(tmp_path, fake_demos) -> None:
    """The proprio floor never renders: a visual shift leaves its episodes exactly as they were (same resets)."""
    (floor,) = run_kitchen(_tiny(tmp_path, encoder="proprio", episodes=3), progress=False)
    runs = tmp_path / "runs"
    shifted = evaluate_runs([floor.run_id], episodes=3, out=runs, shift="texture=1,distractor=0.1", progress=False)
    assert shifted[0].record.outcomes == floor.outcomes
    assert shifted[0].record.config["details"]["episode_lengths"] == floor.config["details"]["episode_lengths"]


def test_a_finished_sweep_unit_owes_the_shifted_retests_added_later(tmp_path, fake_demos) -> None:
    """`sweep --eval-shift` on units trained earlier: the unit is not finished while its shifted files are missing
    (until session 26 it counted as finished and the shifts were silently never run), and the files the run then
    writes are the ones it was waiting for."""
    plain = _tiny(tmp_path, encoder="proprio", episodes=2)
    shifted = _tiny(tmp_path, encoder="proprio", episodes=2, eval_shift="light=0.3;camera=0.01",
                    eval_shift_episodes=1, eval_shift_checkpoint="best")
    run_kitchen(plain, progress=False)
    (p_unit,), (s_unit,) = plan_sweep([GridPoint(plain, ())]), plan_sweep([GridPoint(shifted, ())])
    assert p_unit.run_ids == s_unit.run_ids  # evaluation only: the same runs
    assert p_unit.done() and not s_unit.done()
    assert s_unit.retest() and not p_unit.retest()  # trained: it owes re-tests only
    line = _estimate_line([s_unit], [s_unit.status()], SweepOptions(workers=2))  # the dry run's cost line
    assert line == "1 of 1 unit(s) to run (1 of them trained earlier, to re-test only: not in the estimate)."
    run_kitchen(s_unit.config, progress=False)  # what the unit's Ray task runs
    run_dir = tmp_path / "runs" / "records" / s_unit.run_ids[0]
    assert sorted(p.name for p in run_dir.glob("eval-*")) == ["eval-0-1-best-camera0.01.json",
                                                             "eval-0-1-best-light0.3.json"]
    assert s_unit.done() and not s_unit.retest()
    (run_dir / "eval-0-1-best-light0.3.json").write_text("{broken")  # a damaged file is owed again
    assert not s_unit.done()


def test_cli_refuses_bad_shifts_before_any_work(tmp_path) -> None:
    runner = CliRunner(env={"COLUMNS": "400"})  # error boxes on one line
    bad = runner.invoke(app, ["evaluate", "nope", "--episodes", "1", "--shift", "fog=1"])
    assert bad.exit_code == 2 and "unknown shift 'fog'" in bad.output and "camera" in bad.output
    bad_cfg = runner.invoke(app, ["kitchen", "--task", "switch_on_light", "--eval-shift", "camera=-1"])
    assert bad_cfg.exit_code == 2 and "--eval-shift" in bad_cfg.output and "finite number >= 0" in bad_cfg.output
    bad_ckpt = runner.invoke(app, ["kitchen", "--task", "switch_on_light", "--eval-shift", "light",
                                   "--eval-shift-checkpoint", "middle"])
    assert bad_ckpt.exit_code == 2 and "eval_shift_checkpoint must be one of best, final, both" in bad_ckpt.output
    listed = runner.invoke(app, ["shifts"])
    assert listed.exit_code == 0 and all(n in listed.output for n in ("camera", "light", "texture", "distractor",
                                                                     "kettle", "outside"))


@pytest.mark.slow
def test_cli_evaluate_shift_and_kitchen_eval_shift(tmp_path, fake_demos, monkeypatch) -> None:
    rec, run_dir = _fake_run(tmp_path, monkeypatch)
    runner = CliRunner()
    res = runner.invoke(app, ["evaluate", str(run_dir), "--episodes", "2", "--shift", "light=0.3"])
    assert res.exit_code == 0, res.output
    assert "rclip-bench shift-table" in res.output
    assert sorted(p.name for p in run_dir.glob("eval-*")) == ["eval-0-2-best-light0.3.json",
                                                            "eval-0-2-final-light0.3.json"]
    light = (run_dir / "eval-0-2-best-light0.3.json").read_text()
    # --eval-shift: evaluation only, so the run id is the same and the finished run is reused, then re-tested
    cfg = _tiny(tmp_path, encoder="random", eval_shift="kettle=0.05;light=0.3")
    assert planned_runs(cfg)[0].run_ids == planned_runs(_tiny(tmp_path, encoder="random"))[0].run_ids
    (again,) = run_kitchen(cfg, progress=False)
    assert again.run_id == rec.run_id
    assert sorted(p.name for p in run_dir.glob("eval-*-kettle*")) == ["eval-0-2-best-kettle0.05.json",
                                                                     "eval-0-2-final-kettle0.05.json"]
    assert (run_dir / "eval-0-2-best-light0.3.json").read_text() == light  # the same path: reused, not redone
    assert set(shifted_records([tmp_path / "runs"])) == {"kettle=0.05", "light=0.3"}
    # a smaller budget: the first test episode, best checkpoint only; still the same run id
    small = _tiny(tmp_path, encoder="random", eval_shift="camera=0.01", eval_shift_episodes=1,
                  eval_shift_checkpoint="best")
    assert planned_runs(small)[0].run_ids == planned_runs(cfg)[0].run_ids
    run_kitchen(small, progress=False)
    assert sorted(p.name for p in run_dir.glob("eval-*-camera*")) == ["eval-0-1-best-camera0.01.json"]


# ------------------------------------------------------------------------------------------------- tables
def _record(enc: str, seed: int, outcomes: list[bool], task: str = "open_microwave") -> RunRecord:
    return seeded_record(enc, seed, outcomes, task)


def _shifted(rec: RunRecord, label: str, outcomes: list[bool], first: int = 0) -> RunRecord:
    return seeded_record(rec.encoder, rec.seed, outcomes, rec.task, first, shift=label)


def test_shift_table_on_hand_made_records(tmp_path) -> None:
    runs = tmp_path / "runs" / "records"
    canon = {"clip": [[True] * 8 + [False] * 2, [True] * 6 + [False] * 4],
             "proprio": [[True, False] * 5, [False, True] * 5]}
    shifted = {"clip": [[True] * 2 + [False] * 8, [True] * 1 + [False] * 9],
               "proprio": [[True, False] * 5, [False, True] * 5]}
    for enc in canon:
        for seed, (c, s) in enumerate(zip(canon[enc], shifted[enc])):
            rec = _record(enc, seed, c)
            write_record(runs / rec.run_id / "record.json", rec)
            # the shifted episodes in two files (episodes 0-4 and 5-9), merged per test seed by the table
            for first in (0, 5):
                write_record(runs / rec.run_id / evaluation_name(first, 5, "best", "camera0.05"),
                             _shifted(rec, "camera=0.05", s[first:first + 5], first))
            if enc == "clip":  # a second shift tested on the first 5 test episodes only
                write_record(runs / rec.run_id / evaluation_name(0, 5, "best", "light0.5"),
                             _shifted(rec, "light=0.5", [True] + [False] * 4))
    before = [r.to_dict() for r in load_records([tmp_path / "runs"])]
    paths = build_shift_tables([tmp_path / "runs"], tmp_path / "out", n_resamples=999)
    assert [r.to_dict() for r in load_records([tmp_path / "runs"])] == before  # the canonical records are untouched
    table = list(csv.DictReader(paths["csv"].open()))
    light = [r for r in table if r["shift"] == "light=0.5"]
    assert [r["encoder"] for r in light] == ["clip"]  # the floor was not tested under it
    # paired on the 5 episodes both have (canonical 100% there, 70% over all 10): -80 pp
    assert float(light[0]["canonical_success_same_episodes"]) == 1.0 and light[0]["drop_pp"] == "-80.0"
    rows = {r["encoder"]: r for r in table if r["shift"] == "camera=0.05"}
    # clip: 70% canonical, 15% shifted, paired over the same 10 test episodes: -55 pp
    assert rows["clip"]["drop_pp"] == "-55.0" and float(rows["clip"]["success"]) == pytest.approx(0.15)
    assert float(rows["clip"]["ci_high_pp"]) < 0 and rows["clip"]["separated"] == "yes"
    assert rows["clip"]["episodes"] == "20" and rows["clip"]["runs"] == "2"
    assert float(rows["clip"]["canonical_success_same_episodes"]) == pytest.approx(0.7)
    assert float(rows["clip"]["retained"]) == pytest.approx(0.15 / 0.7, abs=1e-4)  # shifted / canonical, same episodes
    assert rows["proprio"]["role"] == "floor" and rows["proprio"]["drop_pp"] == "+0.0"
    assert rows["proprio"]["separated"] == "no" and rows["proprio"]["retained"] == "1.0000"
    # the floor's shifted outcomes are its canonical ones, episode for episode: every resample gives 1
    assert (rows["proprio"]["retained_ci_low"], rows["proprio"]["retained_ci_high"]) == ("1.0000", "1.0000")
    assert float(rows["clip"]["retained_ci_low"]) < 0.15 / 0.7 < float(rows["clip"]["retained_ci_high"]) < 1
    md = paths["md"].read_text()
    assert "| clip | 70.0% (n=2) | 15.0% (-55.0 pp [" in md and "proprio (floor)" in md and "camera=0.05" in md
    retained = md[md.index("## Retained fraction"):]
    assert "| proprio (floor) | 1.00 [1.00, 1.00] (n=20) | – |" in retained  # not tested under light=0.5
    assert "| clip | 0.21 [" in retained

    # the table folder carries its inputs: once the run folders are gone it alone rebuilds the same tables
    assert len(paths["records"].read_text().splitlines()) == 4
    assert len(paths["shifted"].read_text().splitlines()) == 6  # camera: 4 runs, light: the 2 clip runs
    moved = tmp_path / "published"
    moved.mkdir()
    for key in ("records", "shifted"):
        paths[key].rename(moved / paths[key].name)
    again = build_shift_tables([moved], tmp_path / "rebuilt", n_resamples=999)
    for key in ("md", "csv", "robustness_md", "robustness_csv"):
        assert again[key].read_text() == paths[key].read_text(), key
    assert shifted_records([moved])["camera=0.05"][0].outcomes == shifted_records([tmp_path / "runs"])["camera=0.05"][0].outcomes


def test_a_drop_pairs_only_the_runs_tested_under_the_shift() -> None:
    """Seed 1 was trained after the shifted re-test of seed 0: the drop compares seed 0 shifted with seed 0
    canonical (8/10 -> 2/10: -60 pp), not with the average of seeds 0 and 1 (which would give -30 pp)."""
    canon = [_record("clip", 0, [True] * 8 + [False] * 2), _record("clip", 1, [False] * 10)]
    shifted = {"camera=0.05": [_shifted(canon[0], "camera=0.05", [True] * 2 + [False] * 8)]}
    (cell,) = shift_cells(canon, shifted, n_resamples=99)
    assert cell.drop == pytest.approx(-0.6) and cell.canonical_paired == pytest.approx(0.8)
    assert cell.canonical == pytest.approx(0.4)  # the canonical column still covers every run


def test_shift_table_keeps_a_demo_shift_ablation_apart_from_the_plain_row(tmp_path) -> None:
    """Plain alpha and alpha trained with --demo-shift (same task, seed and test episodes) are two rows of the
    shift table, and robustness.md compares their drops: the question `--demo-shift` is asked."""
    runs = tmp_path / "runs" / "records"
    variant = "alpha +demo-shift camera=0.006,views=2"
    canon = {"alpha": [True] * 8 + [False] * 2, variant: [True] * 6 + [False] * 4}
    moved = {"alpha": [True] + [False] * 9, variant: [True] * 6 + [False] * 4}
    for row in canon:
        rec = _record("alpha", 0, canon[row])
        shift = _shifted(rec, "camera=0.003", moved[row])
        if row == variant:
            for r in (rec, shift):
                r.config["demo_shift"] = "camera=0.006,views=2"
            rec, shift = (replace(r, run_id="alpha-open_microwave-s0-dshift") for r in (rec, shift))
        write_record(runs / rec.run_id / "record.json", rec)
        write_record(runs / rec.run_id / evaluation_name(0, 10, "best", "camera0.003"), shift)
    paths = build_shift_tables([tmp_path / "runs"], tmp_path / "out", n_resamples=999)
    cells = {r["encoder"]: r for r in csv.DictReader(paths["csv"].open())}
    assert set(cells) == {"alpha", variant}
    assert (cells["alpha"]["drop_pp"], cells[variant]["drop_pp"]) == ("-70.0", "+0.0")
    assert float(cells["alpha"]["retained"]) == pytest.approx(1 / 8, abs=1e-4)
    assert cells[variant]["retained"] == "1.0000"
    pair = next(csv.DictReader(paths["robustness_csv"].open()))
    assert {pair["a"], pair["b"]} == {"alpha", variant} and pair["units"] == "10"
    # the variant's drop is 70 pp smaller, on the same 10 test episodes
    assert abs(float(pair["diff_pp"])) == pytest.approx(70.0)


def test_a_shifted_bundle_tabulates_one_shift_at_a_time(tmp_path) -> None:
    """One run's re-tests under two shifts are two records (before: one, the run id deduplicated them), a table of
    both refuses with the --where clauses, and `--where shift=...` tables one shift, its rows paired."""
    from rclip_policy.eval.groups import settings_groups
    from rclip_policy.eval.records import write_bundle

    plain = [_shifted(_record(e, 0, []), sh, o) for e, sh, o in
             [("clip", "camera=0.003", [False] * 4), ("clip", "light=0.1", [True] * 4),
              ("proprio", "camera=0.003", [True, True, False, False]), ("proprio", "light=0.1", [True] * 4)]]
    bundle = write_bundle(tmp_path / "shifted.jsonl", plain)
    recs = load_records([bundle])
    assert len(recs) == 4
    assert sorted(dict(w)["shift"] for w in settings_groups(recs)) == ["camera=0.003", "light=0.1"]
    runner = CliRunner()
    mixed = runner.invoke(app, ["table", str(bundle), "--out", str(tmp_path / "t0")])
    assert mixed.exit_code != 0 and "--where shift=camera=0.003 (2 records)" in mixed.output
    one = runner.invoke(app, ["table", str(bundle), "--where", "shift=camera=0.003", "--out", str(tmp_path / "t1")])
    assert one.exit_code == 0, one.output
    rows = {r["encoder"]: r["mean_pct"] for r in csv.DictReader((tmp_path / "t1" / "main.csv").open())
            if r["task"] == "open_microwave"}
    assert rows == {"clip": "0.0", "proprio": "50.0"}
