"""The CLI, in-process (typer's CliRunner): listings, bad input, a tiny demo collection."""

from typer.testing import CliRunner

from rclip_policy.cli import app

runner = CliRunner()


def test_tasks_lists_every_task_with_its_rule():
    res = runner.invoke(app, ["tasks"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    for slug in ("open_microwave", "open_left_door", "slide_cabinet", "switch_on_light", "turn_on_stove"):
        assert slug in res.output
    assert "< 0.3" in res.output


def test_unknown_task_is_a_clear_error():
    res = runner.invoke(app, ["demos", "--task", "open_fridge"], env={"COLUMNS": "200"})
    assert res.exit_code == 2
    assert "unknown task 'open_fridge'" in res.output and "switch_on_light" in res.output


def test_unknown_camera_is_a_clear_error():
    res = runner.invoke(app, ["demos", "--task", "slide_cabinet", "--camera", "ceiling"], env={"COLUMNS": "200"})
    assert res.exit_code == 2 and "valid cameras" in res.output


def test_demos_command_writes_a_dataset(tmp_path):
    res = runner.invoke(
        app, ["demos", "--task", "switch_on_light", "--episodes", "1", "--image-size", "32", "--out", str(tmp_path)]
    )
    assert res.exit_code == 0, res.output
    assert list((tmp_path / "rclip").glob("switch_on_light-*-v0/rclip.json"))


def test_encoders_lists_the_registry():
    res = runner.invoke(app, ["encoders"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    for name in ("clip", "alpha", "robotic", "random"):
        assert name in res.output


def test_table_without_records_says_what_to_do(tmp_path):
    res = runner.invoke(app, ["table", str(tmp_path)], env={"COLUMNS": "200"})
    assert res.exit_code == 1 and "rclip-bench kitchen" in res.output


def test_kitchen_out_that_is_a_file_is_a_clear_error(tmp_path):
    out = tmp_path / "runs"
    out.write_text("not a folder")
    res = runner.invoke(app, ["kitchen", "--encoder", "proprio", "--out", str(out)], env={"COLUMNS": "200"})
    assert res.exit_code == 2, res.output
    assert "is a file, not a folder" in res.output


def test_kitchen_bad_bc_widths_are_a_clear_error(tmp_path):
    res = runner.invoke(app, ["kitchen", "--encoder", "proprio", "--bc-hidden", "256,x", "--out", str(tmp_path)],
                        env={"COLUMNS": "200"})
    assert res.exit_code == 2, res.output
    assert "'256,256'" in res.output and not (tmp_path / "records").exists()


def test_reward_unknown_encoder_lists_valid_ones(tmp_path):
    res = runner.invoke(app, ["reward", "--encoders", "clip,dino", "--out", str(tmp_path)], env={"COLUMNS": "200"})
    assert res.exit_code == 2, res.output
    assert "dino" in res.output and "robotic" in res.output


def test_kitchen_task_each_is_one_policy_per_task_with_the_per_task_run_ids(tmp_path, monkeypatch):
    """``--task each`` = the five ``--task T`` runs (same run ids, so either resumes the other); ``all`` = one
    multi-task policy."""
    import dataclasses

    from rclip_policy import pipeline

    seen = []
    monkeypatch.setattr(pipeline, "run_kitchen", lambda cfg: seen.append(cfg) or [])
    monkeypatch.setattr(pipeline, "print_summary", lambda records: "")
    for task in ("each", "all", "slide_cabinet"):
        res = runner.invoke(app, ["kitchen", "--encoder", "proprio", "--task", task, "--out", str(tmp_path)])
        assert res.exit_code == 0, res.output
    each, multi, one = seen
    assert not each.multitask and multi.multitask and len(each.tasks) == len(multi.tasks) == 5
    each_units = pipeline.planned_runs(each)
    assert [u.tasks for u in each_units] == [(t,) for t in each.tasks]
    assert [u.tasks for u in pipeline.planned_runs(multi)] == [tuple(multi.tasks)]
    per_task = {t: pipeline.planned_runs(dataclasses.replace(one, tasks=(t,)))[0].run_ids[t] for t in each.tasks}
    assert {t: u.run_ids[t] for u in each_units for t in u.tasks} == per_task
