"""Settings groups (``eval.groups``): ``table`` and ``power`` refuse records made under different protocols instead of
pooling them, and ``power`` leaves out pairs whose variances one seed cannot estimate."""

from dataclasses import replace

import pytest
from fakes import seeded_record
from typer.testing import CliRunner

from rclip_policy.cli import app
from rclip_policy.eval.groups import MixedSettingsError, check_one_group, settings_groups
from rclip_policy.eval.records import write_bundle

runner = CliRunner()


def _rec(encoder: str, seed: int, outcomes, **settings):
    r = seeded_record(encoder, seed, outcomes)
    return replace(r, config={**r.config, "protocol": 1, **settings}, run_id=f"{r.run_id}-{settings}")


def test_records_of_one_protocol_are_one_group_whatever_their_rows():
    recs = [_rec("clip", 0, [1, 0], demos=50, weights="a"), _rec("alpha", 0, [0, 0], demos=50, weights="b"),
            _rec("expert", 0, [1, 1])]  # the expert has no demos: it fits
    assert list(settings_groups(recs)) == [()]
    check_one_group(recs)  # no error


def test_demo_counts_and_planning_rows_are_separate_groups():
    a, b = _rec("clip", 0, [1, 0], demos=25), _rec("clip", 1, [1, 1], demos=50)
    expert = _rec("expert", 0, [1, 1])
    groups = settings_groups([a, b, expert])
    assert groups == {(("demos", 25),): [a, expert], (("demos", 50),): [b, expert]}
    plan = _rec("oracle", 0, [1, 0], protocol="plan-1")
    with pytest.raises(MixedSettingsError, match="2 different settings") as err:
        check_one_group([b, plan])
    assert "--where protocol=1 (1 records)" in str(err.value) and "--where protocol=plan-1" in str(err.value)


def test_records_of_the_original_expert_never_pool_with_v2s():
    """A record without ``expert`` (every committed one) was made by v1: on the microwave it is its own group
    beside v2's; on the slide cabinet, whose script v2 leaves alone, it fits either."""
    old, new = _rec("clip", 0, [1, 0]), _rec("clip", 1, [1, 1], expert="v2")
    slide = replace(_rec("clip", 0, [0, 0]), task="slide_cabinet")
    groups = settings_groups([old, new, slide])
    assert groups == {(("expert", "v1"),): [old, slide], (("expert", "v2"),): [new, slide]}
    with pytest.raises(MixedSettingsError, match="--where expert=v1 "):
        check_one_group([old, new])
    assert list(settings_groups([old, slide])) == [()]


def test_table_and_power_refuse_a_mix_naming_the_groups(tmp_path):
    recs = [_rec(e, s, [1, 0, 1, 0], demos=d) for e in ("clip", "alpha") for s in (0, 1) for d in (25, 50)]
    bundle = write_bundle(tmp_path / "records.jsonl", recs)
    for args in (["table", str(bundle), "--out", str(tmp_path / "t")], ["power", str(bundle)]):
        res = runner.invoke(app, args)
        assert res.exit_code == 1, res.output
        assert "--where demos=25 (4 records); --where demos=50 (4 records)" in res.stderr
    assert not (tmp_path / "t").exists()
    res = runner.invoke(app, ["power", str(bundle), "--where", "demos=50"])
    assert res.exit_code == 0, res.output


def test_power_leaves_out_pairs_with_one_seed_instead_of_printing_nan(tmp_path):
    one_seed = [_rec("clip", 0, [1, 1, 1, 1]), _rec("alpha", 0, [0, 0, 0, 0])]  # +100 pp on one seed each
    bundle = write_bundle(tmp_path / "one.jsonl", one_seed)
    res = runner.invoke(app, ["power", str(bundle)])
    assert res.exit_code == 1 and "power needs >= 2 seeds per row" in res.stderr, res.output
    assert "nan" not in res.output and "+100.0" not in res.output
    two = [_rec(e, s, o) for e, o in (("clip", [1, 0, 1, 1]), ("alpha", [0, 0, 1, 0])) for s in (0, 1)]
    res = runner.invoke(app, ["power", str(write_bundle(tmp_path / "two.jsonl", [*two, _rec("robotic", 0, [1] * 4)]))])
    assert res.exit_code == 0, res.output
    assert "2 pair(s) left out" in res.stderr and "robotic vs clip (1/2 seeds" in res.stderr
    assert "| clip | alpha |" in res.stdout and "robotic" not in res.stdout and "nan" not in res.stdout


def test_records_of_another_scene_never_pool_with_the_default_scenes():
    """An encoder record without ``scene`` was rendered in v1; light-arm's are their own group. The floor and
    ceiling rows see no frames: they fit both."""
    old, light = _rec("clip", 0, [1, 0]), _rec("clip", 1, [1, 1], scene="light-arm")
    floor, expert = _rec("proprio", 0, [0, 0]), _rec("expert", 0, [1, 1])
    groups = settings_groups([old, light, floor, expert])
    assert groups == {(("scene", "v1"),): [old, floor, expert], (("scene", "light-arm"),): [light, floor, expert]}
    assert list(settings_groups([old, floor, expert])) == [()]  # the committed tables: one group, as before
