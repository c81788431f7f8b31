"""Saved policies and re-evaluation (``pipeline.saved``, ``pipeline.evaluate``, ``eval.evaluations``) and
``--device auto``.

A saved policy loads back bit-identical (both checkpoints, the head); ``evaluate_runs`` on a tiny run gives the
same actions and outcomes as the run itself on the same seeds and, with K = N, the episodes a longer run would
have had; the merged record feeds the tables. Bad saved files and a changed encoder are refused clearly. Tiny:
the fake encoder, synthetic demos (conftest's ``fake_demos``), evaluation horizons of a few steps; the tests that
only re-evaluate a saved run get their own copy of one trained once per session (conftest's ``saved_run``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import rclip_policy.encoders as encoders
from rclip_policy.cli import app
from rclip_policy.eval.evaluations import evaluation_files, evaluation_name
from rclip_policy.eval.records import load_records, read_record
from rclip_policy.eval.tables import build_tables, episode_cells, final_checkpoint_records
from rclip_policy.pipeline import (EncoderMismatchError, KitchenRunConfig, PolicyFileError, evaluate_runs,
                                   load_run_policy, planned_runs, run_kitchen, save_run_policy, train_policy,
                                   resolve_run, validate_config)
from rclip_policy.pipeline import evaluate as evaluate_mod
from rclip_policy.pipeline import pending as pending_mod
from rclip_policy.pipeline.saved import POLICY_JSON, POLICY_WEIGHTS, OPTIONAL_REBUILD_FIELDS, REBUILD_FIELDS, SavedPolicy, \
    rebuild_settings

from fakes import FakeEncoder, fake_saved_run
from fakes import episode_features as _features
from fakes import tiny_run_config as _tiny

EVAL0 = 1_000_000


# ------------------------------------------------------------------------------------------ save and load
def _trained(seed: int = 3):
    cfg = KitchenRunConfig(steps=30, eval_every=10, liv_steps=5, head="mlp")
    scores = {10: 0.0, 20: 1.0, 30: 0.5}  # the best checkpoint (step 20) is not the final one
    return cfg, train_policy(_features(), cfg.specs().training, seed, evaluate=lambda policy, head, step: scores[step])


def test_saved_policy_gives_identical_actions(tmp_path: Path) -> None:
    cfg, trained = _trained()
    res = trained.result
    assert res.best_step == 20 and not torch.equal(res.best_state["net.0.weight"], res.final_state["net.0.weight"])
    save_run_policy(tmp_path, run_id="r", encoder="fake", task="switch_on_light", seed=3, specs=cfg.specs(),
                    train_tasks=("switch_on_light",), trained=trained, encoder_obj=FakeEncoder())
    saved = load_run_policy(tmp_path)
    x = torch.randn(7, res.policy.in_dim, generator=torch.Generator().manual_seed(0))
    for which in ("best", "final"):
        before, after = res.load(which), saved.policy(which)
        assert torch.equal(before(x), after(x)) and np.array_equal(before.act(x.numpy()), after.act(x.numpy()))
        assert torch.equal(before.in_mean, after.in_mean) and torch.equal(before.in_std, after.in_std)
    assert not torch.equal(saved.policy("best")(x), saved.policy("final")(x))
    feats = torch.randn(5, 8, generator=torch.Generator().manual_seed(1))
    head = saved.head()
    assert torch.equal(trained.head.image(feats), head.image(feats)) and torch.equal(trained.head.text(feats),
                                                                                    head.text(feats))
    meta = saved.meta
    assert meta["best_step"] == 20 and meta["final_step"] == 30 and meta["encoder_fingerprint"] == FakeEncoder().fingerprint
    assert saved.run_config().head == "mlp" and saved.run_config(device="cpu").bc_hidden == (256, 256)


def test_missing_or_damaged_policy_files_are_clear_errors(tmp_path: Path) -> None:
    cfg, trained = _trained()
    save_run_policy(tmp_path, run_id="r", encoder="fake", task="switch_on_light", seed=3, specs=cfg.specs(),
                    train_tasks=("switch_on_light",), trained=trained, encoder_obj=FakeEncoder())
    weights = tmp_path / POLICY_WEIGHTS
    blob = bytearray(weights.read_bytes())
    blob[-3] ^= 0xFF  # one flipped byte in the weights
    weights.write_bytes(bytes(blob))
    with pytest.raises(PolicyFileError, match="damaged.*sha256"):
        load_run_policy(tmp_path)
    (tmp_path / POLICY_JSON).write_text('{"format": 1, "run_id": ')
    with pytest.raises(PolicyFileError, match="cannot read the saved policy's description"):
        load_run_policy(tmp_path)
    weights.unlink()
    with pytest.raises(PolicyFileError, match=f"{POLICY_WEIGHTS} is missing.*rerun `rclip-bench kitchen`"):
        load_run_policy(tmp_path)


# The ``config`` of a saved policy made before the settings were written from the specs: the quick start's run
# (robotic, open_microwave, seed 0), made 2026-12-20 16:36 UTC at commit 78f2ed7; its policy.json's ``config`` as it
# is.
OLD_SAVED_CONFIG = {"camera": "default", "device": "cpu", "encoder": "robotic", "encoder_object": False,
                    "eval_envs": 1, "head": "mlp", "horizon": None, "image_size": 128, "mount_shift": 0.04,
                    "text": "encoder", "text_encoder": None, "weights": None}


@pytest.mark.parametrize("kw", [
    {"encoder": "random"},
    {"encoder": "proprio", "horizon": 7, "eval_envs": 2, "mount_shift": 0.1},
    {"encoder": "random", "scene": "light-arm"},
    {"encoder": "Robotic-CLIP", "text": "onehot", "head": "linear", "camera": "left", "image_size": 64},
    {"encoder": "timm:test_vit@32", "weights": "random", "text_encoder": "clip", "device": "auto"},
    {"encoder": FakeEncoder()},
])
def test_saved_settings_come_from_the_specs_as_the_flat_fields_gave_them(tmp_path: Path, kw) -> None:
    """policy.json's ``config`` is written from the run's specs (``rebuild_settings``) with the keys and values the
    flat config's fields gave (``to_dict``, device resolved: how every saved policy so far was written), and reads
    back (``SavedPolicy.run_config``) into a run with the same settings."""
    cfg = _tiny(tmp_path, **kw)
    run = resolve_run(cfg)
    flat = dataclasses.replace(cfg, device=run.specs.device).to_dict()
    written = rebuild_settings(run.specs)
    optional = {k: flat[k] for k, default in OPTIONAL_REBUILD_FIELDS.items() if flat[k] != default}
    assert written == {k: flat[k] for k in REBUILD_FIELDS} | {"encoder_object": not isinstance(cfg.encoder, str)} \
        | optional
    if isinstance(cfg.encoder, str):
        again = SavedPolicy({"task": run.tasks[0], "config": written}, {}, tmp_path).run_config()
        assert rebuild_settings(resolve_run(again).specs) == written


def test_a_policy_saved_before_reads_back_into_the_same_settings(tmp_path: Path) -> None:
    cfg = SavedPolicy({"task": "open_microwave", "config": OLD_SAVED_CONFIG}, {}, tmp_path).run_config()
    assert rebuild_settings(resolve_run(cfg).specs) == OLD_SAVED_CONFIG


# ------------------------------------------------------------------------------------------- re-evaluation
# ``action_log`` (conftest) records every FeatureAgent action; ``fake_saved_run`` (fakes) trains a tiny saved run;
# ``saved_run`` / ``saved_run_no_val`` (conftest) are a copy of one, with the actions it took while it ran.
_fake_run = fake_saved_run


@pytest.mark.render
def test_record_is_written_after_its_policy(tmp_path: Path, fake_demos, monkeypatch) -> None:
    seen = []
    write = pending_mod.write_record

    def check(path, rec):
        seen.append((path.parent / POLICY_JSON).is_file() and (path.parent / POLICY_WEIGHTS).is_file())
        return write(path, rec)

    monkeypatch.setattr(pending_mod, "write_record", check)
    rec, run_dir = _fake_run(tmp_path, monkeypatch)
    assert seen == [True] and load_run_policy(run_dir).meta["run_id"] == rec.run_id


def test_evaluate_reproduces_the_run_and_extends_it(tmp_path: Path, fake_demos, saved_run, action_log) -> None:
    rec, run_dir = saved_run.record, saved_run.run_dir
    d = rec.config["details"]
    assert d["best_step"] != d["final_step"]  # two checkpoints to re-test
    run_actions = saved_run.actions[6:]  # after 2 validation episodes of 3 steps: best, then final test episodes
    same = evaluate_runs([run_dir], episodes=2, first_episode=0, progress=False)
    assert [(e.checkpoint, e.overlap, e.agree, e.reused) for e in same] == [("best", 2, 2, False),
                                                                           ("final", 2, 2, False)]
    assert len(action_log) == len(run_actions) and all(np.array_equal(a, b) for a, b in zip(action_log, run_actions))
    assert same[0].record.outcomes == rec.outcomes and same[1].record.outcomes == d["final_outcomes"]
    assert same[0].record.config["details"]["episode_lengths"] == d["episode_lengths"]

    more = evaluate_runs([rec.run_id], episodes=2, first_episode=2, out=tmp_path / "runs", progress=False)
    assert more[0].record.config["details"]["test_seeds"] == [EVAL0 + 2, EVAL0 + 3] and more[0].overlap == 0
    (merged,) = load_records([tmp_path / "runs"])
    md = merged.config["details"]
    assert md["test_seeds"] == md["final_test_seeds"] == [EVAL0 + i for i in range(4)]
    assert merged.outcomes[:2] == rec.outcomes and md["recorded_episodes"] == 2 and len(md["evaluations"]) == 4
    assert merged.config["episodes"] == 2 and merged.run_id == rec.run_id  # the run's settings are unchanged
    # the same policy tested on 4 episodes from the start: what the merged record says
    (longer,) = run_kitchen(_tiny(tmp_path / "b", encoder="random", episodes=4, data_dir=tmp_path / "demos",
                                  cache_dir=tmp_path / "cache"), progress=False)
    assert longer.outcomes == merged.outcomes and longer.config["details"]["final_outcomes"] == md["final_outcomes"]
    assert longer.config["details"]["episode_lengths"] == md["episode_lengths"]


def test_evaluate_skips_finished_files_and_redoes_damaged_ones(fake_demos, monkeypatch, saved_run_no_val) -> None:
    run_dir = saved_run_no_val.run_dir  # val_episodes=0: best = final, evaluated once
    first = evaluate_runs([run_dir], episodes=1, first_episode=2, progress=False)
    assert [e.record.outcomes for e in first][0] == [e.record.outcomes for e in first][1]
    session = evaluate_mod.Session

    def boom(*a, **k):
        raise AssertionError("a finished evaluation was redone")

    monkeypatch.setattr(evaluate_mod, "Session", boom)
    again = evaluate_runs([run_dir], episodes=1, first_episode=2, progress=False)
    assert all(e.reused for e in again) and [e.record.to_dict() for e in again] == [e.record.to_dict() for e in first]
    monkeypatch.setattr(evaluate_mod, "Session", session)
    (run_dir / evaluation_name(2, 1, "final")).write_text("{")  # outside damage: redone
    redo = evaluate_runs([run_dir], episodes=1, first_episode=2, progress=False)
    assert [e.reused for e in redo] == [True, False] and redo[1].record.outcomes == first[1].record.outcomes
    assert [p.name for p in evaluation_files(run_dir)] == ["eval-2-1-best.json", "eval-2-1-final.json"]


def test_evaluate_refuses_a_changed_encoder(fake_demos, monkeypatch, saved_run) -> None:
    run_dir = saved_run.run_dir
    monkeypatch.setattr(encoders, "build_target", lambda *a, **k: FakeEncoder(frame_text=True, seed=1))
    with pytest.raises(EncoderMismatchError, match="rebuilt encoder 'random' has fingerprint .* trained on"):
        evaluate_runs([run_dir], episodes=1, progress=False)
    from rclip_policy.encoders import weights as W

    monkeypatch.setattr(W, "weights_fingerprint", lambda spec: "rebuilt")  # the shipped files changed
    with pytest.raises(EncoderMismatchError, match="weights_fingerprint: None -> 'rebuilt'"):
        evaluate_runs([run_dir], episodes=1, progress=False)
    assert evaluation_files(run_dir) == []  # nothing written


def test_evaluate_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no run record for 'nope'.*run id under"):
        evaluate_runs(["nope"], episodes=1, out=tmp_path)
    with pytest.raises(ValueError, match="unknown checkpoint 'last'"):
        evaluate_runs(["nope"], episodes=1, checkpoint="last", out=tmp_path)


def test_expert_and_floor_rows_grow_too(tmp_path: Path, fake_demos) -> None:
    (expert,) = run_kitchen(_tiny(tmp_path, encoder="expert", horizon=60), progress=False)
    (floor,) = run_kitchen(_tiny(tmp_path, encoder="proprio"), progress=False)
    runs = tmp_path / "runs"
    out = evaluate_runs([expert.run_id, floor.run_id], episodes=2, first_episode=0, out=runs, progress=False)
    assert [(e.run_id, e.checkpoint, e.agree) for e in out] == [(expert.run_id, "best", 2), (floor.run_id, "best", 2),
                                                               (floor.run_id, "final", 2)]
    evaluate_runs([expert.run_id, floor.run_id], episodes=3, first_episode=2, out=runs, progress=False)
    (longer,) = run_kitchen(_tiny(tmp_path / "b", encoder="expert", horizon=60, episodes=5), progress=False)
    merged = {r.encoder: r for r in load_records([runs])}
    assert merged["expert"].outcomes == longer.outcomes and len(merged["proprio"].outcomes) == 5
    tables = build_tables(list(merged.values()), tmp_path / "tables", n_resamples=99)
    assert "n=5" in tables["main_md"].read_text()


def test_evaluate_keeps_one_session_open_at_a_time(tmp_path: Path, fake_demos, monkeypatch) -> None:
    """A session holds its evaluation workers (envs and an encoder apiece) until it is closed: a re-test of many
    runs closes one run's session before the next one starts, and the last at the end. (It once kept every run's
    open until the end: a 25-run shifted re-test with 2 workers filled 24 GB.)"""
    (expert,) = run_kitchen(_tiny(tmp_path, encoder="expert", horizon=60), progress=False)
    (floor,) = run_kitchen(_tiny(tmp_path, encoder="proprio"), progress=False)
    live: set[int] = set()
    open_at_start: list[int] = []

    class Tracked(evaluate_mod.Session):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            open_at_start.append(len(live))
            live.add(id(self))

        def close(self) -> None:
            live.discard(id(self))
            super().close()

    monkeypatch.setattr(evaluate_mod, "Session", Tracked)
    out = evaluate_runs([expert.run_id, floor.run_id], episodes=1, first_episode=3, out=tmp_path / "runs",
                        progress=False)
    assert [e.run_id for e in out] == [expert.run_id, floor.run_id, floor.run_id]
    assert open_at_start == [0, 0] and not live


def test_final_checkpoint_table_follows_its_own_seeds(fake_demos, saved_run) -> None:
    """Extending only the best checkpoint: the final table keeps its own (fewer) episodes, paired by seed."""
    rec, run_dir = saved_run.record, saved_run.run_dir
    evaluate_runs([run_dir], episodes=1, first_episode=2, checkpoint="best", progress=False)
    (merged,) = load_records([run_dir])
    (final,) = final_checkpoint_records([merged])
    assert len(merged.outcomes) == 3 and final.outcomes == rec.config["details"]["final_outcomes"]
    cells = episode_cells([final])[merged.encoder][merged.task]
    assert list(cells[merged.seed]) == [EVAL0, EVAL0 + 1]


def test_evaluate_command(tmp_path: Path, fake_demos, saved_run) -> None:
    rec, run_dir = saved_run.record, saved_run.run_dir
    cli = CliRunner()
    res = cli.invoke(app, ["evaluate", str(run_dir), "--episodes", "1", "--first-episode", "2", "--checkpoint",
                           "best"], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert rec.run_id in res.output and "1000002-1000002" in res.output and "rclip-bench table" in res.output
    assert read_record(run_dir / "eval-2-1-best.json").which_checkpoint == "best"
    res = cli.invoke(app, ["evaluate", "nope", "--episodes", "1", "--out", str(tmp_path / "runs")])
    assert res.exit_code == 2 and "no run record for 'nope'" in res.output
    res = cli.invoke(app, ["evaluate", str(run_dir), "--episodes", "1", "--device", "gpu"])
    assert res.exit_code == 2 and "unknown device 'gpu'" in res.output
    (run_dir / POLICY_WEIGHTS).unlink()
    res = cli.invoke(app, ["evaluate", str(run_dir), "--episodes", "1", "--first-episode", "3"], env={"COLUMNS": "200"})
    assert res.exit_code == 1 and "is missing" in res.output



def test_evaluate_eval_workers_reaches_the_session(fake_demos, saved_run, monkeypatch) -> None:
    """`evaluate --eval-workers N` sets the episodes' processes of the session that re-tests (not the run's own:
    it plays no part in the outcomes); left out, the default (0: one per core) holds."""
    seen = []
    real = evaluate_mod.Session

    def recording(cfg, *args, **kw):
        seen.append(cfg.eval_workers)
        return real(cfg, *args, **kw)

    monkeypatch.setattr(evaluate_mod, "Session", recording)
    res = CliRunner().invoke(app, ["evaluate", str(saved_run.run_dir), "--episodes", "1", "--first-episode", "4",
                                   "--checkpoint", "best", "--eval-workers", "1"])
    assert res.exit_code == 0, res.output
    evaluate_runs([saved_run.run_dir], episodes=1, first_episode=5, checkpoint="best", progress=False)
    assert seen == [1, 0]


# ------------------------------------------------------------------------------------------------ devices
def test_device_auto_resolves_to_cpu_here_and_keeps_cpu_run_ids(tmp_path: Path) -> None:
    if torch.cuda.is_available():
        pytest.skip("a CUDA machine: auto means cuda there")
    cfg = _tiny(tmp_path, encoder="random", device="auto")
    assert resolve_run(cfg).specs.device == "cpu" and cfg.device == "auto"  # resolved into the run's own specs
    auto = planned_runs(_tiny(tmp_path, encoder="random", device="auto"))[0].run_ids
    assert auto == planned_runs(_tiny(tmp_path, encoder="random", device="cpu"))[0].run_ids
    with pytest.raises(ValueError, match="CUDA is not available here; use --device cpu or auto"):
        validate_config(_tiny(tmp_path, device="cuda"))
    with pytest.raises(ValueError, match="unknown device 'gpu'"):
        validate_config(_tiny(tmp_path, device="gpu"))


def test_saved_json_is_plain_and_complete(saved_run) -> None:
    rec, run_dir = saved_run.record, saved_run.run_dir
    meta = json.loads((run_dir / POLICY_JSON).read_text())
    assert meta["config"] | {"encoder_object": False} == meta["config"]
    assert {k: meta["config"][k] for k in ("encoder", "image_size", "horizon", "device")} == {
        "encoder": "random", "image_size": 32, "horizon": 3, "device": "cpu"}
    assert meta["encoder_identity"] == {k: rec.config[k] for k in meta["encoder_identity"]}
    assert meta["encoder_dtype"] == "float32" and meta["policy"]["hidden"] == [256, 256]


# ---------------------------------------------------------------------------------------- the GPU check
def test_gpu_check_parses_and_its_throughput_part_runs_on_cpu(capsys) -> None:
    """``benchmarks/gpu_check.sh`` can only run on a CUDA machine; here: it parses, and its Python throughput part
    runs with --device cpu at a tiny size (its kitchen part was run by hand on CPU: gpu_check.py's docstring)."""
    import importlib.util
    import subprocess

    root = Path(__file__).resolve().parents[1] / "benchmarks"
    subprocess.run(["bash", "-n", str(root / "gpu_check.sh")], check=True)
    spec = importlib.util.spec_from_file_location("gpu_check", root / "gpu_check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.throughput("cpu", "RCLIP-Tiny", batch=2, seconds=0.05)
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in lines[1:]] == ["float32", "bfloat16"] and all("frames/s" in ln for ln in lines[1:])
