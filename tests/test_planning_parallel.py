"""`rclip-bench plan --workers N`: rows x tasks x seeds -> one unit per (row, task, planner seed) with the
sequential run ids, checked and resumed before Ray starts; `--workers 1` never imports Ray; then one local 2-CPU
Ray run of a tiny oracle plan (1 step, 4 samples: no encoder weights) whose records equal the sequential run's.

The Ray test (heavy, like the sweep's: ``pytest -q -m heavy tests/test_planning_parallel.py``) runs REAL units:
monkeypatching cannot reach into Ray's worker processes.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fakes import FakeEncoder
from rclip_policy.cli import app
from rclip_policy.cli.plan import plan_configs
from rclip_policy.common.errors import MissingWeightsError
from rclip_policy.encoders import register_encoder, unregister_encoder
from rclip_policy.eval.records import load_records
from rclip_policy.pipeline.ray_units import SweepOptions
from rclip_policy.planning.config import PlanConfig
from rclip_policy.planning.parallel import plan_units, run_plan_units
from rclip_policy.planning.identity import planned_ids
from rclip_policy.planning.run import plan_kitchen

runner = CliRunner()
ENV = {"COLUMNS": "200"}
TINY = {"episodes": 1, "samples": 4, "horizon": 1, "episode_length": 1}
TINY_ARGS = ["--episodes", "1", "--samples", "4", "--horizon", "1", "--episode-length", "1", "--no-progress"]


@pytest.fixture
def fake_plugin():
    register_encoder("plan-par-fake")(lambda: FakeEncoder(frame_text=True))
    yield "plan-par-fake"
    unregister_encoder("plan-par-fake")


@pytest.fixture
def no_ray(monkeypatch) -> None:
    """``import ray`` raises ImportError while the test runs: proves a code path never needs Ray."""
    monkeypatch.setitem(sys.modules, "ray", None)


def _invoke(args: list[str]):
    return runner.invoke(app, ["plan", *args], env=ENV)


def _comparable(rec) -> tuple:
    """What a record computed (not when, nor how long it took)."""
    details = {k: v for k, v in rec.config["details"].items() if k not in ("episode_seconds", "part_seconds")}
    config = {k: v for k, v in rec.config.items() if k != "details"}
    return rec.run_id, rec.encoder, rec.task, rec.seed, rec.outcomes, config, details


# ----------------------------------------------------------------------------------------------- fast, no Ray
def test_units_are_rows_x_tasks_x_seeds_with_the_sequential_run_ids(tmp_path: Path, fake_plugin) -> None:
    folders = {"out": tmp_path / "runs", "data_dir": Path("demos"), "cache_dir": Path("cache")}
    cfgs = plan_configs(fake_plugin, "identity,liv", "liv", "each", seeds="0-1", **folders)
    cfgs += plan_configs(None, "identity", "oracle", "each", seeds="0-1", **folders)
    units = plan_units(cfgs + cfgs[:1])  # a row given twice is planned once
    sequential = [rid for cfg in cfgs for rid in planned_ids(cfg).values()]  # what plan_kitchen writes, in order
    assert [u.run_ids[0] for u in units] == sequential and len(units) == 3 * 5 * 2  # 3 rows, 5 tasks, 2 seeds
    assert [u.label() for u in units[:3]] == ["plan-par-fake (pre-trained) open_microwave s0",
                                             "plan-par-fake (pre-trained) open_microwave s1",
                                             "plan-par-fake (pre-trained) open_left_door s0"]
    last = units[-1]
    assert last.label() == "oracle turn_on_stove s1" and last.run_ids[0].startswith("oracle__turn_on_stove__s1__")
    for u in units:  # each unit alone gives its own run id: one task, one seed, folders valid in any worker
        (task,), (seed,) = u.config.tasks, u.config.seeds
        assert planned_ids(u.config) == {(task, seed): u.run_ids[0]}
        folders = u.config.specs.folders
        assert folders.out.is_absolute() and folders.data_dir == Path("demos").resolve() and not u.done()


def test_missing_local_weights_are_refused_while_planning_the_units(tmp_path: Path) -> None:
    """A checkpoint that is not on disk fails here (file checks only), not in every worker after its retries."""
    cfg = PlanConfig(encoder="clip", weights=f"file:{tmp_path}/nope.safetensors", out=tmp_path / "runs")
    with pytest.raises(MissingWeightsError, match="nope.safetensors does not exist"):
        plan_units([cfg])
    assert not (tmp_path / "runs").exists()


def test_workers_1_plans_in_process_and_a_rerun_on_ray_reuses_every_unit(tmp_path: Path, no_ray) -> None:
    out = str(tmp_path / "runs")
    res = _invoke(["--reward", "oracle", "--task", "open_microwave", "--seeds", "0-1", *TINY_ARGS, "--out", out])
    assert res.exit_code == 0, res.output  # --workers 1 (the default) with `import ray` failing: no Ray needed
    first = {r.run_id: r for r in load_records([Path(out)])}
    assert len(first) == 2
    again = _invoke(["--reward", "oracle", "--task", "open_microwave", "--seeds", "0-1", *TINY_ARGS, "--out", out,
                     "--workers", "2"])
    assert again.exit_code == 0, again.output  # every unit finished: found before Ray would start
    assert "2 unit(s): 2 finished earlier (reused), 0 to run" in again.output
    assert {r.run_id: r.outcomes for r in load_records([Path(out)])} == {k: r.outcomes for k, r in first.items()}
    cfgs = plan_configs(None, "identity", "oracle", "open_microwave", seeds="0-1", out=Path(out), **TINY)
    result = run_plan_units(plan_units(cfgs), SweepOptions(workers=2, progress=False))
    assert result.reused == set(first) and set(result.records) == set(first) and not result.failures


@pytest.mark.parametrize(("args", "message"), [
    (["--workers", "0"], "--workers must be >= 1, got 0: 1 plans in this process"),
    (["--workers", "-3"], "--workers must be >= 1, got -3"),
    (["--workers", "2", "--cpus-per-run", "3"], "cpus_per_run 3 is more than the local Ray instance's 2 CPUs"),
])
def test_bad_worker_options_are_refused_before_any_work(tmp_path: Path, args: list[str], message: str) -> None:
    res = _invoke(["--reward", "oracle", *args, "--out", str(tmp_path / "runs")])
    assert res.exit_code == 2 and message in " ".join(res.output.split()), res.output
    assert not (tmp_path / "runs").exists()


# ------------------------------------------------------------------------------------------------ Ray, heavy
@pytest.mark.heavy  # ~25 s on 2 shared cores: Ray's start and two workers importing torch and MuJoCo
@pytest.mark.timeout(600)
def test_two_worker_ray_plan_writes_the_sequential_records_and_resumes(tmp_path: Path) -> None:
    """Seeds 0-1 planned in process first; the 2-worker run of seeds 0-3 reuses them, plans 2 and 3 on Ray, and
    every record equals that of one sequential run of seeds 0-3 in another folder."""
    ray_out, seq_out = tmp_path / "ray", tmp_path / "sequential"
    plan_kitchen(PlanConfig(reward="oracle", seeds=(0, 1), out=ray_out, **TINY), progress=False)
    before = {p: p.stat().st_mtime_ns for p in (ray_out / "records").glob("*/record.json")}
    res = _invoke(["--reward", "oracle", "--task", "open_microwave", "--seeds", "0-3", *TINY_ARGS,
                   "--workers", "2", "--out", str(ray_out)])
    assert res.exit_code == 0, res.output
    assert "4 unit(s): 2 finished earlier (reused), 2 to run" in res.output
    assert {p: p.stat().st_mtime_ns for p in before} == before  # the finished units were not rerun
    sequential = plan_kitchen(PlanConfig(reward="oracle", seeds=(0, 1, 2, 3), out=seq_out, **TINY), progress=False)
    on_ray = {r.run_id: r for r in load_records([ray_out])}
    assert sorted(on_ray) == sorted(r.run_id for r in sequential)
    assert [_comparable(on_ray[r.run_id]) for r in sequential] == [_comparable(r) for r in sequential]
    assert "ray" not in sys.modules or not sys.modules["ray"].is_initialized()  # the local instance is shut down
