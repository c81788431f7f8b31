"""Choosing records by setting (``--where``): the clauses, the errors, the collision message, the CLI and the
sweep's per-point table commands, on hand-made records."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from rclip_policy.cli import app
from rclip_policy.eval.records import RunRecord, config_hash, load_records, record_path, run_id, write_record
from rclip_policy.eval.select import (
    distinguishing_settings,
    parse_where,
    select_records,
    settings_of,
    where_flags,
)
from rclip_policy.eval.tables import build_tables

runner = CliRunner()


def rec(encoder: str, seed: int, mount: float, steps: int = 100, outcomes=(True, False)) -> RunRecord:
    cfg = {"encoder": encoder, "mount_shift": mount, "camera": "default", "bc": {"steps": steps, "hidden": [8, 8]},
           "weights": f"shipped:{encoder}", "details": {"test_seeds": [1000000, 1000001], "best_step": steps}}
    return RunRecord(encoder=encoder, task="open_microwave", seed=seed, config=cfg, commit="abc1234",
                     versions={}, outcomes=list(outcomes), eval_curve=[], timings={}, best_success=0.5,
                     final_success=0.5, which_checkpoint="best",
                     run_id=run_id(encoder, "open_microwave", seed, config_hash(cfg)))


def sweep_records() -> list[RunRecord]:
    """A sweep over mount_shift 0.04 / 0.1: clip and alpha, seeds 0-1."""
    return [rec(e, s, m) for m in (0.04, 0.1) for e in ("clip", "alpha") for s in (0, 1)]


def test_settings_are_flattened_and_results_left_out() -> None:
    s = settings_of(rec("clip", 0, 0.1))
    assert s["bc.steps"] == 100 and s["bc.hidden"] == [8, 8] and s["mount_shift"] == 0.1
    assert not any(p.startswith("details") for p in s)


def test_where_clauses_parse_json_then_text_and_refuse_a_missing_equals() -> None:
    assert parse_where(["mount_shift=0.1", "camera=default", "bc.hidden=[8, 8]", "x=true"]) == [
        ("mount_shift", 0.1), ("camera", "default"), ("bc.hidden", [8, 8]), ("x", True)]
    with pytest.raises(ValueError, match="SETTING=VALUE"):
        parse_where(["mount_shift"])
    where = parse_where(["bc.hidden=[8,8]", "camera=default", "mount_shift=0.1"])
    assert parse_where(where_flags(where).replace("--where ", "").split()) == where  # flags round-trip


def test_select_keeps_the_matching_records_and_names_what_is_there() -> None:
    recs = sweep_records()
    kept = select_records(recs, parse_where(["mount_shift=0.1"]))
    assert len(kept) == 4 and {r.config["mount_shift"] for r in kept} == {0.1}
    assert len(select_records(recs, parse_where(["mount_shift=0.1", "bc.steps=100", "bc.hidden=[8,8]"]))) == 4
    assert select_records(recs, [("mount_shift", 0.1 + 1e-12)]) == kept  # numbers within 1e-9
    with pytest.raises(ValueError, match=r"no record has the setting 'mount'.*mount_shift"):
        select_records(recs, parse_where(["mount=0.1"]))
    with pytest.raises(ValueError, match=r"values of mount_shift in these records: 0.04, 0.1"):
        select_records(recs, parse_where(["mount_shift=0.2"]))
    with pytest.raises(ValueError, match="no record matches every --where clause together"):
        select_records([rec("clip", 0, 0.1, steps=5), rec("clip", 1, 0.04, steps=7)],
                       parse_where(["mount_shift=0.1", "bc.steps=7"]))


def test_distinguishing_settings_name_the_swept_one_only() -> None:
    recs = sweep_records()
    groups = {"mount_shift=0.04": recs[:4], "mount_shift=0.1": recs[4:]}
    # the encoder and its weights vary inside each group, bc.steps is the same everywhere: neither tells them apart
    assert distinguishing_settings(groups) == {"mount_shift=0.04": [("mount_shift", 0.04)],
                                               "mount_shift=0.1": [("mount_shift", 0.1)]}


def test_two_settings_in_one_cell_is_an_error_that_says_which_where_to_add(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"different settings.*--where mount_shift=0.04 or --where mount_shift=0.1"):
        build_tables(sweep_records(), tmp_path / "t", n_resamples=99)
    twice = rec("clip", 0, 0.1)
    with pytest.raises(ValueError, match="same settings"):
        build_tables([twice, rec("clip", 0, 0.1, outcomes=(False, False))], tmp_path / "u", n_resamples=99)


def test_table_and_power_cli_take_where(tmp_path) -> None:
    runs = tmp_path / "runs"
    for r in sweep_records():
        write_record(record_path(runs / "records", r.run_id), r)
    res = runner.invoke(app, ["table", str(runs), "--out", str(tmp_path / "all")], env={"COLUMNS": "200"})
    assert res.exit_code == 1 and "--where mount_shift=0.04" in res.output, res.output  # no traceback: a hint
    res = runner.invoke(app, ["table", str(runs), "--where", "mount_shift=0.1", "--out", str(tmp_path / "m10")],
                        env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    tabled = load_records([tmp_path / "m10" / "records.jsonl"])
    assert len(tabled) == 4 and {r.config["mount_shift"] for r in tabled} == {0.1}
    res = runner.invoke(app, ["table", str(runs), "--where", "mount_shift=0.2", "--out", str(tmp_path / "x")],
                        env={"COLUMNS": "200"})
    assert res.exit_code == 2 and "0.04, 0.1" in res.output and not (tmp_path / "x").exists()
    res = runner.invoke(app, ["power", str(runs), "--where", "mount_shift=0.04"], env={"COLUMNS": "200"})
    assert res.exit_code == 0 and "| alpha | clip |" in res.output, res.output


def test_the_sweep_prints_one_table_command_per_grid_point() -> None:
    from rclip_policy.cli.sweep import _table_hint

    recs = sweep_records()
    points = {"mount_shift=0.04": recs[:4], "mount_shift=0.1": recs[4:]}
    assert _table_hint(["runs"], points) == (
        "rclip-bench table runs --where mount_shift=0.04 --out runs/tables-mount_shift-0.04; "
        "rclip-bench table runs --where mount_shift=0.1 --out runs/tables-mount_shift-0.1")
    assert _table_hint(["runs"], {"": recs[4:]}) == "rclip-bench table runs"  # one point: the plain command
