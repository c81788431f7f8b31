"""The CLI, in-process (typer's CliRunner): listings, bad input, a tiny demo collection."""

from pathlib import Path

import numpy as np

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


def test_demos_command_writes_a_dataset(tmp_path, demo_dataset, monkeypatch):
    # The expert's episode is replayed from conftest's dataset (same task, size and noise; seed 0): the command,
    # staging and the Minari writing run for real; test_demos.py tests the real rollouts.
    import rclip_policy.data.demos as demos

    stored = {e.seed: e for e in demos.load_demos(demo_dataset[1])}
    monkeypatch.setattr(demos, "rollout_expert", lambda env, seed, noise, *_: stored[seed])
    res = runner.invoke(
        app, ["demos", "--task", "switch_on_light", "--demos", "1", "--image-size", "32", "--out", str(tmp_path)]
    )
    assert res.exit_code == 0, res.output
    (meta,) = (tmp_path / "rclip").glob("switch_on_light-*-v0/rclip.json")
    assert meta.parent.name == "switch_on_light-default-32px-noise010-seed0-n1-v0"  # the options reached it
    (ep,) = demos.load_demos(meta.parent)
    assert ep.seed == 0 and np.array_equal(ep.rgb, stored[0].rgb) and np.array_equal(ep.actions, stored[0].actions)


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

    seen = _given_configs(monkeypatch)
    monkeypatch.setattr(pipeline, "run_kitchen", lambda run: [])
    monkeypatch.setattr(pipeline, "print_summary", lambda records, **kw: "")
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


# ----------------------------------------------------------------------------------- listings a user reads
def test_listings_never_cut_the_names_a_user_types_when_piped():
    """Piped or in CI rich assumes 80 columns (or COLUMNS); names must still come out whole."""
    for width in ("40", "80"):
        res = runner.invoke(app, ["tasks"], env={"COLUMNS": width})
        assert res.exit_code == 0
        for slug in ("open_microwave", "open_left_door", "slide_cabinet", "switch_on_light", "turn_on_stove"):
            assert slug in res.output
        assert "lightswitchbaseroot" in res.output and "…" not in res.output
    res = runner.invoke(app, ["encoders"], env={"COLUMNS": "40"})
    assert res.exit_code == 0 and "…" not in res.output
    for name in ("robotic-notriplet", "robotic-clip-notriplet", "shipped:robotic-mini-notriplet"):
        assert name in res.output
    assert "source" in res.output and "built-in" in res.output


def test_help_says_what_the_tool_does():
    res = runner.invoke(app, ["--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    assert "Which frozen vision-language encoder gives the best robot policies?" in res.output
    assert "thin typer shell" not in res.output
    for command in ("tasks", "encoders", "kitchen", "table", "compare"):
        assert command in res.output


# ------------------------------------------------------------------------------ kitchen options = the config
def _kitchen_command():
    import typer.main

    return typer.main.get_command(app).commands["kitchen"]


def test_every_config_field_has_a_kitchen_option_with_its_default_and_bound():
    """The options are generated from KitchenRunConfig's settings; this fails when they drift apart."""
    import dataclasses

    from rclip_policy.cli import KITCHEN_DERIVED
    from rclip_policy.pipeline.config import KitchenRunConfig, settings

    options = {p.name: p for p in _kitchen_command().params if p.param_type_name == "option"}
    fields = settings(KitchenRunConfig)
    assert set(fields) == {f.name for f in dataclasses.fields(KitchenRunConfig)}  # every field declared
    for name, (default, s) in fields.items():
        if not s.cli:
            assert name in KITCHEN_DERIVED, f"{name} has no option and nothing sets it"
            continue
        opt = options.pop(name)
        assert opt.help == s.help, name
        assert opt.default == (s.show(default) if s.show and default is not None else default), name
        assert opt.min == s.min, name  # the same bound (None: none)
    assert set(options) == {"task", "smoke"}  # no option without a config field (--smoke: a preset of them)


def _capture(monkeypatch, records=()):
    from rclip_policy import pipeline

    seen = _given_configs(monkeypatch)
    monkeypatch.setattr(pipeline, "run_kitchen", lambda run: list(records))
    return seen


def _given_configs(monkeypatch) -> list:
    """The flat configs the kitchen command resolves (``pipeline.resolve_run``, once per command), in order."""
    from rclip_policy import pipeline

    seen, real = [], pipeline.resolve_run
    monkeypatch.setattr(pipeline, "resolve_run", lambda cfg: seen.append(cfg) or real(cfg))
    return seen


def test_kitchen_without_options_is_the_config_default(monkeypatch):
    from rclip_policy.pipeline import KitchenRunConfig

    seen = _capture(monkeypatch)
    res = runner.invoke(app, ["kitchen"], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert seen == [KitchenRunConfig()]


def test_kitchen_accepts_what_the_config_accepts(monkeypatch, tmp_path):
    seen = _capture(monkeypatch)
    res = runner.invoke(app, ["kitchen", "--encoder", "proprio", "--val-episodes", "0", "--seeds", "1-3",
                              "--bc-hidden", "64,32", "--horizon", "7", "--no-video", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    (cfg,) = seen
    assert (cfg.val_episodes, cfg.seeds, cfg.bc_hidden, cfg.horizon) == (0, (1, 2, 3), (64, 32), 7)


def test_kitchen_reversed_seed_range_is_named():
    res = runner.invoke(app, ["kitchen", "--encoder", "proprio", "--seeds", "3-1"], env={"COLUMNS": "200"})
    assert res.exit_code == 2 and "reversed" in res.output and "'1-3'" in res.output
    assert "must not be empty" not in res.output


def test_bad_arguments_are_refused_before_torch_is_imported():
    """A typo costs no heavy import: the cheap checks run first (a fresh interpreter, as a user's shell)."""
    import subprocess
    import sys

    code = ("import sys\nfrom typer.testing import CliRunner\nfrom rclip_policy.cli import app\n"
            "for args in (['--task', 'open_fridge'], ['--seeds', '3-1'], ['--episodes', '0'], ['--encoder', 'vip'],\n"
            "             ['--encoder', 'timm:resnet18@big'], ['--encoder', 'clip', '--text', 'bow']):\n"
            "    res = CliRunner().invoke(app, ['kitchen', *args])\n"
            "    assert res.exit_code == 2, res.output\n"
            "print(sorted(m for m in ('torch', 'open_clip', 'scipy') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr



def test_missing_weights_are_a_clean_error_without_a_progress_bar(tmp_path):
    res = runner.invoke(app, ["kitchen", "--encoder", "clip", "--weights", f"file:{tmp_path}/absent.safetensors",
                              "--out", str(tmp_path / "runs")], env={"COLUMNS": "200"})
    assert res.exit_code == 1, res.output
    assert res.output.startswith("error: ") and "absent.safetensors" in res.output
    assert "runs clip" not in res.output and "%|" not in res.output  # no bar before the message
    assert not (tmp_path / "runs").exists()

# ------------------------------------------------------------------------------------ what kitchen prints
def _record(encoder, task, seed, outcomes, final, run_id):
    from rclip_policy.eval.records import RunRecord

    details = {"final_outcomes": final, "best_step": 10, "final_step": 20}
    return RunRecord(encoder, task, seed, {"details": details}, "c", {}, outcomes, run_id=run_id)


def test_kitchen_prints_both_checkpoints_and_where_things_are(monkeypatch, tmp_path):
    from rclip_policy.eval.records import record_path, write_record
    from rclip_policy.pipeline import KitchenRunConfig, planned_runs

    cfg = KitchenRunConfig(encoder="proprio", tasks=("slide_cabinet",), out=tmp_path / "runs")
    rid = planned_runs(cfg)[0].run_ids["slide_cabinet"]
    rec = _record("proprio", "slide_cabinet", 0, [True, False, True, True], [False, False, True, False], rid)
    args = ["kitchen", "--encoder", "proprio", "--task", "slide_cabinet", "--out", str(tmp_path / "runs")]

    _capture(monkeypatch, [rec])
    res = runner.invoke(app, args, env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert "Best checkpoint" in res.output and "Final checkpoint" in res.output
    assert "75.0 [" in res.output and "25.0 [" in res.output  # best 3/4, final 1/4
    assert "± 0.0" not in res.output and "one seed" in res.output
    assert f"records: {tmp_path / 'runs' / 'records'}/ (1 new)" in res.output
    assert "reusing" not in res.output

    write_record(record_path(tmp_path / "runs" / "records", rid), rec)  # a rerun finds it finished
    res = runner.invoke(app, args, env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert "reusing 1 finished run record" in res.output and "all 1 reused" in res.output


# --------------------------------------------------------------------------------------- table, compare
def test_table_without_out_writes_next_to_the_runs_not_into_results(tmp_path, monkeypatch):
    from rclip_policy.eval.records import load_records, record_path, write_record

    monkeypatch.chdir(tmp_path)
    runs = tmp_path / "runs"
    recs = [_record("clip", "slide_cabinet", s, [True, False], [True, True], f"clip__slide_cabinet__s{s}__h")
            for s in (0, 1)]
    for r in recs:
        write_record(record_path(runs / "records", r.run_id), r)
    res = runner.invoke(app, ["table", str(runs)], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert (runs / "tables" / "main.md").is_file() and not (tmp_path / "results").exists()
    # the tables' own bundle is not read back: a record deleted from the runs leaves the next table
    (runs / "records" / recs[1].run_id / "record.json").unlink()
    assert runner.invoke(app, ["table", str(runs)]).exit_code == 0
    assert [r.seed for r in load_records([runs / "tables" / "records.jsonl"])] == [0]
    res = runner.invoke(app, ["table", str(runs / "records"), str(runs)], env={"COLUMNS": "200"})
    assert res.exit_code == 2 and "--out" in res.output  # several sources: say where


def test_compare_prints_old_to_new_per_encoder(tmp_path):
    from rclip_policy.eval.records import write_bundle

    T, F = True, False
    old = [_record("clip", "slide_cabinet", 0, [T, F, F, F], [F] * 4, "a"),
           _record("alpha", "slide_cabinet", 0, [T, T, F, F], [F] * 4, "b")]
    new = [_record("clip", "slide_cabinet", 0, [T, T, T, F], [T] * 4, "c"),
           _record("clip", "slide_cabinet", 1, [F] * 4, [F] * 4, "d")]  # seed 1 only in the new set
    write_bundle(tmp_path / "old.jsonl", old)
    write_bundle(tmp_path / "new.jsonl", new)
    res = runner.invoke(app, ["compare", str(tmp_path / "old.jsonl"), str(tmp_path / "new.jsonl")])
    assert res.exit_code == 0, res.output
    (row,) = [line for line in res.output.splitlines() if line.startswith("| clip")]
    assert "25 -> 75" in row and "+50.0 [" in row and "seeds [0]" in res.output
    assert "alpha" not in res.output.split("|---|")[1]  # only encoders in both sets
    final = runner.invoke(app, ["compare", str(tmp_path / "old.jsonl"), str(tmp_path / "new.jsonl"),
                                "--checkpoint", "final"])
    assert final.exit_code == 0 and "0 -> 100" in final.output and "+100.0" in final.output


def test_a_new_config_field_is_a_new_option():
    """Adding a field with ``setting`` is the whole edit: the option follows (type, default, bound, help)."""
    import dataclasses

    import pytest

    from rclip_policy.cli import config_options
    from rclip_policy.pipeline.config import parse_widths, setting

    @dataclasses.dataclass
    class Extended:
        text_encoder: str | None = setting(None, "text tower for image-only encoders")
        text: str = setting("encoder", "where instruction features come from")
        budget: int = setting(3, "a bounded count", min=1)
        widths: tuple[int, ...] = setting((8, 8), "widths", parse=parse_widths, show=lambda v: ",".join(map(str, v)))
        hidden: bool = setting(False, "not on the command line", cli=False)

    params = {p.name: p for p in config_options(Extended)}
    assert list(params) == ["text_encoder", "text", "budget", "widths"]
    assert (params["text_encoder"].default, params["text"].default, params["widths"].default) == (None, "encoder", "8,8")
    assert params["budget"].annotation.__metadata__[0].min == 1
    assert params["text"].annotation.__metadata__[0].help == "where instruction features come from"

    @dataclasses.dataclass
    class Unsupported:
        shape: tuple[int, ...] = setting((1,), "a tuple without parse")

    with pytest.raises(TypeError, match="parse="):
        config_options(Unsupported)


# ------------------------------------------------------------------------------------- bring your own encoder
def test_kitchen_passes_plugin_encoder_and_text_source(monkeypatch):
    """--encoder timm:<model> --text-encoder NAME reach the config unchanged; bad combinations are clean errors."""
    from rclip_policy import pipeline

    seen = _given_configs(monkeypatch)
    monkeypatch.setattr(pipeline, "run_kitchen", lambda run: [])
    monkeypatch.setattr(pipeline, "print_summary", lambda records, **kw: "")
    monkeypatch.setattr(pipeline, "describe_outputs", lambda run, records, reused: "")
    res = runner.invoke(app, ["kitchen", "--encoder", "timm:test_vit@32", "--weights", "random", "--text-encoder",
                              "clip"], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert (seen[0].encoder, seen[0].weights, seen[0].text_encoder, seen[0].text) == \
        ("timm:test_vit@32", "random", "clip", "encoder")
    res = runner.invoke(app, ["kitchen", "--encoder", "clip", "--text-encoder", "clip", "--text", "onehot"],
                        env={"COLUMNS": "200"})
    assert res.exit_code == 2 and "either --text onehot or --text-encoder" in res.output


def test_kitchen_refuses_a_broken_plugin_cleanly(tmp_path):
    from rclip_policy.encoders import register_encoder, unregister_encoder

    @register_encoder("cli-broken-enc")
    def make():
        raise RuntimeError("weights at /nowhere/x.pt not found")

    try:
        res = runner.invoke(app, ["kitchen", "--encoder", "cli-broken-enc", "--out", str(tmp_path / "runs")],
                            env={"COLUMNS": "200"})
    finally:
        unregister_encoder("cli-broken-enc")
    assert res.exit_code == 1 and res.output.startswith("error: ") and "cli-broken-enc" in res.output
    assert "/nowhere/x.pt" in res.output and not (tmp_path / "runs" / "records").exists()


def test_power_command_on_a_committed_bundle(tmp_path):
    bundle = Path(__file__).resolve().parents[1] / "results" / "kitchen-per-task-mount10" / "records.jsonl"
    res = runner.invoke(app, ["power", str(bundle), "--out", str(tmp_path), "--seeds", "10,20"],
                        env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert "| alpha | robotic |" in res.output and "episodes at 20 seeds" in res.output
    assert (tmp_path / "power.md").read_text().count("| alpha |") == 4  # alpha against the four other rows
    res = runner.invoke(app, ["power", str(bundle), "--seeds", "3-1"], env={"COLUMNS": "200"})
    assert res.exit_code == 2 and "reversed" in res.output
