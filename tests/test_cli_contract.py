"""What every command promises a user (docs/cli.md), in-process: curated folders are written only when named,
failures are one ``error:`` line on stderr with the exit-code convention (1 inputs, 2 command line), refused
before the heavy imports, and output is plain or CSV when asked (or piped)."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from rclip_policy.cli import app

runner = CliRunner()


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def _curated(tmp_path: Path) -> Path:
    """A table folder like results/kitchen-shifts/: a records.jsonl bundle beside its tables."""
    folder = tmp_path / "kitchen-shifts"
    folder.mkdir()
    (folder / "records.jsonl").write_text("")
    (folder / "shifts.md").write_text("# committed\n")
    return folder


def test_shift_and_record_tables_never_default_into_a_curated_folder(tmp_path):
    folder = _curated(tmp_path)
    before = _digest(folder)
    for args in (["shift-table", str(folder)], ["shifts", "--table", str(folder)], ["table", str(folder)]):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        assert "curated table folder" in res.stderr and "--out" in res.stderr, res.stderr
        assert _digest(folder) == before and not any(p.is_dir() for p in folder.iterdir())
    assert "deprecated" not in runner.invoke(app, ["shifts"]).stderr  # listing stays quiet


def test_shifts_table_still_works_with_a_deprecation_line(tmp_path):
    runs = tmp_path / "runs"
    (runs / "records").mkdir(parents=True)
    res = runner.invoke(app, ["shifts", "--table", str(runs), "--out", str(tmp_path / "t")])
    assert "now `rclip-bench shift-table RUNS --out DIR`" in res.stderr
    assert res.exit_code == 1 and "no run records" in res.stderr  # it reached the table builder


def test_encoders_build_defaults_to_the_work_folder_not_the_shipped_weights(tmp_path, monkeypatch):
    import rclip_policy.pretrain.build as build
    from rclip_policy.encoders.weights import WEIGHTS_DIR

    seen = []
    monkeypatch.setattr(build, "build_encoders", lambda cfg, progress: seen.append(cfg.resolved()) or
                        {"gates": None, "paths": {}})
    work = tmp_path / "work"
    res = runner.invoke(app, ["encoders", "build", "--work", str(work), "--no-gates", "--no-progress"])
    assert res.exit_code == 0, res.output
    (cfg,) = seen
    assert cfg.out == work / "weights" and cfg.out.resolve() != WEIGHTS_DIR.resolve()
    assert cfg.results == work  # the gates of a non-shipped build go to its work folder, not results/
    res = runner.invoke(app, ["encoders", "build", "--work", str(work), "--out", str(WEIGHTS_DIR), "--no-gates"])
    assert res.exit_code == 0 and seen[1].out == WEIGHTS_DIR  # named: the shipped weights


def test_failures_are_one_line_on_stderr_with_the_exit_code_convention(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint\n")
    cases = [
        (["kitchen", "--weights", f"file:{tmp_path / 'missing.pt'}"], 1, "does not exist"),
        (["kitchen", "--weights", f"file:{bad}"], 1, "cannot be read as weights"),
        (["plan", "--encoder", "robotic", "--samples", "0"], 2, "samples must be >= 1, got 0"),
        (["plan", "--encoder", "robotic", "--head", "mlp"], 2, "unknown head 'mlp'"),
        (["plan", "--samples", "many"], 2, "Invalid value for '--samples'"),
        (["kitchen", "--no-such-option"], 2, "No such option: --no-such-option"),
        (["demos", "--task", "open_fridge"], 2, "unknown task 'open_fridge'"),
        (["kitchen", "--encoder", "robotc"], 2, "unknown encoder 'robotc'; valid encoders: clip"),
        (["plan", "--encoder", "robotc"], 2, "unknown encoder 'robotc'"),
        (["sweep", "--encoder", "robotc", "--dry-run"], 2, "unknown encoder 'robotc'"),
        (["sweep", "--weights", f"file:{tmp_path / 'missing.pt'}", "--dry-run"], 1, "does not exist"),
    ]
    for args, code, message in cases:
        res = runner.invoke(app, args)
        assert res.exit_code == code, (args, res.output)
        assert res.stdout == "", (args, res.stdout)
        lines = res.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], (args, res.stderr)
        assert "weights_only" not in res.stderr


def test_bad_input_is_refused_before_torch_is_imported(tmp_path):
    """In a fresh interpreter: the refusals above happen without torch or open_clip ever being imported (the
    seconds a user waits for a typo are the CLI's own imports)."""
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x00" * 16)
    script = f"""
import json, sys
from rclip_policy.cli import app
codes = [app(a, standalone_mode=False) for a in (
    ["kitchen", "--weights", "file:{tmp_path / 'missing.pt'}"], ["kitchen", "--weights", "file:{bad}"],
    ["plan", "--encoder", "robotic", "--horizon", "0"], ["plan", "--reward", "oracle", "--episodes", "0"],
    ["kitchen", "--encoder", "robotc"], ["sweep", "--encoder", "robotc", "--dry-run"],
    ["sweep", "--weights", "file:{tmp_path / 'missing.pt'}", "--dry-run"])]
print(json.dumps({{"codes": codes, "heavy": sorted(m for m in ("torch", "open_clip") if m in sys.modules)}}))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[1])
    facts = json.loads(done.stdout.strip().splitlines()[-1])
    assert facts == {"codes": [1, 1, 2, 2, 2, 2, 1], "heavy": []}, done.stderr


def test_task_words_mean_one_thing_in_every_command(capsys):
    from rclip_policy.cli import kitchen_config
    from rclip_policy.cli.plan import plan_configs
    from rclip_policy.envs.tasks import TASKS

    each, multi = kitchen_config("each", {}), kitchen_config("multi", {})
    assert (each.tasks, each.multitask) == (tuple(TASKS), False) and (multi.tasks, multi.multitask) == (tuple(TASKS), True)
    assert capsys.readouterr().err == ""
    old = kitchen_config("all", {})  # the old spelling keeps its meaning, with a note
    assert old.multitask and "`--task all` is spelled `--task multi`" in capsys.readouterr().err
    (cfg,) = plan_configs(None, "identity", "oracle", "each", seeds="0")
    assert cfg.tasks == tuple(TASKS) and capsys.readouterr().err == ""
    assert plan_configs(None, "identity", "oracle", "all", seeds="0")[0].tasks == tuple(TASKS)
    assert "spelled `--task each` (every task)" in capsys.readouterr().err
    res = runner.invoke(app, ["plan", "--reward", "oracle", "--task", "multi"])  # no multi-task planning
    assert res.exit_code == 2 and "or 'each' for every task" in res.stderr


def test_demos_counts_demos_and_the_old_episodes_spelling_still_works(tmp_path, monkeypatch):
    import rclip_policy.data.demos as demos

    seen = []
    monkeypatch.setattr(demos, "collect_demos", lambda cfg, out: seen.append(cfg) or out)
    new = runner.invoke(app, ["demos", "--task", "slide_cabinet", "--demos", "3", "--out", str(tmp_path)])
    old = runner.invoke(app, ["demos", "--task", "slide_cabinet", "--episodes", "3", "--out", str(tmp_path)])
    assert new.exit_code == old.exit_code == 0, (new.output, old.output)
    assert seen[0] == seen[1] and len(seen) == 2 and new.stderr == ""
    assert "spelled `--demos N`" in old.stderr


def test_plain_and_csv_output_keep_every_name_whole():
    plain = runner.invoke(app, ["--plain", "tasks"])
    assert plain.exit_code == 0 and not set("│┃━─╭") & set(plain.stdout)
    assert "switch_on_light  switch on light" in plain.stdout
    rows = runner.invoke(app, ["--csv", "tasks"]).stdout.splitlines()
    assert rows[0] == "task,instruction,object (mask bodies),horizon,success rule" and len(rows) == 6
    helped = runner.invoke(app, ["plan", "--help"], env={"COLUMNS": "80"})
    assert helped.exit_code == 0 and "│" not in helped.stdout
    assert max(map(len, helped.stdout.splitlines())) <= 80 and "--episode-length" in helped.stdout


def test_ctrl_c_is_one_interrupted_line_on_stderr_and_exit_130(tmp_path, monkeypatch):
    import rclip_policy.pipeline as pipeline

    def interrupted_run(run, progress=True):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "run_kitchen", interrupted_run)
    res = runner.invoke(app, ["kitchen", "--encoder", "proprio", "--out", str(tmp_path / "runs"),
                              "--data-dir", str(tmp_path / "demos"), "--cache-dir", str(tmp_path / "cache")])
    assert res.exit_code == 130, res.output
    assert res.stderr.startswith("interrupted: finished runs are kept") and len(res.stderr.splitlines()) == 1
    assert "interrupted" not in res.stdout
