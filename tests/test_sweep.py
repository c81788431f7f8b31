"""``rclip-bench sweep``: grids (TOML files and flags) -> units with kitchen's run ids, checked before Ray starts;
then (heavy) the units on a local 2-CPU Ray instance: kitchen's records, retries, failures, resume, Ctrl-C.

The fast tests start no Ray. The heavy ones run tiny REAL units (1 rendered demo of 16 px, 3-step evaluation
episodes, 4 BC steps): monkeypatching cannot reach into Ray's worker processes.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from rclip_policy.cli import app
from rclip_policy.common.errors import UnknownNameError
from rclip_policy.envs.tasks import task_names
from rclip_policy.eval.records import RunRecord, load_records, record_path, write_record
from rclip_policy.pipeline import KitchenRunConfig, planned_runs, resolve_run, run_kitchen
from rclip_policy.pipeline.grid import axes_from_text, axes_from_toml, expand_grid, read_grid
from rclip_policy.pipeline.sweep import SweepOptions, plan_sweep, point_records, run_sweep

runner = CliRunner()
TASKS = ["switch_on_light", "slide_cabinet"]
TINY = {"demos": 1, "episodes": 2, "val_episodes": 1, "steps": 4, "eval_every": 2, "liv_steps": 2,
        "image_size": 16, "horizon": 3}


def _invoke(args: list[str]):
    return runner.invoke(app, args, env={"COLUMNS": "200"})  # wide: messages on one line


def _grid(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "grid.toml"
    path.write_text(text)
    return path


def _folders(tmp_path: Path) -> dict[str, str]:
    return {"out": str(tmp_path / "runs"), "data_dir": str(tmp_path / "demos"), "cache_dir": str(tmp_path / "cache")}


# ------------------------------------------------------------------------------------------- grids, fast
def test_grid_file_and_flags_expand_to_one_config_per_unit(tmp_path: Path) -> None:
    path = _grid(tmp_path, 'encoder = ["proprio", "clip"]\ntask = "each"\nseeds = "0-1"\nmount_shift = [0.04, 0.1]\n'
                           "demos = 3\nbc_hidden = [[8], [16, 16]]\n")
    axes = read_grid(path)
    assert axes["bc_hidden"] == [(8,), (16, 16)] and axes["demos"] == [3] and axes["seeds"] == [0, 1]
    points = expand_grid(axes)
    assert len(points) == 2 * 5 * 2 * 2 * 2  # encoders x tasks x seeds x mount shifts x widths
    first = points[0].config
    assert (first.encoder, first.tasks, first.seeds, first.multitask, first.demos) == (
        "proprio", ("open_microwave",), (0,), False, 3)
    assert points[0].label() == "mount_shift=0.04 bc_hidden=8"  # only swept settings name a point
    assert [p.config.seeds for p in points[:40]] == [(0,)] * 40  # seeds outermost: whole seeds first
    assert [p.config.tasks[0] for p in points[:5]] == ["open_microwave", "open_left_door", "slide_cabinet",
                                                      "switch_on_light", "turn_on_stove"]  # tasks innermost
    # flags override the file; commas sweep; 'all' is one multi-task unit
    axes = axes_from_text({"encoder": "expert", "task": "all,switch_on_light", "mount_shift": "0.1", "seeds": "4",
                           "horizon": "5", "video": True, "steps": None})
    points = expand_grid(read_grid(path) | axes)
    assert [(p.config.tasks, p.config.multitask, p.label()) for p in points[:2]] == [
        (tuple(task_names()), True, "bc_hidden=8 multitask=True"),
        (("switch_on_light",), False, "bc_hidden=8 multitask=False")]
    assert {(p.config.encoder, p.config.seeds, p.config.horizon, p.config.video, p.config.mount_shift)
            for p in points} == {("expert", (4,), 5, True, 0.1)}


@pytest.mark.parametrize(("toml", "match"), [
    ('tasks = ["slide_cabinet"]', "unknown setting 'tasks' \\(use 'task'\\); valid settings: task, encoder"),
    ('task = "open_fridge"', "task: unknown task 'open_fridge'; valid tasks: open_microwave.*or 'each' / 'all'"),
    ('demos = "many"', "demos: 'many' is not an integer"),
    ("demos = [0]", "demos must be >= 1, got 0"),
    ("mount_shift = [true]", "mount_shift must be a number, got True"),
    ("seeds = []", "no seeds|empty"),
    ("encoder = []", "encoder: an empty list of values"),
    ('seeds = "2-0"', "reversed; write '0-2'"),
    ("demos = [1,", "is not valid TOML"),
])
def test_bad_grids_are_refused_with_what_to_change(tmp_path: Path, toml: str, match: str) -> None:
    with pytest.raises((UnknownNameError, ValueError), match=match):
        expand_grid(read_grid(_grid(tmp_path, toml)))


def test_sweep_units_have_the_run_ids_of_the_equivalent_kitchen_commands(tmp_path: Path) -> None:
    """A sweep's records are found by `kitchen` and the other way round: the same run ids, unit by unit."""
    path = _grid(tmp_path, 'encoder = ["proprio", "clip", "expert"]\ntask = ["each", "all"]\nseeds = "0-2"\n'
                           "mount_shift = 0.1\nsteps = 100\n")
    units = plan_sweep(expand_grid(read_grid(path)))
    swept = sorted(rid for u in units for rid in u.run_ids)
    kitchen = []
    for encoder in ("proprio", "clip", "expert"):  # rclip-bench kitchen --task each / all --seeds 0-2 ...
        for multitask in (False, True):
            cfg = KitchenRunConfig(encoder=encoder, tasks=("all",), multitask=multitask, seeds=(0, 1, 2),
                                   mount_shift=0.1, steps=100)
            kitchen += [rid for u in planned_runs(cfg) for rid in u.run_ids.values()]
    assert swept == sorted(set(kitchen))  # the expert has no multi-task policy: its units coincide, and are run once
    assert len(units) == 3 * (2 * (5 + 1) + 5)  # per seed: proprio, clip per task + multi-task; expert per task
    assert all(u.config.specs.folders.out.is_absolute() for u in units)  # workers may run in another folder


def test_plan_sweep_resolves_each_grid_point_once(monkeypatch) -> None:
    """One check of the settings per grid point (``resolve_run``; the sweep validated them twice before), the
    point's own device never rewritten; its units hold the device resolved (in the driver: the run ids name it)."""
    from rclip_policy.pipeline import config

    points = expand_grid(axes_from_toml({"encoder": ["proprio", "expert"], "task": "slide_cabinet", "seeds": "0-1",
                                         "device": "auto"}))
    calls = []
    real = config.check_settings
    monkeypatch.setattr(config, "check_settings", lambda cfg: calls.append(cfg.device) or real(cfg))
    units = plan_sweep(points)
    assert calls == ["auto"] * len(points) and len(points) == 4  # (encoder, seed) points
    assert len(units) == 4 and {p.config.device for p in points} == {"auto"}
    assert {u.config.specs.device for u in units} == {"cuda" if torch.cuda.is_available() else "cpu"}


def test_coinciding_units_run_once_and_count_for_every_grid_point(tmp_path: Path) -> None:
    """proprio ignores LIV settings: a liv_steps sweep gives its records once, shown under both points."""
    points = expand_grid(axes_from_toml({"encoder": ["proprio", "clip"], "task": "slide_cabinet", "liv_steps": [3, 5]}))
    units = plan_sweep(points)
    assert [(u.config.encoder, u.points) for u in units] == [
        ("proprio", ("liv_steps=3", "liv_steps=5")), ("clip", ("liv_steps=3",)), ("clip", ("liv_steps=5",))]
    records = {rid: RunRecord(u.config.encoder, "slide_cabinet", 0, {}, "c", {}, [True], run_id=rid)
               for u in units for rid in u.run_ids}
    by_point = point_records(units, records)
    assert [[r.encoder for r in v] for v in by_point.values()] == [["clip", "proprio"], ["clip", "proprio"]]


def test_sweep_options_are_checked() -> None:
    SweepOptions(workers=2, cpus_per_run=2).check()
    for bad, match in [({"workers": 0}, "workers must be >= 1"), ({"workers": 2, "cpus_per_run": 3}, "no unit could"),
                       ({"retries": -1}, "retries"), ({"gpus_per_run": -0.5}, "gpus_per_run")]:
        with pytest.raises(ValueError, match=match):
            SweepOptions(**bad).check()


def test_cli_bad_names_fail_before_ray_and_dry_run_lists_the_units(tmp_path: Path) -> None:
    res = _invoke(["sweep", "--encoder", "proprio,clop", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "unknown encoder 'clop'" in res.output
    res = _invoke(["sweep", "--grid", str(_grid(tmp_path, "seed = 1")), "--dry-run"])
    assert res.exit_code == 2 and "unknown setting 'seed'" in res.output
    res = _invoke(["sweep", "--grid", str(tmp_path / "absent.toml")])
    assert res.exit_code == 2 and "absent.toml does not exist" in res.output
    res = _invoke(["sweep", "--demos", "2,x"])
    assert res.exit_code == 2 and "--demos: 'x' is not an integer" in res.output

    args = ["sweep", "--encoder", "proprio", "--task", "switch_on_light,slide_cabinet", "--seeds", "0-1",
            "--out", str(tmp_path / "runs"), "--dry-run"]
    cfg = KitchenRunConfig(encoder="proprio", tasks=("switch_on_light",), seeds=(1,), out=tmp_path / "runs")
    (rid,) = planned_runs(cfg)[0].run_ids.values()
    write_record(record_path(cfg.out / "records", rid), RunRecord("proprio", "switch_on_light", 1, {}, "c", {},
                                                                  [True], run_id=rid))
    res = _invoke(args)
    assert res.exit_code == 0, res.output
    lines = [line for line in res.output.splitlines() if "proprio " in line]
    assert len(lines) == 4 and sum("finished" in line for line in lines) == 1
    assert rid in next(line for line in lines if "finished" in line)
    assert not (tmp_path / "runs" / "sweep-failures.log").exists()
    assert "3 of 4 unit(s) to run; no finished unit of their encoders" in res.output  # that record has no timings


def test_dry_run_estimates_the_units_to_run_from_the_finished_ones(tmp_path: Path) -> None:
    """Medians per (encoder, tasks), the encoder's median over units of the same shape on other tasks, nothing
    without any; a multi-task unit costs its records' longest total (they share the training), not their sum."""
    from rclip_policy.pipeline.sweep import SweepUnit, estimate_sweep

    def unit(enc: str, *tasks: str, multi: bool = False) -> SweepUnit:
        return SweepUnit(resolve_run(KitchenRunConfig(encoder=enc, tasks=tasks, multitask=multi)), ("rid",))

    def rec(task: str, total: float) -> RunRecord:
        return RunRecord("clip", task, 0, {}, "c", {}, [True], timings={"total": total})

    done = [(unit("clip", "slide_cabinet"), [rec("slide_cabinet", t)]) for t in (100.0, 300.0, 110.0)]
    done += [(unit("clip", "open_microwave"), [rec("open_microwave", 1000.0)])]
    done += [(unit("clip", "slide_cabinet", "open_microwave", multi=True),
              [rec("slide_cabinet", 50.0), rec("open_microwave", 2000.0)])]
    est = estimate_sweep([unit("clip", "slide_cabinet"), unit("clip", "switch_on_light"), unit("proprio", "slide_cabinet"),
                          unit("clip", "slide_cabinet", "open_microwave", multi=True),
                          unit("clip", "switch_on_light", "turn_on_stove", multi=True)], done)
    # slide_cabinet: median(100, 110, 300) = 110; switch_on_light (never run): the median of clip's single-task
    # units, (110 + 300) / 2 = 205; both multi-task units: the finished one's longest record, 2000; proprio: none
    assert est.estimated == 4 and est.unknown == 1
    assert est.seconds == pytest.approx(110.0 + 205.0 + 2000.0 + 2000.0)

    for seed, total in ((0, 600.0), (1, 1200.0)):
        cfg = KitchenRunConfig(encoder="proprio", tasks=("switch_on_light",), seeds=(seed,), out=tmp_path / "runs")
        (rid,) = planned_runs(cfg)[0].run_ids.values()
        write_record(record_path(cfg.out / "records", rid),
                     RunRecord("proprio", "switch_on_light", seed, {}, "c", {}, [True], timings={"total": total},
                               run_id=rid))
    res = _invoke(["sweep", "--encoder", "proprio", "--task", "switch_on_light", "--seeds", "0-3", "--workers", "2",
                   "--out", str(tmp_path / "runs"), "--dry-run"])
    assert res.exit_code == 0, res.output
    # two units to run at the median 900 s: 0.5 unit-hours, 0.25 h on 2 workers
    assert "2 of 4 unit(s) to run; estimated 0.5 unit-hours for 2 of them, about 0.2 h on 2 local workers" \
        in res.output, res.output


def test_run_units_refuses_a_partial_body_before_ray() -> None:
    """``ray.remote`` refuses a ``functools.partial`` (sessions 15-16 shipped a sweep that did so on every run with
    Ray): anything but a plain function is refused up front; what a unit needs travels in its config."""
    from functools import partial  # noqa: PLC0415

    from rclip_policy.pipeline.ray_units import run_units  # noqa: PLC0415
    from rclip_policy.pipeline.sweep import _run_unit  # noqa: PLC0415

    with pytest.raises(TypeError, match="module-level function"):
        run_units([], partial(_run_unit, eval_workers=1), SweepOptions(workers=1))


def test_ray_is_imported_by_the_sweep_only() -> None:
    """`kitchen` and the package work without Ray in the process; the sweep module imports it on use."""
    code = ("import sys, rclip_policy.cli, rclip_policy.pipeline.run, rclip_policy.pipeline.sweep; "
            "print('ray' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.strip() == "False"


# ----------------------------------------------------------------------------------------------- Ray, heavy
FLAKY_PLUGIN = '''
"""A plug-in encoder whose first build ever fails (a marker file beside it remembers), then builds a fake."""
from pathlib import Path

MARK = Path(__file__).with_name("failed_once")


def make(device="cpu", weights=None, seed=0):
    if not MARK.exists():
        MARK.write_text("x")
        raise RuntimeError("flaky plug-in: the first build fails")
    from fakes import FakeEncoder
    return FakeEncoder()
'''
BROKEN_PLUGIN = '''
"""A plug-in encoder whose every build fails."""


def make(device="cpu", weights=None, seed=0):
    raise RuntimeError("broken plug-in: every build fails")
'''


@pytest.fixture
def flaky_plugin(tmp_path: Path, monkeypatch) -> str:
    """``flaky_enc:make`` (and ``broken_enc:make``) importable here and in Ray workers (their PYTHONPATH follows
    this process's)."""
    plugins = tmp_path / "plugins"
    plugins.mkdir()
    (plugins / "flaky_enc.py").write_text(FLAKY_PLUGIN)
    (plugins / "broken_enc.py").write_text(BROKEN_PLUGIN)
    tests_dir = Path(__file__).resolve().parent  # for `fakes`
    monkeypatch.syspath_prepend(str(plugins))
    monkeypatch.setenv("PYTHONPATH", f"{plugins}:{tests_dir}")
    return "flaky_enc:make"


@pytest.mark.heavy
@pytest.mark.timeout(900)
def test_sweep_on_ray_writes_kitchens_records_retries_and_reports_failures(tmp_path: Path, flaky_plugin) -> None:
    # broken_enc's units fail on every try (a missing weight file would be refused before Ray: plan_sweep checks)
    lines = [f'encoder = ["proprio", "{flaky_plugin}", "broken_enc:make"]', f"task = {TASKS}", "seeds = [0, 1]"]
    lines += [f"{k} = {v}" for k, v in TINY.items()] + [f'{k} = "{v}"' for k, v in _folders(tmp_path).items()]
    grid = _grid(tmp_path, "\n".join(lines).replace("'", '"'))
    res = _invoke(["sweep", "--grid", str(grid), "--workers", "2", "--retries", "1", "--no-progress"])
    assert res.exit_code == 1, res.output
    assert "4 of 12 unit(s) failed" in res.output and res.output.count("RuntimeError") >= 4
    logged = [line for line in res.output.splitlines() if line.startswith("[") and "/12 " in line]
    assert len(logged) == 12 and sum(line.endswith("FAILED (its error is listed at the end)") for line in logged) == 4
    assert (tmp_path / "plugins" / "failed_once").exists()  # a flaky unit failed once (its records exist: retried)
    assert not any("flaky" in line for line in res.output.split("failed unit")[1].splitlines())
    log = (tmp_path / "runs" / "sweep-failures.log").read_text()
    assert log.count("== broken_enc:make ") == 4 and "every build fails" in log
    assert 'session.py", line' in log and "\x1b[" not in log  # plain tracebacks

    swept = {r.run_id: r for r in load_records([tmp_path / "runs" / "records"])}
    assert len(swept) == 8 and {r.encoder for r in swept.values()} == {"proprio", flaky_plugin}
    # The equivalent kitchen commands (--task each --seeds 0-1) find the same run ids with the same results.
    for encoder in ("proprio", flaky_plugin):
        cfg = KitchenRunConfig(encoder=encoder, tasks=tuple(TASKS), seeds=(0, 1), **TINY,
                               **(_folders(tmp_path) | {"out": tmp_path / "kitchen"}))
        for rec in run_kitchen(cfg, progress=False):
            mine = swept[rec.run_id]
            assert (mine.outcomes, mine.eval_curve) == (rec.outcomes, rec.eval_curve), rec.run_id
            for key in ("final_outcomes", "loss_curve", "best_step", "episode_lengths"):
                assert mine.config["details"][key] == rec.config["details"][key], (rec.run_id, key)

    # A rerun of the finished part reuses every record and starts no Ray.
    good = plan_sweep(expand_grid(read_grid(grid) | axes_from_text({"encoder": "proprio"})))
    again = run_sweep(good, SweepOptions(workers=2, progress=False))
    assert again.reused == {rid for u in good for rid in u.run_ids} and not again.failures
    assert "ray" not in sys.modules or not sys.modules["ray"].is_initialized()


@pytest.mark.heavy
@pytest.mark.timeout(600)
def test_interrupted_sweep_keeps_finished_records_and_resumes(tmp_path: Path) -> None:
    axes = axes_from_toml(TINY | _folders(tmp_path) | {"encoder": "proprio", "task": "switch_on_light",
                                                        "seeds": [0, 1, 2, 3]})
    units = plan_sweep(expand_grid(axes))
    finished = []

    def ctrl_c(unit, records):
        finished.append(unit)
        raise KeyboardInterrupt  # as Ctrl-C arrives after the first unit finished

    with pytest.raises(KeyboardInterrupt):
        run_sweep(units, SweepOptions(workers=2, progress=False), on_done=ctrl_c)
    assert len(finished) == 1 and finished[0].done()
    resumed = run_sweep(units, SweepOptions(workers=2, progress=False))
    assert set(finished[0].run_ids) <= resumed.reused and len(resumed.records) == 4 and not resumed.failures
    assert all(u.done() for u in units)


def test_missing_local_weights_fail_before_ray(tmp_path: Path) -> None:
    """A grid naming a checkpoint that is not on disk is refused while planning (file checks only), not by every
    worker after its retries."""
    res = runner.invoke(app, ["sweep", "--encoder", "proprio,clip", "--weights", f"file:{tmp_path}/nope.safetensors",
                              "--task", "slide_cabinet", "--out", str(tmp_path / "runs"), "--dry-run"],
                        env={"COLUMNS": "200"})
    assert res.exit_code == 1 and "nope.safetensors does not exist" in res.output, res.output
    res = runner.invoke(app, ["sweep", "--encoder", "clip", "--task", "slide_cabinet", "--out",
                              str(tmp_path / "runs"), "--dry-run"], env={"COLUMNS": "200"})
    assert res.exit_code == 0 and "to run" in res.output  # the shipped clip-mini is there


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.heavy
@pytest.mark.timeout(600)
def test_sweep_joins_an_existing_ray_cluster_with_address(tmp_path: Path) -> None:
    """``--address``: a sweep joins a Ray head started apart (``ray start --head --block``, as on a cluster's head
    node), its units run in that cluster's workers, and the records equal a kitchen run's."""
    import shutil
    import tempfile
    import time

    ray_cli = shutil.which("ray")
    if ray_cli is None:
        pytest.skip("the `ray` command is not on PATH")
    port = _free_port()
    temp = tempfile.mkdtemp(prefix="/tmp/rayc")  # short: Ray's socket paths must stay under ~107 characters
    head = subprocess.Popen([ray_cli, "start", "--head", "--block", "--port", str(port), "--num-cpus", "2",
                             "--temp-dir", temp, "--include-dashboard", "false", "--disable-usage-stats"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        args = ["sweep", "--encoder", "proprio", "--task", "slide_cabinet", "--seeds", "0-1", "--no-progress",
                "--address", f"127.0.0.1:{port}"] + [f"--{k.replace('_', '-')}={v}" for k, v in TINY.items()]
        args += [f"--{k.replace('_', '-')}={v}" for k, v in _folders(tmp_path).items()]
        for _ in range(60):  # the head takes a few seconds to listen
            res = _invoke(args)
            if res.exit_code == 0 or "ConnectionError" not in repr(res.exception) + res.output:
                break
            time.sleep(1)
        assert res.exit_code == 0, res.output
        assert "(2 new, 0 reused)" in res.output
        logs = list(Path(temp).glob("session_*/logs/worker-*.out"))
        assert any("proprio slide_cabinet s1" in p.read_text(errors="replace") for p in logs)  # ran in the cluster
    finally:
        head.terminate()
        head.wait(timeout=60)
        shutil.rmtree(temp, ignore_errors=True)
    swept = {r.run_id: r for r in load_records([tmp_path / "runs" / "records"])}
    cfg = KitchenRunConfig(encoder="proprio", tasks=("slide_cabinet",), seeds=(0, 1), **TINY,
                           **(_folders(tmp_path) | {"out": tmp_path / "kitchen"}))
    for rec in run_kitchen(cfg, progress=False):
        assert swept[rec.run_id].outcomes == rec.outcomes


def test_without_a_progress_bar_each_finished_unit_gets_a_log_line(capsys) -> None:
    """`--no-progress` (a sweep in the background, logging to a file): one line per unit, with its outcome."""
    from rclip_policy.cli.base import run_units_cli, unit_line

    rec = RunRecord("clip", "open_left_door", 1, {}, "c", {}, [True] * 7 + [False] * 13, timings={"total": 411.6})
    assert unit_line(3, 36, "clip open_left_door s1", [rec], "01:23:45Z") == \
        "[3/36 01:23:45Z] clip open_left_door s1: 7/20 (35%), 412 s"
    two = [rec, RunRecord("clip", "slide_cabinet", 1, {}, "c", {}, [True, True], timings={"total": 30.0})]
    assert unit_line(1, 2, "clip all s1", two, "t").endswith(": 7/20 open_left_door, 2/2 slide_cabinet (41%), 412 s")
    assert unit_line(2, 2, "u", None, "t").endswith("u: FAILED (its error is listed at the end)")

    class Unit:
        def __init__(self, name: str, finished: bool, retest: bool = False) -> None:
            self.name, self.finished, self.again, self.run_ids = name, finished, retest, (name,)

        def status(self) -> str:
            return "finished" if self.finished else "to re-test" if self.again else "to run"

        def label(self) -> str:
            return self.name

    units = [Unit("a", True), Unit("b", False), Unit("c", False)]

    def run(on_done):
        for u, recs in ((units[1], [rec]), (units[2], None)):
            if on_done is not None:
                on_done(u, recs)
        return "ran"

    assert run_units_cli(units, run, log_units=True) == "ran"
    out = capsys.readouterr().out
    assert "3 unit(s): 1 finished earlier (reused), 2 to run" in out
    assert "[1/2 " in out and "b: 7/20 (35%), 412 s" in out and "[2/2 " in out and "c: FAILED" in out
    assert run_units_cli(units, run) == "ran" and "7/20" not in capsys.readouterr().out  # with a bar: no lines
    units[1] = Unit("b", False, retest=True)  # trained earlier, owing its shifted re-tests
    run_units_cli(units, run, log_units=True)
    out = capsys.readouterr().out
    assert "3 unit(s): 1 finished earlier (reused), 1 trained earlier to re-test, 1 to run" in out
    assert "b: re-tested; canonical 7/20 (35%)\n" in out  # not the training's 412 s
