"""Ctrl-C in the test phase keeps the trained policy: a rerun tests it instead of training again, and writes the
record an uninterrupted run writes (``pipeline.resume``)."""

import json

import pytest
from fakes import FakeEncoder, tiny_run_config

import rclip_policy.encoders as encoders
import rclip_policy.pipeline.units as units
from rclip_policy.eval.records import record_path
from rclip_policy.pipeline import run_kitchen
from rclip_policy.pipeline.resume import TRAINING_JSON
from rclip_policy.pipeline.session import Session

pytestmark = pytest.mark.render  # tiny test episodes in the real kitchen


def _interrupt_testing(monkeypatch):
    def test(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(Session, "test", test)


def test_a_rerun_after_ctrl_c_in_the_test_phase_resumes_from_the_kept_policy(tmp_path, fake_demos, monkeypatch):
    monkeypatch.setattr(encoders, "build_target", lambda *a, **k: FakeEncoder(frame_text=True))
    (whole,) = run_kitchen(tiny_run_config(tmp_path / "a", encoder="random"), progress=False)
    cfg = tiny_run_config(tmp_path / "b", encoder="random")
    with monkeypatch.context() as mp:
        _interrupt_testing(mp)
        with pytest.raises(KeyboardInterrupt):
            run_kitchen(cfg, progress=False)
    run_dir = record_path(cfg.out / "records", whole.run_id).parent
    assert not (run_dir / "record.json").exists()  # the test phase never finished
    assert {"policy.json", "policy.safetensors", TRAINING_JSON} <= {p.name for p in run_dir.iterdir()}

    def no_training(*args, **kwargs):
        raise AssertionError("trained again instead of resuming")

    monkeypatch.setattr(units, "train_policy", no_training)
    (resumed,) = run_kitchen(cfg, progress=False)
    assert resumed.run_id == whole.run_id and resumed.outcomes == whole.outcomes
    assert (resumed.eval_curve, resumed.best_success, resumed.final_success) == (
        whole.eval_curve, whole.best_success, whole.final_success)
    same = ("best_step", "final_outcomes", "loss_curve", "liv_final_loss", "test_seeds", "episode_lengths")
    assert {k: resumed.config["details"][k] for k in same} == {k: whole.config["details"][k] for k in same}
    assert resumed.config["details"]["resumed_training"] is True and "resumed_training" not in whole.config["details"]
    assert resumed.timings["bc"] == pytest.approx(json.loads((run_dir / TRAINING_JSON).read_text())["timings"]["bc"])


def test_a_damaged_kept_policy_is_trained_again(tmp_path, fake_demos, monkeypatch):
    monkeypatch.setattr(encoders, "build_target", lambda *a, **k: FakeEncoder(frame_text=True))
    cfg = tiny_run_config(tmp_path, encoder="random")
    with monkeypatch.context() as mp:
        _interrupt_testing(mp)
        with pytest.raises(KeyboardInterrupt):
            run_kitchen(cfg, progress=False)
    (kept,) = cfg.out.glob(f"records/*/{TRAINING_JSON}")
    kept.write_text("{not json")
    calls = []
    real = units.train_policy
    monkeypatch.setattr(units, "train_policy", lambda *a, **k: calls.append(1) or real(*a, **k))
    (rec,) = run_kitchen(cfg, progress=False)
    assert calls == [1] and "resumed_training" not in rec.config["details"]
