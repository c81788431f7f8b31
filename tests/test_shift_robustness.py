"""The difference of drops between encoders under a shift (``eval.robustness``, ``robustness.md`` of
``rclip-bench shift-table``), on hand-made records whose answers are worked out in the docstrings."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rclip_policy.cli import app
from rclip_policy.eval.evaluations import evaluation_name
from rclip_policy.eval.records import write_record
from rclip_policy.eval.shift_tables import build_shift_tables, shift_cells, shift_drop_differences

from fakes import seeded_record

TEXTURE = "texture=0.5"


def _run(root: Path, enc: str, seed: int, canon: list[int], shifted: list[int] | None, task: str = "open_microwave",
         first: int = 0, shift: str = TEXTURE) -> None:
    """One run folder: its canonical record and (unless ``shifted`` is None) its evaluation under ``shift``, both
    on test seeds EVAL0 + first onwards."""
    rec = seeded_record(enc, seed, canon, task, first)
    write_record(root / rec.run_id / "record.json", rec)
    if shifted is not None:
        write_record(root / rec.run_id / evaluation_name(first, len(shifted), "best", shift.replace("=", "")),
                     seeded_record(enc, seed, shifted, task, first, shift=shift))


def _build(tmp_path: Path, resamples: int = 999) -> tuple[str, list[dict[str, str]]]:
    paths = build_shift_tables([tmp_path / "runs"], tmp_path / "out", n_resamples=resamples)
    return paths["robustness_md"].read_text(), list(csv.DictReader(paths["robustness_csv"].open()))


def test_the_difference_of_drops_of_known_episodes(tmp_path) -> None:
    """One task, test seeds 0-3. alpha: seed 0 canonical 1110, shifted 1000; seed 1 canonical 1100, shifted 0001
    -> seed-averaged canonical (1, 1, .5, 0), shifted (.5, 0, 0, .5), drop per episode (-.5, -1, -.5, +.5), mean
    -0.375. clip: seed 0 canonical 1000, shifted 0000 -> drop (-1, 0, 0, 0), mean -0.25. dA - dB = -0.125 (per
    episode +.5, -1, -.5, +.5). clip's seed 1 (canonical 1111) has no shifted evaluation: it must not enter (with
    it clip's canonical would be (1, .5, .5, .5) and dA - dB +0.25). The floor and the ceiling are not compared."""
    runs = tmp_path / "runs"
    _run(runs, "alpha", 0, [1, 1, 1, 0], [1, 0, 0, 0])
    _run(runs, "alpha", 1, [1, 1, 0, 0], [0, 0, 0, 1])
    _run(runs, "clip", 0, [1, 0, 0, 0], [0, 0, 0, 0])
    _run(runs, "clip", 1, [1, 1, 1, 1], None)
    _run(runs, "proprio", 0, [1, 0, 1, 0], [1, 0, 1, 0])
    _run(runs, "expert", 0, [1, 1, 1, 1], [1, 1, 1, 1])
    md, rows = _build(tmp_path)
    (row,) = rows
    assert (row["shift"], row["a"], row["b"], row["units"], row["tasks"]) == (TEXTURE, "alpha", "clip", "4", "1")
    assert row["diff_pp"] == "-12.5" and (row["a_drop_pp"], row["b_drop_pp"]) == ("-37.5", "-25.0")
    assert float(row["a_canonical"]) == pytest.approx(0.625) and float(row["b_canonical"]) == pytest.approx(0.25)
    low, high = float(row["ci_low_pp"]), float(row["ci_high_pp"])
    assert -100 <= low < -12.5 < high <= 50  # within the per-episode contrasts, around the point
    # one pair: the Bonferroni interval is the plain one
    assert (row["bonferroni_pairs"], row["bonferroni_confidence"]) == ("1", "0.9500")
    assert (row["bonferroni_ci_low_pp"], row["bonferroni_ci_high_pp"]) == (row["ci_low_pp"], row["ci_high_pp"])
    assert row["separated"] == "no" and f"- {TEXTURE} (1 pair, Bonferroni 95.00%): no pair separated" in md
    assert "measurably more robust? No" in md


def test_the_bootstrap_pairs_the_four_quantities_on_the_same_test_seeds() -> None:
    """A: canonical all 1, shifted p; B: canonical 1 - p, shifted all 0. Each drops by 1 - p on every episode
    (a wide interval each), so per episode dA - dB = 0: one resample of the test seeds for all four gives exactly
    [0, 0]; resampling them independently would not."""
    p = [1, 0, 1, 1, 0, 0, 1, 0, 1, 1]
    canon = [seeded_record("a", 0, [1] * 10), seeded_record("b", 0, [1 - x for x in p])]
    shifted = {TEXTURE: [seeded_record("a", 0, p, shift=TEXTURE), seeded_record("b", 0, [0] * 10, shift=TEXTURE)]}
    ((pair,),) = shift_drop_differences(canon, shifted, n_resamples=999).values()
    assert (pair.diff, pair.ci, pair.family_ci, pair.units) == (0.0, (0.0, 0.0), (0.0, 0.0), 10)
    a, b = shift_cells(canon, shifted, n_resamples=999)
    assert a.drop == b.drop == pytest.approx(-0.4) and a.ci[1] - a.ci[0] > 0.3


def _clear_case(runs: Path) -> None:
    """Two tasks x 20 test seeds, canonical all 1 for all three. Shifted per task: alpha 18/20 (fails 0, 1),
    robotic 17/20 (fails 1, 2, 3), clip 2/20 -> drops -10, -15, -90 pp."""
    for task in ("open_microwave", "slide_cabinet"):
        _run(runs, "alpha", 0, [1] * 20, [0, 0] + [1] * 18, task)
        _run(runs, "robotic", 0, [1] * 20, [1, 0, 0, 0] + [1] * 16, task)
        _run(runs, "clip", 0, [1] * 20, [1, 1] + [0] * 18, task)


def test_a_clear_difference_is_separated_family_wise_and_named(tmp_path) -> None:
    """alpha - clip = -10 - (-90) = +80 pp and robotic - clip = +75 pp: separated at Bonferroni 1 - 0.05/3 over
    the 3 pairs; alpha - robotic = +5 pp (per task: -1 on one episode, +1 on two, 0 on the other 17) is not."""
    _clear_case(tmp_path / "runs")
    md, rows = _build(tmp_path)
    by_pair = {(r["a"], r["b"]): r for r in rows}
    assert list(by_pair) == [("alpha", "clip"), ("alpha", "robotic"), ("clip", "robotic")]
    assert [by_pair[k]["diff_pp"] for k in by_pair] == ["+80.0", "+5.0", "-75.0"]
    assert [by_pair[k]["separated_bonferroni"] for k in by_pair] == ["yes", "no", "yes"]
    assert all(r["bonferroni_confidence"] == f"{1 - 0.05 / 3:.4f}" and r["units"] == "40" for r in rows)
    ab = by_pair[("alpha", "robotic")]
    assert float(ab["bonferroni_ci_low_pp"]) <= float(ab["ci_low_pp"]) < 0 < float(ab["ci_high_pp"])
    assert (f"- {TEXTURE} (3 pairs, Bonferroni 98.33%): alpha's drop is smaller than clip's (80.0 pp less); "
            "robotic's drop is smaller than clip's (75.0 pp less) (family-wise).") in md
    assert ("measurably more robust? Yes, family-wise within its shift: alpha's drop is smaller than clip's under "
            f"{TEXTURE}; robotic's drop is smaller than clip's under {TEXTURE}.") in md
    assert _build(tmp_path)[0] == md  # seeded: the same table twice


def test_a_smaller_drop_from_a_lower_start_is_the_canonical_bound(tmp_path) -> None:
    """dino never succeeds (canonical 0%: it cannot drop), clip goes 100% -> 5%: dino - clip = +95 pp, separated,
    but dino ends no higher (0% vs 5%): the statement says it had less to lose and the answer is no."""
    runs = tmp_path / "runs"
    _run(runs, "dino", 0, [0] * 20, [0] * 20)
    _run(runs, "clip", 0, [1] * 20, [1] + [0] * 19)
    md, rows = _build(tmp_path)
    assert rows[0]["diff_pp"] == "-95.0" and rows[0]["separated_bonferroni"] == "yes"  # clip - dino
    assert ("dino's drop is smaller than clip's (95.0 pp less, but dino started lower (0.0% vs 100.0% canonical) "
            "and ends no higher (0.0% vs 5.0%): it had less to lose) (family-wise)") in md
    assert "measurably more robust? No: no difference of drops is separated family-wise under any shift beyond " \
           "the canonical bound. Separated, but only by the canonical bound: dino's drop is smaller than clip's" in md
    shifts = {r["encoder"]: r for r in csv.DictReader((tmp_path / "out" / "shifts.csv").open())}
    assert shifts["dino"]["retained"] == "nan" and float(shifts["clip"]["retained"]) == pytest.approx(0.05)


def test_no_common_episode_is_nothing_to_compare(tmp_path) -> None:
    """alpha was tested on test seeds 0-3, clip on 4-7: no (task, test seed) has all four quantities; a shift with
    one encoder has no pair at all."""
    runs = tmp_path / "runs"
    _run(runs, "alpha", 0, [1, 1, 0, 0], [0, 0, 0, 0])
    _run(runs, "clip", 0, [1, 1, 1, 0], [1, 0, 0, 0], first=4)
    _run(runs, "alpha", 1, [1, 0, 0, 0], [0, 0, 0, 0], shift="light=0.5")
    md, rows = _build(tmp_path)
    (row,) = rows
    assert (row["units"], row["diff_pp"], row["separated_bonferroni"]) == ("0", "", "")
    canon = [seeded_record("alpha", 0, [1] * 4), seeded_record("clip", 0, [1] * 4, first=4)]
    shifted = {TEXTURE: [seeded_record(e, 0, [0] * 4, first=f, shift=TEXTURE) for e, f in (("alpha", 0), ("clip", 4))]}
    ((pair,),) = shift_drop_differences(canon, shifted, n_resamples=99).values()
    assert math.isnan(pair.diff) and pair.units == 0 and not pair.separated_family
    assert f"- {TEXTURE}: nothing to compare" in md and "- light=0.5: nothing to compare" in md
    assert "measurably more robust? Nothing to compare" in md


def test_cli_shifts_table_writes_robustness(tmp_path) -> None:
    _clear_case(tmp_path / "runs")
    out = tmp_path / "tables"
    runner = CliRunner(env={"COLUMNS": "400"})  # the statement on one line
    res = runner.invoke(app, ["shifts", "--table", str(tmp_path / "runs"), "--out", str(out), "--resamples", "99"])
    assert res.exit_code == 0, res.output
    assert {p.name for p in out.iterdir()} == {"shifts.md", "shifts.csv", "robustness.md", "robustness.csv",
                                               "records.jsonl", "shifted.jsonl"}
    assert "measurably more robust? Yes" in (out / "robustness.md").read_text()
    assert "alpha's drop is smaller than clip's" in res.output and "robustness.md" in res.output
