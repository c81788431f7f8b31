"""Run records (atomic write, errors naming the file, resume bookkeeping) and tables rebuilt from them."""

from __future__ import annotations

import csv
import json
import os
from dataclasses import replace

import pytest

from rclip_policy.eval.records import (
    RecordError,
    RunRecord,
    config_hash,
    is_done,
    load_records,
    read_bundle,
    read_record,
    record_path,
    restore_bundle,
    run_id,
    write_bundle,
    write_record,
)
from rclip_policy.eval.tables import build_tables


def make(encoder: str, task: str, seed: int, outcomes: list[bool], **kw) -> RunRecord:
    cfg = {"bc": {"steps": 100}, "encoder": encoder}
    return RunRecord(encoder=encoder, task=task, seed=seed, config=cfg, commit="abc123",
                     versions={"torch": "2.14.1"}, outcomes=outcomes, eval_curve=[(50, 0.25), (100, 0.5)],
                     timings={"train": 1.5}, best_success=0.5, final_success=0.5, which_checkpoint="best",
                     run_id=run_id(encoder, task, seed, config_hash(cfg)), **kw)


def test_round_trip_and_no_temp_left(tmp_path) -> None:
    r = make("clip", "open_microwave", 0, [True, False, True])
    path = write_record(record_path(tmp_path, r.run_id), r)
    assert path == tmp_path / r.run_id / "record.json"
    assert read_record(path) == r and read_record(path).success == pytest.approx(2 / 3)
    assert os.listdir(path.parent) == ["record.json"]
    assert json.loads(path.read_text())["eval_curve"] == [[50, 0.25], [100, 0.5]]


def test_atomic_write_keeps_old_record_on_failure(tmp_path, monkeypatch) -> None:
    path = tmp_path / "record.json"
    old = make("clip", "open_microwave", 0, [True])
    write_record(path, old)

    def boom(src, dst):
        raise OSError("disk full")

    from rclip_policy.common import io as io_mod  # records are written through the one atomic-write helper

    monkeypatch.setattr(io_mod.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        write_record(path, make("clip", "open_microwave", 0, [False, False]))
    assert read_record(path) == old  # the previous record survives intact
    assert os.listdir(tmp_path) == ["record.json"]  # and the temp file is gone


def test_corrupt_and_incomplete_records_name_the_file(tmp_path) -> None:
    good = make("clip", "open_microwave", 0, [True])
    write_record(tmp_path / "good" / "record.json", good)
    bad = tmp_path / "bad" / "record.json"
    bad.parent.mkdir()
    bad.write_text(json.dumps(good.to_dict())[:40])  # truncated JSON
    with pytest.raises(RecordError, match=str(bad)):
        load_records([tmp_path])
    d = good.to_dict()
    del d["outcomes"]
    bad.write_text(json.dumps(d))
    with pytest.raises(RecordError, match=r"bad/record\.json.*missing field\(s\) outcomes"):
        load_records([tmp_path])
    d = good.to_dict() | {"outcomes": [1, 0]}
    bad.write_text(json.dumps(d))
    with pytest.raises(RecordError, match="booleans"):
        load_records([bad])
    with pytest.raises(RecordError, match="no such record"):
        load_records([tmp_path / "nowhere"])


def test_run_id_hash_and_resume(tmp_path) -> None:
    assert config_hash({"a": 1, "b": [1, 2]}) == config_hash({"b": [1, 2], "a": 1})
    assert config_hash({"a": 1}) != config_hash({"a": 2})
    rid = run_id("alpha clip/b16", "open_microwave", 2, "0123456789")
    assert rid == "alpha-clip-b16__open_microwave__s2__0123456789"
    assert run_id("a__b", "t", 0, "h") == "a_b__t__s0__h"  # "__" stays a separator only
    r = make("clip", "slide_cabinet", 1, [True])
    assert not is_done(tmp_path, r.run_id)
    write_record(record_path(tmp_path, r.run_id), r)
    assert is_done(tmp_path, r.run_id)
    record_path(tmp_path, r.run_id).write_text("{")  # damaged after the fact: rerun it
    assert not is_done(tmp_path, r.run_id)


def test_load_records_from_files_run_dirs_and_sweeps(tmp_path) -> None:
    recs = [make("robotic", "open_microwave", 1, [True]), make("clip", "open_microwave", 0, [False]),
            make("clip", "open_microwave", 1, [True])]
    for r in recs:
        write_record(record_path(tmp_path / "sweep", r.run_id), r)
    loaded = load_records([tmp_path / "sweep"])
    assert [(r.encoder, r.seed) for r in loaded] == [("clip", 0), ("clip", 1), ("robotic", 1)]
    one_dir = tmp_path / "sweep" / recs[0].run_id
    assert load_records([one_dir, one_dir / "record.json"]) == [recs[0]]  # de-duplicated


def _table_records() -> list[RunRecord]:
    T, F = True, False
    return [
        make("clip", "open_microwave", 0, [T, T, F, F]),  # 0.50
        make("clip", "open_microwave", 1, [T, F, F, F]),  # 0.25
        make("clip", "slide_cabinet", 0, [T, T, T, T]),
        make("clip", "slide_cabinet", 1, [T, T, T, T]),
        make("robotic", "open_microwave", 0, [T, T, T, F]),  # 0.75
        make("robotic-notriplet", "open_microwave", 0, [T, F, F, F]),  # 0.25
        make("expert", "open_microwave", 0, [T, T, T, T]),
        make("proprio", "open_microwave", 0, [F, F, F, F]),
    ]


def _md_rows(text: str) -> dict[str, list[str]]:
    rows = [line.strip("|").split("|") for line in text.splitlines() if line.startswith("| ")]
    return {cells[0].strip(): [c.strip() for c in cells[1:]] for cells in rows}


def test_tables_from_stored_records(tmp_path) -> None:
    for r in _table_records():
        write_record(record_path(tmp_path / "runs", r.run_id), r)
    paths = build_tables(load_records([tmp_path / "runs"]), tmp_path / "tables", n_resamples=999)
    assert set(paths) == {"main_md", "main_csv", "final_md", "final_csv", "ablation_md", "ablation_csv", "plot",
                          "curve", "records", "pairwise_md", "pairwise_csv"}
    assert paths["main_md"].read_text().startswith("Checkpoint: best on the validation seeds.")
    assert paths["curve"].read_bytes()[:4] == b"\x89PNG"
    rows = _md_rows(paths["main_md"].read_text())
    assert rows["encoder"] == ["open_microwave", "slide_cabinet", "aggregate mean", "aggregate IQM"]
    # order: encoders sorted, then ceiling, then floor
    assert list(rows)[1:] == ["clip", "robotic", "robotic-notriplet", "expert (ceiling)", "proprio (floor)"]
    clip_mw, clip_sc, clip_mean, clip_iqm = rows["clip"]
    assert clip_mw.startswith("37.5 ± 12.5 [") and clip_mw.endswith("] n=8")
    assert clip_sc == "100.0 ± 0.0 [100.0, 100.0] n=8"
    # aggregate over runs (0.5, 0.25, 1, 1): mean 0.6875; IQM = mean(0.5, 1) = 0.75
    assert clip_mean.startswith("68.8 [") and clip_iqm.startswith("75.0 [")
    assert rows["expert (ceiling)"][:2] == ["100.0 ± 0.0 [100.0, 100.0] n=4", "–"]
    assert rows["proprio (floor)"][2] == "0.0 [0.0, 0.0] (1/2 tasks)"

    with paths["main_csv"].open() as fh:
        csv_rows = {(r["encoder"], r["task"]): r for r in csv.DictReader(fh)}
    assert csv_rows[("clip", "open_microwave")]["mean_pct"] == "37.5"
    assert csv_rows[("clip", "open_microwave")]["n_episodes"] == "8"
    assert csv_rows[("clip", "aggregate")]["iqm_pct"] == "75.0"
    assert csv_rows[("expert", "open_microwave")]["role"] == "ceiling"

    ablation = _md_rows(paths["ablation_md"].read_text())
    assert ablation["open_microwave"][2] == "+50.0"  # 75.0 with triplet vs 25.0 without
    assert ablation["open_microwave"][1].startswith("75.0 ± 0.0 [")
    assert ablation["aggregate mean (1 common tasks)"][2] == "+50.0"
    with paths["ablation_csv"].open() as fh:
        abl_csv = {r["task"]: r for r in csv.DictReader(fh)}
    assert (abl_csv["open_microwave"]["without_mean_pct"], abl_csv["open_microwave"]["with_mean_pct"]) == (
        "25.0", "75.0")
    assert abl_csv["open_microwave"]["delta_pp"] == "+50.0" and abl_csv["open_microwave"]["with_n_episodes"] == "4"
    assert paths["plot"].read_bytes()[:4] == b"\x89PNG"


def test_tables_without_optional_rows_and_duplicates(tmp_path) -> None:
    recs = [make("clip", "open_microwave", 0, [True, False])]
    paths = build_tables(recs, tmp_path, n_resamples=99)
    assert "ablation_md" not in paths and "pairwise_md" not in paths  # one row: nothing to compare
    assert "ceiling" not in paths["main_md"].read_text()
    with pytest.raises(ValueError, match="two records for row=clip task=open_microwave seed=0"):
        build_tables(recs + [make("clip", "open_microwave", 0, [True])], tmp_path)


def test_final_checkpoint_table_uses_final_outcomes(tmp_path) -> None:
    """The best-checkpoint table reads ``outcomes``; the final one ``details.final_outcomes`` (expert rows as they are)."""
    bc = make("clip", "open_microwave", 0, [True, True, False, False])
    bc.config["details"] = {"final_outcomes": [False, False, False, True]}
    expert = make("expert", "open_microwave", 0, [True, True, True, False])
    paths = build_tables([bc, expert], tmp_path, n_resamples=99)
    best, final = _md_rows(paths["main_md"].read_text()), _md_rows(paths["final_md"].read_text())
    assert best["clip"][0].startswith("50.0 ± 0.0") and final["clip"][0].startswith("25.0 ± 0.0")
    assert best["expert (ceiling)"][0] == final["expert (ceiling)"][0]
    assert paths["final_md"].read_text().startswith("Checkpoint: final (last BC step).")
    with paths["final_csv"].open() as fh:
        assert {r["encoder"]: r["mean_pct"] for r in csv.DictReader(fh) if r["task"] == "open_microwave"} == {
            "clip": "25.0", "expert": "75.0"}


def test_published_tables_rebuild_from_their_bundle(tmp_path) -> None:
    """The table folder's ``records.jsonl`` alone rebuilds the same tables (run folders are not committed)."""
    recs = _table_records()
    for r in recs:
        write_record(record_path(tmp_path / "runs", r.run_id), r)
    first = build_tables(load_records([tmp_path / "runs"]), tmp_path / "published", n_resamples=999)
    assert first["records"] == tmp_path / "published" / "records.jsonl"
    assert first["records"].stat().st_mode & 0o777 == 0o644  # readable by others (mkstemp's default is 0600)
    assert len(first["records"].read_text().splitlines()) == len(recs)
    again = load_records([tmp_path / "published"])  # a folder: found by name
    assert again == load_records([tmp_path / "runs"]) == load_records([first["records"]])
    second = build_tables(again, tmp_path / "rebuilt", n_resamples=999)
    for name in ("main_md", "main_csv", "final_md", "ablation_md"):
        assert second[name].read_text() == first[name].read_text(), name
    # the bundle and the runs it came from: each run counted once, so no "two records" error
    assert len(load_records([tmp_path / "runs", first["records"]])) == len(recs)


def test_corrupt_bundle_names_file_and_line(tmp_path) -> None:
    path = write_bundle(tmp_path / "records.jsonl", [make("clip", "open_microwave", 0, [True])])
    assert [r.outcomes for r in read_bundle(path)] == [[True]]
    path.write_text(path.read_text() + "{not json\n")
    with pytest.raises(RecordError, match=r"records.jsonl:2: cannot read run record"):
        load_records([path])
    path.write_text(json.dumps({"encoder": "clip"}) + "\n")
    with pytest.raises(RecordError, match=r"records.jsonl:1"):
        load_records([tmp_path])


def test_pairwise_differences_name_the_separated_pairs(tmp_path) -> None:
    """alpha always succeeds, clip never, the floor half the time: alpha - clip = +100 pp with a point CI."""
    recs = [make("alpha", t, s, [True, True]) for t in ("open_microwave", "slide_cabinet") for s in (0, 1)]
    recs += [make("clip", t, s, [False, False]) for t in ("open_microwave", "slide_cabinet") for s in (0, 1)]
    recs += [make("proprio", "open_microwave", s, [s == 0, s == 0]) for s in (0, 1)]  # 100%, 0%: mean 50%
    recs += [make("expert", "open_microwave", 0, [True, True])]
    paths = build_tables(recs, tmp_path, n_resamples=999)
    with paths["pairwise_csv"].open() as fh:
        rows = {(r["a"], r["b"]): r for r in csv.DictReader(fh)}
    assert set(rows) == {("alpha", "proprio"), ("alpha", "clip"), ("proprio", "clip")}  # no ceiling, higher first
    assert (rows[("alpha", "clip")]["diff_pp"], rows[("alpha", "clip")]["ci_low_pp"]) == ("+100.0", "+100.0")
    assert rows[("alpha", "clip")]["common_tasks"] == "2" and rows[("alpha", "clip")]["separated"] == "yes"
    # the floor has one task: runs 1.0 and 0.0 -> resampled means 0, 0.5 or 1 -> alpha - floor CI [0, +100]
    assert (rows[("alpha", "proprio")]["diff_pp"], rows[("alpha", "proprio")]["common_tasks"]) == ("+50.0", "1")
    assert (rows[("alpha", "proprio")]["ci_low_pp"], rows[("alpha", "proprio")]["separated"]) == ("+0.0", "no")
    assert "| proprio (floor) | clip |" in paths["pairwise_md"].read_text()
    # Bonferroni over the 3 pairs: a 98.33% interval, never narrower than the plain one; the point CI stays
    for r in rows.values():
        assert float(r["bonferroni_ci_low_pp"]) <= float(r["ci_low_pp"])
        assert float(r["bonferroni_ci_high_pp"]) >= float(r["ci_high_pp"])
    assert rows[("alpha", "clip")]["separated_bonferroni"] == "yes"
    assert rows[("alpha", "proprio")]["separated_bonferroni"] == "no"
    assert "Bonferroni CI, 3 pairs" in paths["pairwise_md"].read_text() and "98.33%" in paths["pairwise_md"].read_text()


def test_success_bars_show_the_tables_intervals_and_the_checkpoint() -> None:
    """One seed has no std over seeds (0): the error bars are the bootstrap CI of the table, not that std."""
    from rclip_policy.eval.plots import bar_values, success_bars_figure
    from rclip_policy.eval.tables import summarize

    T, F = True, False
    s = summarize([make("clip", "open_microwave", 0, [T, F, T, F, T, F]), make("clip", "slide_cabinet", 0, [T] * 6)],
                  n_resamples=999)
    cell = s.cells[("clip", "open_microwave")]
    assert cell.std == 0.0 and cell.ci_high > cell.ci_low
    means, below, above = bar_values(s, "clip")
    assert means[0] == pytest.approx(50.0)
    assert below[0] == pytest.approx(100 * (cell.mean - cell.ci_low)) and below[0] > 0
    assert above[0] == pytest.approx(100 * (cell.ci_high - cell.mean)) and above[0] > 0
    assert (below[1], above[1]) == (0.0, 0.0)  # all successes: nothing to resample
    agg = s.aggregates["clip"]
    assert below[2] == pytest.approx(100 * (agg.mean - agg.mean_ci[0]))
    title = success_bars_figure(s, "final checkpoint").axes[0].get_title()
    assert "final checkpoint" in title and "95% bootstrap CI" in title


def test_planning_tables_say_there_is_no_checkpoint(tmp_path) -> None:
    """Planning records (`rclip-bench plan`, protocol "plan-N") have no trained policy: their tables must not claim a
    validation-selected checkpoint; BC records keep their checkpoint line."""
    plan = [make(enc, "open_microwave", 0, [False, True]) for enc in ("robotic (pre-trained)", "oracle")]
    for r in plan:
        r.config["protocol"] = "plan-1"
    paths = build_tables(plan, tmp_path / "plan", n_resamples=99)
    for key in ("main_md", "final_md", "pairwise_md"):
        text = paths[key].read_text()
        assert text.startswith("Planned episodes") and "Checkpoint" not in text.splitlines()[0]
    bc = build_tables([make("clip", "open_microwave", 0, [True]), make("alpha", "open_microwave", 0, [False])],
                      tmp_path / "bc", n_resamples=99)
    assert bc["main_md"].read_text().startswith("Checkpoint: best on the validation seeds.")
    assert bc["final_md"].read_text().startswith("Checkpoint: final")


def test_restore_bundle_puts_records_back_where_resume_finds_them(tmp_path) -> None:
    """A committed bundle restored into a run folder: its runs count as done, the rest of the folder is kept."""
    recs = [make("clip", "open_microwave", s, [True, s == 0]) for s in (0, 1)]
    bundle = write_bundle(tmp_path / "records.jsonl", recs)
    records_dir = tmp_path / "runs" / "records"
    newer = make("clip", "open_microwave", 1, [False, False, False])  # same run id, already in the folder
    write_record(record_path(records_dir, newer.run_id), newer)

    restored, kept = restore_bundle(bundle, records_dir)
    assert restored == [recs[0].run_id] and kept == [recs[1].run_id]
    assert all(is_done(records_dir, r.run_id) for r in recs)
    assert read_record(record_path(records_dir, recs[0].run_id)) == recs[0]
    assert read_record(record_path(records_dir, recs[1].run_id)).outcomes == [False] * 3  # the folder's own
    assert restore_bundle(bundle, records_dir) == ([], [r.run_id for r in recs])  # idempotent

    nameless = write_bundle(tmp_path / "nameless.jsonl", [replace(recs[0], run_id="")])
    with pytest.raises(RecordError, match=r"nameless.jsonl: record\(s\) \[1\] have no run_id"):
        restore_bundle(nameless, records_dir)


def test_restore_cli_then_sweep_dry_run_counts_the_restored_run_as_finished(tmp_path) -> None:
    from typer.testing import CliRunner

    from rclip_policy.cli import app
    from rclip_policy.pipeline import KitchenRunConfig, planned_runs

    cfg = KitchenRunConfig(encoder="proprio", tasks=("slide_cabinet",), seeds=(0,), out=tmp_path / "runs")
    (rid,) = planned_runs(cfg)[0].run_ids.values()
    bundle = write_bundle(tmp_path / "records.jsonl", [RunRecord("proprio", "slide_cabinet", 0, {}, "c", {}, [True],
                                                                 run_id=rid)])
    runner = CliRunner()
    res = runner.invoke(app, ["restore", str(bundle), "--out", str(tmp_path / "runs")], env={"COLUMNS": "200"})
    assert res.exit_code == 0 and "1 record(s) restored" in res.output, res.output
    res = runner.invoke(app, ["sweep", "--encoder", "proprio", "--task", "slide_cabinet", "--seeds", "0-1",
                              "--out", str(tmp_path / "runs"), "--dry-run"], env={"COLUMNS": "200"})
    lines = [line for line in res.output.splitlines() if "proprio " in line]
    assert res.exit_code == 0 and len(lines) == 2, res.output
    assert [("finished" in line, rid in line) for line in lines] == [(True, True), (False, False)]
    res = runner.invoke(app, ["restore", str(tmp_path / "absent.jsonl")], env={"COLUMNS": "200"})
    assert res.exit_code == 1 and "absent.jsonl: no such bundle" in res.output


def test_versions_name_the_machine_cpu_cores_os_and_gl(monkeypatch) -> None:
    """Records say which machine made them: llvmpipe rendering and planning differ across CPUs."""
    from rclip_policy.common.provenance import cpu_model
    from rclip_policy.eval.records import collect_versions

    text = "processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) Gold 6140 @ 2.30GHz\n" \
           "processor\t: 1\nmodel name\t: something else\n"
    assert cpu_model(text) == "Intel(R) Xeon(R) Gold 6140 @ 2.30GHz"  # the first one, stripped
    monkeypatch.setattr("platform.processor", lambda: "arm")
    assert cpu_model("processor\t: 0\nmodel name\t:   \n") == "arm"  # empty names fall back to platform
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    versions = collect_versions(["torch"])
    assert versions["gl"] == "osmesa" and int(versions["cpu_count"]) >= 1
    assert versions["cpu"] and versions["os"] and versions["torch"] != "absent"


def test_tables_say_which_code_and_machines_made_them(tmp_path) -> None:
    """main.md names the records' commits and CPUs with counts, and warns when code versions are pooled."""
    from rclip_policy.eval.table_notes import provenance_line

    cpu = {"torch": "2.14.1", "cpu": "Xeon X"}
    recs = [make("clip", "open_microwave", 0, [True]), make("clip", "open_microwave", 1, [False]),
            replace(make("alpha", "open_microwave", 0, [True]), commit="f00dfeedbeef-dirty", versions=cpu)]
    line = provenance_line(recs)
    assert line == ("Made from 3 run records; code: abc123 (2), f00dfee-dirty (1); "
                    "CPU: not recorded (2), Xeon X (1). The records pool several code versions.\n\n")
    assert provenance_line(recs[:2]) == "Made from 2 run records; code: abc123 (2); CPU: not recorded (2).\n\n"
    paths = build_tables(recs[:2], tmp_path / "t", n_resamples=99)
    assert paths["main_md"].read_text().splitlines()[2] == "Made from 2 run records; code: abc123 (2); CPU: not recorded (2)."


def test_main_table_warns_when_cells_have_different_seed_counts(tmp_path) -> None:
    """A growing table (one task at 2 seeds, another at 1) says its aggregates are not comparable; a balanced one
    says nothing."""
    balanced = [make(e, t, s, [True, s == 0]) for e in ("clip", "alpha") for t in ("open_microwave", "slide_cabinet")
                for s in (0, 1)]
    text = build_tables(balanced, tmp_path / "b", n_resamples=99)["main_md"].read_text()
    assert "Unbalanced" not in text
    growing = [r for r in balanced if not (r.task == "slide_cabinet" and r.seed == 1)]
    text = build_tables(growing, tmp_path / "g", n_resamples=99)["main_md"].read_text()
    note = next(line for line in text.splitlines() if line.startswith("**Unbalanced:**"))
    assert "clip (1-2 seeds)" in note and "alpha (1-2 seeds)" in note
    fewer = [r for r in balanced if not (r.encoder == "alpha" and r.seed == 1)]  # alpha: 1 seed on every task
    assert "Unbalanced" not in build_tables(fewer, tmp_path / "f", n_resamples=99)["main_md"].read_text()


def test_policy_side_options_make_a_row_of_their_own() -> None:
    """``rows.policy_row``: the encoder, then each policy-side option the run config sets (defaults are absent)."""
    from rclip_policy.common.rows import policy_row

    assert policy_row("alpha", {"bc": {"steps": 100}}) == "alpha"
    assert policy_row("alpha", {"demo_shift": "camera=0.006,views=2"}) == "alpha +demo-shift camera=0.006,views=2"
    assert policy_row("clip", {"augment": "drq,color", "bc": {"input_noise": 1.0, "normalise": "block"}}) == \
        "clip +augment drq,color +bc-noise 1 +bc-norm block"
    assert policy_row("clip", {"bc": {"input_noise": 0.0, "normalise": "dim"}}) == "clip"  # the defaults spelt out


def test_an_ablation_row_sits_beside_the_plain_row_and_is_paired_with_it(tmp_path) -> None:
    """An alpha run trained with --demo-shift and a plain alpha run of the same task and seed are two rows (before:
    a collision in one cell), compared in pairwise.md on their shared test episodes."""
    plain = make("alpha", "open_microwave", 0, [True, True, False, False])
    shifted = make("alpha", "open_microwave", 0, [True, True, True, False])
    shifted.config["demo_shift"] = "camera=0.006,views=2"
    shifted = replace(shifted, run_id=run_id("alpha", "open_microwave", 0, config_hash(shifted.config)))  # its own id
    for r in (plain, shifted):
        r.config["details"] = {"test_seeds": [100, 101, 102, 103]}
    paths = build_tables([plain, shifted], tmp_path, n_resamples=99)
    rows = {r["encoder"]: r for r in csv.DictReader(paths["main_csv"].open()) if r["task"] == "open_microwave"}
    assert (rows["alpha"]["mean_pct"], rows["alpha +demo-shift camera=0.006,views=2"]["mean_pct"]) == ("50.0", "75.0")
    pair = next(csv.DictReader(paths["pairwise_csv"].open()))
    assert {pair["a"], pair["b"]} == {"alpha", "alpha +demo-shift camera=0.006,views=2"}
    assert pair["paired_units"] == "4" and pair["paired_diff_pp"] == "+25.0"
    assert [r.encoder for r in load_records([paths["records"]])] == ["alpha", "alpha"]  # the bundle keeps its records
