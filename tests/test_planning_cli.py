"""`rclip-bench plan` in-process: a one-step, four-sample smoke through the real CLI (records, resume, table),
and bad input refused before any work."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from fakes import FakeEncoder
from rclip_policy.cli import app
from rclip_policy.encoders import register_encoder, unregister_encoder
from rclip_policy.eval.records import load_records

runner = CliRunner()
ENV = {"COLUMNS": "200"}
TINY_PLAN = ["--task", "open_microwave", "--episodes", "1", "--samples", "4", "--horizon", "1",
             "--episode-length", "1"]


@pytest.fixture
def fake_plugin():
    register_encoder("plan-fake")(lambda: FakeEncoder(frame_text=True))
    yield "plan-fake"
    unregister_encoder("plan-fake")


@pytest.mark.render
def test_one_step_four_sample_plan_writes_records_resumes_and_tabulates(tmp_path, fake_plugin):
    out = tmp_path / "runs"
    res = runner.invoke(app, ["plan", "--encoder", fake_plugin, *TINY_PLAN, "--out", str(out)], env=ENV)
    assert res.exit_code == 0, res.output
    (rec,) = load_records([out])
    assert rec.encoder == "plan-fake (pre-trained)" and rec.task == "open_microwave" and len(rec.outcomes) == 1
    details = rec.config["details"]
    assert details["episode_lengths"] == [1] and details["part_counts"]["render"] == 4
    assert details["part_counts"]["physics"] == 4  # four samples of one step each
    again = runner.invoke(app, ["plan", "--encoder", fake_plugin, *TINY_PLAN, "--out", str(out)], env=ENV)
    assert again.exit_code == 0 and load_records([out])[0].run_id == rec.run_id  # resumed: nothing new
    floor = runner.invoke(app, ["plan", "--reward", "none", *TINY_PLAN, "--out", str(out)], env=ENV)
    assert floor.exit_code == 0, floor.output
    table = runner.invoke(app, ["table", str(out), "--out", str(tmp_path / "tables")], env=ENV)
    assert table.exit_code == 0, table.output
    main = (tmp_path / "tables" / "main.md").read_text()
    assert "plan-fake (pre-trained)" in main and "warm start only (floor)" in main


@pytest.mark.parametrize(("args", "message"), [
    (["--encoder", "clipp"], "unknown encoder 'clipp'; valid encoders: clip"),
    (["--encoder", "clip", "--task", "open_fridge"], "unknown task 'open_fridge'"),
    (["--encoder", "clip", "--samples", "0"], "samples must be >= 1"),
    (["--encoder", "clip", "--horizon", "60"], "horizon 60 is longer than the episode"),
    (["--encoder", "clip", "--head", "mlp"], "unknown head 'mlp'; valid heads: identity, liv"),
    ([], "--reward liv needs --encoder"),
    (["--reward", "oracle", "--warm-start", "grasp"], "unknown warm start 'grasp'; valid warm starts: approach, reach"),
])
def test_bad_input_is_refused_before_any_work(tmp_path, args, message):
    res = runner.invoke(app, ["plan", *args, "--out", str(tmp_path / "runs")], env=ENV)
    assert res.exit_code == 2 and message in " ".join(res.output.split()), res.output
    assert not (tmp_path / "runs").exists()


def test_an_encoder_without_image_space_text_is_refused_before_planning(tmp_path):
    class OtherTextSpace(FakeEncoder):
        text_in_image_space = False  # e.g. an image model paired with another model's text tower

    register_encoder("plan-other-text")(OtherTextSpace)
    try:
        res = runner.invoke(app, ["plan", "--encoder", "plan-other-text", *TINY_PLAN, "--out", str(tmp_path)], env=ENV)
    finally:
        unregister_encoder("plan-other-text")
    assert res.exit_code == 2 and "no image-text similarity" in " ".join(res.output.split()), res.output
    assert not (tmp_path / "records").exists()
