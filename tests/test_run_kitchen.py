"""``run_kitchen`` and BC training: determinism, resume from records, corrupt records, torch threads, lock-step
evaluation, the expert ceiling, names refused before any work, and the summary table.

Fast: the fake encoder, synthetic demos (the ``fake_demos`` fixture of conftest.py), evaluation horizons of a
few steps. Only the kitchen envs are real.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from rclip_policy import pipeline
from rclip_policy.pipeline import run as run_mod
from rclip_policy.envs.tasks import UnknownNameError
from rclip_policy.eval.records import RecordError, RunRecord, load_records, record_path
from rclip_policy.rollouts.rollout import ExpertAgent, KitchenEvaluator, eval_seeds, val_seeds
from rclip_policy.pipeline import KitchenRunConfig, print_summary, run_kitchen, train_policy

from fakes import episode_features as _features
from fakes import tiny_run_config as _tiny


# ---------------------------------------------------------------------------------------------- determinism
def test_train_policy_is_deterministic() -> None:
    cfg = KitchenRunConfig(steps=30, eval_every=10, liv_steps=5, head="mlp")
    feats = _features()

    def evaluate(policy, head, step):  # a deterministic function of the weights, like a seeded rollout
        return float(torch.sigmoid(policy.net[0].weight.sum()).item() > 0.5) * step / 30

    runs = [train_policy(feats, cfg.specs().training, seed, evaluate=evaluate) for seed in (3, 3, 4)]
    a, b, c = (r.result for r in runs)
    assert a.loss_curve == b.loss_curve and a.eval_curve == b.eval_curve and a.best_step == b.best_step
    for k, v in a.final_state.items():
        assert torch.equal(v, b.final_state[k])
    for k, v in runs[0].head.state_dict().items():
        assert torch.equal(v, runs[1].head.state_dict()[k])
    assert a.loss_curve != c.loss_curve  # the seed matters
    assert [s for s, _ in a.eval_curve] == [10, 20, 30]


# ------------------------------------------------------------------------------ run_kitchen with fake demos
def _same_results(a: RunRecord, b: RunRecord) -> None:
    assert (a.run_id, a.outcomes, a.eval_curve) == (b.run_id, b.outcomes, b.eval_curve)
    for key in ("loss_curve", "final_outcomes", "best_step", "episode_lengths"):
        assert a.config["details"][key] == b.config["details"][key]


def test_run_kitchen_deterministic_with_features(tmp_path: Path, fake_demos, saved_run) -> None:
    """Run a is conftest's saved run (this tiny config on the frame-dependent fake encoder, made earlier in the
    session on an empty feature cache); run b repeats it here on a copy of a's cache."""
    a = saved_run.record
    shared = dict(encoder="random", cache_dir=tmp_path / "cache", data_dir=tmp_path / "demos")
    (b,) = run_kitchen(_tiny(tmp_path / "b", **shared), progress=False)
    _same_results(a, b)
    assert a.config["details"]["feature_cache_hit"] == {"switch_on_light": False}
    assert b.config["details"]["feature_cache_hit"] == {"switch_on_light": True}
    assert len(a.outcomes) == 2 and a.config["details"]["test_seeds"] == eval_seeds(2)
    assert a.encoder == "random" and a.config["head"] == "mlp"


def test_resume_skips_finished_runs(tmp_path: Path, fake_demos, monkeypatch) -> None:
    cfg = _tiny(tmp_path, seeds=(0, 1))
    first = run_kitchen(cfg, progress=False)
    assert [r.seed for r in first] == [0, 1] and fake_demos == ["switch_on_light"]
    paths = [record_path(cfg.out / "records", r.run_id) for r in first]
    stamps = [p.stat().st_mtime_ns for p in paths]

    def boom(*a, **k):
        raise AssertionError("a finished run was redone")

    session = run_mod.Session
    monkeypatch.setattr(run_mod, "Session", boom)  # nothing may even be set up
    again = run_kitchen(cfg, progress=False)
    assert [r.to_dict() for r in again] == [r.to_dict() for r in first]
    monkeypatch.setattr(run_mod, "Session", session)

    paths[1].unlink()  # seed 1 lost: only it is redone, identically
    redo = run_kitchen(cfg, progress=False)
    assert paths[0].stat().st_mtime_ns == stamps[0]
    _same_results(redo[1], first[1])


def test_corrupt_record_is_reported_and_redone(tmp_path: Path, fake_demos) -> None:
    cfg = _tiny(tmp_path)
    (rec,) = run_kitchen(cfg, progress=False)
    path = record_path(cfg.out / "records", rec.run_id)
    path.write_text('{"encoder": "proprio", "task": ')
    with pytest.raises(RecordError, match=str(path)):
        load_records([cfg.out / "records"])
    (redo,) = run_kitchen(cfg, progress=False)  # a corrupt record counts as not done
    _same_results(redo, rec)
    assert load_records([cfg.out / "records"])[0].outcomes == rec.outcomes


def test_run_kitchen_restores_torch_threads(tmp_path: Path, fake_demos) -> None:
    import torch

    threads = torch.get_num_threads()
    (rec,) = run_kitchen(_tiny(tmp_path, threads=1), progress=False)
    assert torch.get_num_threads() == threads and len(rec.outcomes) == 2
    with pytest.raises(ValueError, match="threads"):
        run_kitchen(_tiny(tmp_path, threads=0), progress=False)


@pytest.mark.render
def test_lockstep_evaluation_matches_sequential_and_writes_video(tmp_path: Path) -> None:
    """Episodes stepped in lock-step (batched agent calls, finishing at different steps) give the same outcomes."""
    seeds = eval_seeds(3)
    results = []
    for n_envs in (1, 2):
        with KitchenEvaluator(image_size=32, n_envs=n_envs, horizon=60) as ev:
            results.append(ev.evaluate(ExpertAgent(), "switch_on_light", seeds))
            pool = list(ev._pools[("switch_on_light", False, False)])  # the expert's: no frames, no masks
            assert len(ev._pools) == 1 and len(pool) == n_envs
            assert ev.envs("switch_on_light", n_envs, render=False, mask=False) == pool  # built once, reused
    (a, b) = results
    assert (a.successes, a.lengths) == (b.successes, b.lengths) and len(set(a.lengths)) == 3
    with KitchenEvaluator(image_size=32, horizon=3) as ev:
        res = ev.evaluate(ExpertAgent(), "switch_on_light", seeds[:1], video=tmp_path / "v.mp4")
    assert res.lengths == [3] and res.video is not None and res.video.exists()  # mp4, or GIF without ffmpeg


def test_expert_ceiling_rows(tmp_path: Path) -> None:
    cfg = _tiny(tmp_path, encoder="expert", seeds=(0, 1), episodes=1, horizon=None)
    recs = run_kitchen(cfg, progress=False)
    assert [(r.encoder, r.seed) for r in recs] == [("expert", 0), ("expert", 1)]
    assert recs[0].outcomes == recs[1].outcomes == [True]  # the noiseless expert solves the light switch
    assert "expert (ceiling)" in print_summary(recs, echo=False, n_resamples=100)


# --------------------------------------------------------------------------------------- validation, summary
@pytest.mark.parametrize(
    ("kw", "match"),
    [({"tasks": ("open_fridge",)}, "valid tasks: open_microwave"),
     ({"encoder": "vip"}, "valid encoders: .*robotic.*proprio"),
     ({"head": "big"}, "valid heads: identity"),
     ({"tasks": ()}, "no tasks given")],
)
def test_bad_names_fail_before_any_work(tmp_path: Path, kw: dict, match: str, fake_demos) -> None:
    with pytest.raises((UnknownNameError, ValueError), match=match):
        run_kitchen(_tiny(tmp_path, **kw), progress=False)
    assert fake_demos == [] and not (tmp_path / "runs").exists()


def test_missing_weights_fail_before_demos(tmp_path: Path, fake_demos) -> None:
    from rclip_policy.encoders import MissingWeightsError

    with pytest.raises(MissingWeightsError):
        run_kitchen(_tiny(tmp_path, encoder="clip", weights=f"file:{tmp_path}/absent.safetensors"), progress=False)
    assert fake_demos == [] and not (tmp_path / "runs" / "records").exists()


def test_all_tasks_and_seed_ranges() -> None:
    assert pipeline.resolve_tasks(["all"])[0] == "open_microwave" and len(pipeline.resolve_tasks(["all"])) == 5
    assert not set(eval_seeds(50)) & set(val_seeds(50)) and min(val_seeds(1) + eval_seeds(1)) >= 1_000_000


def test_print_summary_table() -> None:
    def rec(enc, task, seed, outcomes):
        return RunRecord(enc, task, seed, {}, "c", {}, outcomes, run_id=f"{enc}{task}{seed}")

    records = [rec("clip", "slide_cabinet", s, [True, False]) for s in (0, 1)]
    records += [rec("proprio", "slide_cabinet", 0, [False, False]), rec("clip", "turn_on_stove", 0, [True, True])]
    text = print_summary(records, echo=False, n_resamples=200)
    assert "| clip | 50.0 ± 0.0" in text and "proprio (floor)" in text and "turn_on_stove" in text
    assert "mean over tasks" in text and "n=4" in text


def test_gymnasium_robotics_import_notice_is_not_printed() -> None:
    """gymnasium-robotics prints an AdroitHand reward notice on first import, into the demos progress bar."""
    import subprocess
    import sys

    code = "from rclip_policy.envs.kitchen import _kitchen_robot\n_kitchen_robot('microwave').close()\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert "AdroitHand" not in out.stderr + out.stdout


def test_one_kitchen_command_resolves_its_run_once(tmp_path, monkeypatch):
    """The CLI resolves the config once (``resolve_run``: one ``check_config``) and passes the resolved run
    down; a rerun reuses the record without running anything."""
    from typer.testing import CliRunner

    from rclip_policy.cli import app
    from rclip_policy.pipeline import identity

    calls = []
    real = identity.check_config
    monkeypatch.setattr(identity, "check_config", lambda cfg: calls.append(cfg.device) or real(cfg))
    args = ["kitchen", "--encoder", "expert", "--task", "slide_cabinet", "--episodes", "1", "--horizon", "3",
            "--out", str(tmp_path), "--device", "auto"]
    for expected in (1, 2):
        res = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
        assert res.exit_code == 0, res.output
        assert calls == ["auto"] * expected  # once per command; the config's own device never rewritten
    assert "reusing 1 finished run record" in res.output
