"""The benchmark pipeline's parts: feature cache, train/test feature parity, determinism, resume, validation.

Fast: a tiny fake encoder (an ``nn.Module`` with the ``FrozenEncoder`` methods the pipeline uses), synthetic
demo episodes instead of collected ones, evaluation horizons of a few steps. Only the kitchen envs are real.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from rclip_policy import pipeline
from rclip_policy.pipeline import run as run_mod
from rclip_policy.pipeline import session as session_mod
from rclip_policy.baselines.heads import LIVHead
from rclip_policy.data.episodes import Episode
from rclip_policy.envs.tasks import UnknownNameError
from rclip_policy.eval.feature_cache import CacheWarning, EpisodeFeatures, cached_features, encoder_digest
from rclip_policy.eval.records import RecordError, RunRecord, load_records, record_path
from rclip_policy.eval.rollout import ExpertAgent, FeatureAgent, KitchenEvaluator, eval_seeds, val_seeds
from rclip_policy.pipeline import KitchenRunConfig, planned_runs, print_summary, run_kitchen, train_policy

from fakes import FakeEncoder

D = 8


def _episode(seed: int, t: int = 5, size: int = 16, task: str = "switch_on_light") -> Episode:
    rng = np.random.default_rng(seed)
    return Episode(
        task=task, instruction="switch on light", seed=seed,
        rgb=rng.integers(0, 256, (t + 1, size, size, 3), dtype=np.uint8),
        mask=rng.integers(0, 2, (t + 1, size, size), dtype=np.uint8),
        proprio=rng.normal(size=(t + 1, 9)).astype(np.float32),
        actions=np.tanh(rng.normal(size=(t, 9))).astype(np.float32),
        rewards=np.zeros(t, np.float32), success=np.r_[np.zeros(t - 1, bool), [True]],
    )


# -------------------------------------------------------------------------------------------- feature cache
def test_cache_miss_then_hit(tmp_path: Path) -> None:
    enc, eps = FakeEncoder(), [_episode(0), _episode(1, t=3)]
    loads = []

    def loader():
        loads.append(1)
        return eps

    first = cached_features(enc, loader, tmp_path, "dataset-a", image_size=16)
    calls = enc.image_calls
    assert not first.hit and first.path.exists() and loads == [1] and calls == 6 + 4
    assert [f.image.shape for f in first.features] == [(6, D), (4, D)]
    assert [f.text.shape for f in first.features] == [(1, D), (1, D)]  # frame-free text: once per episode
    second = cached_features(enc, loader, tmp_path, "dataset-a", image_size=16)
    assert second.hit and loads == [1] and enc.image_calls == calls  # neither loaded nor encoded again
    for a, b in zip(first.features, second.features):
        assert (a.task, a.seed) == (b.task, b.seed)
        for k in ("image", "text", "proprio", "actions"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    np.testing.assert_array_equal(second.features[1].actions, eps[1].actions)


def test_cache_key_tracks_data_and_weights(tmp_path: Path) -> None:
    eps = [_episode(0)]
    base = cached_features(FakeEncoder(), eps, tmp_path, "dataset-a")
    assert cached_features(FakeEncoder(), eps, tmp_path, "dataset-a").hit  # same weights, new object: hit
    assert not cached_features(FakeEncoder(), eps, tmp_path, "dataset-b").hit  # other dataset
    assert not cached_features(FakeEncoder(), eps, tmp_path, "dataset-a", image_size=32).hit
    other = FakeEncoder(seed=1)
    assert encoder_digest(other) != encoder_digest(FakeEncoder())
    res = cached_features(other, eps, tmp_path, "dataset-a")
    assert not res.hit and res.path != base.path
    assert not cached_features(FakeEncoder(frame_text=True), eps, tmp_path, "dataset-a").hit  # text mode


def test_corrupt_cache_file_is_recomputed(tmp_path: Path) -> None:
    eps = [_episode(0)]
    good = cached_features(FakeEncoder(), eps, tmp_path, "d")
    good.path.write_bytes(b"not an npz file")
    with pytest.warns(CacheWarning, match="unreadable"):
        again = cached_features(FakeEncoder(), eps, tmp_path, "d")
    assert not again.hit
    np.testing.assert_array_equal(again.features[0].image, good.features[0].image)
    assert cached_features(FakeEncoder(), eps, tmp_path, "d").hit  # rewritten intact


def test_frame_dependent_text_rows(tmp_path: Path) -> None:
    enc, ep = FakeEncoder(frame_text=True), _episode(3, t=4)
    feats = cached_features(enc, [ep], tmp_path, "d").features[0]
    assert feats.text.shape == (5, D)
    t = 3
    expect = enc.encode_text_with_frames([ep.instruction], ep.rgb[:1], ep.mask[:1], ep.rgb[t:t + 1], ep.mask[t:t + 1])
    np.testing.assert_allclose(feats.text[t], expect[0].numpy(), atol=1e-6)


class _Env:
    instruction = "switch on light"


def _obs(ep: Episode, t: int) -> dict:
    return {"pixels": ep.rgb[t], "mask": ep.mask[t], "proprio": ep.proprio[t]}


def test_rollout_features_match_training_features(tmp_path: Path) -> None:
    """What the policy sees at test time is exactly what BC trained on (head applied the same way)."""
    enc, eps = FakeEncoder(frame_text=True), [_episode(0), _episode(1)]
    feats = cached_features(enc, eps, tmp_path, "d").features
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        head = LIVHead("mlp", D, hidden=16).eval()
        for p in head.parameters():  # zero-initialised residuals would make the head the identity
            p.data.normal_(0, 0.3)
    train = pipeline.bc_dataset(feats, head, torch.device("cpu")).inputs()
    agent = FeatureAgent(policy=None, encoder=enc, head=head)
    agent.reset([_Env(), _Env()], [_obs(eps[0], 0), _obs(eps[1], 0)], [0, 1])
    for t in (0, 2, 4):
        x = agent.features([0, 1], [_obs(eps[0], t), _obs(eps[1], t)])
        np.testing.assert_allclose(x[0], train[t], atol=1e-5)
        np.testing.assert_allclose(x[1], train[eps[0].length + t], atol=1e-5)
    x = agent.features([1], [_obs(eps[1], 2)])  # a subset of slots (others finished): rows follow the slots
    np.testing.assert_allclose(x[0], train[eps[0].length + 2], atol=1e-5)


# ---------------------------------------------------------------------------------------------- determinism
def _features(n: int = 3, t: int = 8) -> list[EpisodeFeatures]:
    rng = np.random.default_rng(0)

    def unit(rows: int) -> np.ndarray:
        x = rng.normal(size=(rows, D)).astype(np.float32)
        return x / np.linalg.norm(x, axis=1, keepdims=True)

    return [EpisodeFeatures("switch_on_light", "switch on light", i, unit(t + 1), unit(1),
                            rng.normal(size=(t + 1, 9)).astype(np.float32),
                            np.tanh(rng.normal(size=(t, 9))).astype(np.float32)) for i in range(n)]


def test_train_policy_is_deterministic() -> None:
    cfg = KitchenRunConfig(steps=30, eval_every=10, liv_steps=5, head="mlp")
    feats = _features()

    def evaluate(policy, head, step):  # a deterministic function of the weights, like a seeded rollout
        return float(torch.sigmoid(policy.net[0].weight.sum()).item() > 0.5) * step / 30

    runs = [train_policy(feats, cfg, seed, evaluate=evaluate) for seed in (3, 3, 4)]
    a, b, c = (r.result for r in runs)
    assert a.loss_curve == b.loss_curve and a.eval_curve == b.eval_curve and a.best_step == b.best_step
    for k, v in a.final_state.items():
        assert torch.equal(v, b.final_state[k])
    for k, v in runs[0].head.state_dict().items():
        assert torch.equal(v, runs[1].head.state_dict()[k])
    assert a.loss_curve != c.loss_curve  # the seed matters
    assert [s for s, _ in a.eval_curve] == [10, 20, 30]


# ------------------------------------------------------------------------------ run_kitchen with fake demos
@pytest.fixture
def fake_demos(monkeypatch):
    """Replace demo collection by synthetic episodes (no rendering); counts collections."""
    calls: list[str] = []

    def collect(cfg, out, progress=True):
        calls.append(cfg.task)
        target = Path(out) / "rclip" / f"{cfg.name}-v0"
        target.mkdir(parents=True, exist_ok=True)
        meta = {"task": cfg.task, "config": asdict(cfg), "seeds": list(range(cfg.episodes))}
        (target / "rclip.json").write_text(json.dumps(meta))
        return target

    def load(path):
        meta = json.loads((Path(path) / "rclip.json").read_text())
        return [_episode(s, t=6, size=meta["config"]["image_size"], task=meta["task"]) for s in meta["seeds"]]

    monkeypatch.setattr(session_mod, "collect_demos", collect)
    monkeypatch.setattr(session_mod, "load_demos", load)
    return calls


def _tiny(tmp_path: Path, **kw) -> KitchenRunConfig:
    base = dict(encoder="proprio", tasks=("switch_on_light",), demos=2, episodes=2, val_episodes=1, steps=6,
                eval_every=3, liv_steps=3, image_size=32, horizon=3, out=tmp_path / "runs",
                data_dir=tmp_path / "demos", cache_dir=tmp_path / "cache")
    return KitchenRunConfig(**(base | kw))


def _same_results(a: RunRecord, b: RunRecord) -> None:
    assert (a.run_id, a.outcomes, a.eval_curve) == (b.run_id, b.outcomes, b.eval_curve)
    for key in ("loss_curve", "final_outcomes", "best_step", "episode_lengths"):
        assert a.config["details"][key] == b.config["details"][key]


def test_run_kitchen_deterministic_with_features(tmp_path: Path, fake_demos, monkeypatch) -> None:
    import rclip_policy.encoders as encoders

    monkeypatch.setattr(encoders, "build_encoder", lambda *a, **k: FakeEncoder(frame_text=True))
    shared = dict(encoder="random", cache_dir=tmp_path / "cache", data_dir=tmp_path / "demos")
    (a,) = run_kitchen(_tiny(tmp_path / "a", **shared), progress=False)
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


def test_config_changes_give_new_runs(tmp_path: Path) -> None:
    base = planned_runs(_tiny(tmp_path))[0].run_ids["switch_on_light"]
    assert planned_runs(_tiny(tmp_path, out=tmp_path / "elsewhere"))[0].run_ids["switch_on_light"] == base
    assert planned_runs(_tiny(tmp_path, steps=7))[0].run_ids["switch_on_light"] != base
    multi = planned_runs(_tiny(tmp_path, tasks=("switch_on_light", "slide_cabinet"), multitask=True, seeds=(0, 1)))
    assert [(u.tasks, u.seed) for u in multi] == [(("switch_on_light", "slide_cabinet"), 0),
                                                   (("switch_on_light", "slide_cabinet"), 1)]
    assert multi[0].run_ids["switch_on_light"] != base


def test_rebuilt_shipped_weights_give_new_run_ids(tmp_path: Path, monkeypatch) -> None:
    """Run ids hash the shipped files' sha256 chain, so records of older weights are never reused."""
    import shutil

    from rclip_policy.encoders import weights as W

    for name in ("clip-mini", "alpha-mini", "robotic-mini"):
        for suffix in (".json", ".safetensors"):
            shutil.copy(W.WEIGHTS_DIR / f"{name}{suffix}", tmp_path / f"{name}{suffix}")
    monkeypatch.setattr(W, "WEIGHTS_DIR", tmp_path)
    fp = W.weights_fingerprint("shipped:robotic-mini")
    assert fp is not None and fp != W.weights_fingerprint("shipped:clip-mini")
    assert W.weights_fingerprint("random") is None
    cfg = _tiny(tmp_path, encoder="robotic")
    before = planned_runs(cfg)[0].run_ids["switch_on_light"]
    meta = json.loads((tmp_path / "alpha-mini.json").read_text())
    meta["sha256"] = "0" * 64  # a rebuilt base changes the fingerprint of everything on top of it
    (tmp_path / "alpha-mini.json").write_text(json.dumps(meta))
    assert W.weights_fingerprint("shipped:robotic-mini") != fp
    assert planned_runs(cfg)[0].run_ids["switch_on_light"] != before


def test_run_kitchen_restores_torch_threads(tmp_path: Path, fake_demos) -> None:
    import torch

    threads = torch.get_num_threads()
    (rec,) = run_kitchen(_tiny(tmp_path, threads=1), progress=False)
    assert torch.get_num_threads() == threads and len(rec.outcomes) == 2
    with pytest.raises(ValueError, match="threads"):
        run_kitchen(_tiny(tmp_path, threads=0), progress=False)


def test_lockstep_evaluation_matches_sequential_and_writes_video(tmp_path: Path) -> None:
    """Episodes stepped in lock-step (batched agent calls, finishing at different steps) give the same outcomes."""
    seeds = eval_seeds(3)
    results = []
    for n_envs in (1, 2):
        with KitchenEvaluator(image_size=32, n_envs=n_envs, horizon=60) as ev:
            results.append(ev.evaluate(ExpertAgent(), "switch_on_light", seeds))
            assert len(ev.envs("switch_on_light", n_envs, render=False)) == n_envs  # built once, reused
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


def test_mount_shift_reaches_demos_and_evaluation_and_the_run_id(tmp_path: Path) -> None:
    from rclip_policy.pipeline import Session, run_config, validate_config

    default, wide = _tiny(tmp_path), _tiny(tmp_path, mount_shift=0.1)
    assert "mount_shift" not in run_config(default, "proprio", ["switch_on_light"])  # earlier run ids stay valid
    assert run_config(wide, "proprio", ["switch_on_light"])["mount_shift"] == 0.1
    assert planned_runs(wide)[0].run_ids != planned_runs(default)[0].run_ids
    s = Session(wide, progress=False)
    assert s.evaluator.randomization.mount_xy == 0.1
    assert len(s.features("switch_on_light")) == 2
    s.close()
    assert [d.name for d in (tmp_path / "demos" / "rclip").iterdir() if d.is_dir()] == [
        "switch_on_light-default-32px-noise010-seed0-n2-mount100mm-v0"]
    with pytest.raises(ValueError, match="mount_shift must be >= 0"):
        validate_config(_tiny(tmp_path, mount_shift=-0.1))


def test_bc_hidden_reaches_the_policy_and_the_run_id(tmp_path: Path) -> None:
    from rclip_policy.pipeline import run_config, validate_config

    trained = train_policy(_features(), KitchenRunConfig(steps=3, eval_every=3, liv_steps=2, bc_hidden=(16, 8)), 0)
    assert trained.result.policy.hidden == (16, 8)
    assert [m.out_features for m in trained.result.policy.net if isinstance(m, torch.nn.Linear)] == [16, 8, 9]
    assert run_config(_tiny(tmp_path), "proprio", ["switch_on_light"])["bc"]["hidden"] == [256, 256]
    wide = _tiny(tmp_path, bc_hidden=(1024, 1024))
    assert run_config(wide, "proprio", ["switch_on_light"])["bc"]["hidden"] == [1024, 1024]
    assert planned_runs(wide)[0].run_ids != planned_runs(_tiny(tmp_path))[0].run_ids
    for bad in ((), (256, 0)):
        with pytest.raises(ValueError, match="bc_hidden must be"):
            validate_config(_tiny(tmp_path, bc_hidden=bad))


def test_published_floor_and_ceiling_run_ids_are_reproduced(tmp_path: Path) -> None:
    """New settings must keep the run ids of published tables at their defaults (else resume and dedup break).

    The proprio and expert rows do not depend on encoder weights, so their ids are fixed by the config schema.
    """
    bundle = Path(__file__).resolve().parents[1] / "results" / "kitchen-per-task" / "records.jsonl"
    recs = [r for r in load_records([bundle]) if r.encoder in ("proprio", "expert")]
    assert len(recs) == 30
    for r in recs:
        cfg = _tiny(tmp_path, encoder=r.encoder, tasks=(r.task,), seeds=(r.seed,), demos=50, episodes=10,
                    val_episodes=2, steps=20_000, eval_every=10_000, liv_steps=500, image_size=128, horizon=None)
        assert planned_runs(cfg)[0].run_ids[r.task] == r.run_id, (r.encoder, r.task, r.seed)


def test_run_id_of_a_fixed_config_is_pinned() -> None:
    """The run id (and the settings it hashes) of one fixed config, as computed before pipeline.py became a
    package: a refactor that changes either orphans every stored record (resume and dedup break)."""
    from rclip_policy.pipeline import run_config, validate_config

    cfg = KitchenRunConfig(encoder="random", tasks=("slide_cabinet", "switch_on_light"), multitask=True, seeds=(0, 1),
                           demos=10, episodes=4, val_episodes=0, steps=1000, eval_every=500, liv_steps=100,
                           head="linear", image_size=64, noise=0.05, mount_shift=0.1, bc_hidden=(512,), horizon=50,
                           out=Path("elsewhere"), video=True, threads=2)  # paths, video, threads: not hashed
    encoder, tasks = validate_config(cfg)
    settings = run_config(cfg, encoder, tasks)
    assert settings["bc"] == {"batch_size": 32, "eval_every": 500, "hidden": [512], "log_every": 100, "lr": 0.001,
                              "min_std": 0.001, "steps": 1000}
    assert settings["train_tasks"] == ["slide_cabinet", "switch_on_light"] and settings["weights_fingerprint"] is None
    assert [u.run_ids for u in planned_runs(cfg)] == [
        {"slide_cabinet": "random__slide_cabinet__s0__f5bff8f7b0",
         "switch_on_light": "random__switch_on_light__s0__f5bff8f7b0"},
        {"slide_cabinet": "random__slide_cabinet__s1__f5bff8f7b0",
         "switch_on_light": "random__switch_on_light__s1__f5bff8f7b0"}]
    assert planned_runs(KitchenRunConfig(encoder="proprio"))[0].run_ids == {
        "open_microwave": "proprio__open_microwave__s0__1d23e22f76"}
    assert planned_runs(KitchenRunConfig(encoder="expert"))[0].run_ids == {
        "open_microwave": "expert__open_microwave__s0__e491bdf066"}


def test_published_records_of_the_shipped_encoders_keep_their_run_ids(tmp_path: Path) -> None:
    """Every record of the latest published table (all six rows, made with the shipped weights) is found again
    by a config with its settings: ``rclip-bench kitchen`` resumes from it instead of redoing it."""
    bundle = Path(__file__).resolve().parents[1] / "results" / "kitchen-per-task-mount10-jitter0" / "records.jsonl"
    recs = load_records([bundle])
    assert len(recs) == 60 and len({r.encoder for r in recs}) == 6
    for r in recs:
        c = r.config
        cfg = _tiny(tmp_path, encoder=r.encoder, tasks=(r.task,), seeds=(r.seed,), demos=50, episodes=10,
                    val_episodes=2, steps=20_000, eval_every=10_000, liv_steps=500, image_size=128, horizon=None,
                    mount_shift=c["mount_shift"], weights=c.get("weights"))
        assert planned_runs(cfg)[0].run_ids[r.task] == r.run_id, (r.encoder, r.task, r.seed)


# ------------------------------------------------------------------------------ plug-in and image-only encoders
def _image_only(name: str = "tiny-image", dim: int = 6):
    from rclip_policy.encoders import ImagePreprocess, ModuleEncoder

    torch.manual_seed(0)
    return ModuleEncoder(nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(3, dim)),
                         ImagePreprocess(size=16), name=name)


def test_encoder_object_with_onehot_text(tmp_path: Path, fake_demos) -> None:
    """An image-only encoder object runs end to end with one-hot instructions; the record says the LIV
    image-text terms were off, and the label carries the text source."""
    cfg = _tiny(tmp_path, encoder=_image_only(), text="onehot")
    (rec,) = run_kitchen(cfg, progress=False)
    assert rec.encoder == "tiny-image+text:onehot" and rec.run_id.startswith("tiny-image+text-onehot__")
    assert rec.config["text"] == "onehot" and rec.config["encoder_fingerprint"] == cfg.encoder.fingerprint
    assert rec.config["details"]["liv_text_terms"].startswith("off: the instruction features come from 'onehot'")
    assert "clip" not in rec.config["details"]["liv_final_loss"]  # only the image VIP term was trained
    (again,) = run_kitchen(cfg, progress=False)  # resumed from the record
    assert again.to_dict() == rec.to_dict() and fake_demos == ["switch_on_light"]


def test_image_only_encoder_without_text_source_fails_before_any_work(tmp_path: Path, fake_demos) -> None:
    from rclip_policy.encoders import EncoderContractError

    with pytest.raises(EncoderContractError, match="no text tower.*--text-encoder clip.*--text onehot"):
        run_kitchen(_tiny(tmp_path, encoder=_image_only()), progress=False)
    assert fake_demos == [] and not (tmp_path / "runs" / "records").exists()


def test_broken_plugin_is_refused_on_the_probe_batch(tmp_path: Path, fake_demos) -> None:
    """A plug-in returning the wrong shape fails with one clear error before any demo is collected or encoded:
    no record and no cache entry is written."""
    from rclip_policy.encoders import EncoderContractError, register_encoder, unregister_encoder

    class WrongShape(FakeEncoder):
        def image_features(self, rgb, mask):
            return super().image_features(rgb, mask)[:, :3]  # embed_dim says 8

    @register_encoder("wrong-shape-enc")
    def make():
        return WrongShape()

    try:
        with pytest.raises(EncoderContractError, match=r"'fake'.*encode_image returned shape \(2, 3\)"):
            run_kitchen(_tiny(tmp_path, encoder="wrong-shape-enc"), progress=False)
    finally:
        unregister_encoder("wrong-shape-enc")
    assert fake_demos == [] and not (tmp_path / "runs" / "records").exists() and not (tmp_path / "cache").exists()


def test_text_source_options_are_checked_and_hashed(tmp_path: Path) -> None:
    from rclip_policy.pipeline import validate_config

    base = planned_runs(_tiny(tmp_path, encoder="clip"))[0].run_ids["switch_on_light"]
    paired = planned_runs(_tiny(tmp_path, encoder="clip", text_encoder="robotic"))[0].run_ids["switch_on_light"]
    assert paired.startswith("clip+text-robotic__") and paired != base
    assert validate_config(_tiny(tmp_path, encoder="timm:test_vit", text_encoder="alpha-clip"))[0] == \
        "timm:test_vit+text:alpha"
    with pytest.raises(ValueError, match="either --text onehot or --text-encoder"):
        validate_config(_tiny(tmp_path, encoder="clip", text_encoder="clip", text="onehot"))
    with pytest.raises(ValueError, match="not to the 'proprio' baseline"):
        validate_config(_tiny(tmp_path, encoder="proprio", text="onehot"))
    with pytest.raises(UnknownNameError, match="unknown text source 'bow'"):
        validate_config(_tiny(tmp_path, encoder="clip", text="bow"))
    with pytest.raises(UnknownNameError, match="unknown encoder 'dinov9'.*timm:<timm model name>.*proprio"):
        validate_config(_tiny(tmp_path, encoder="dinov9"))


def test_gymnasium_robotics_import_notice_is_not_printed() -> None:
    """gymnasium-robotics prints an AdroitHand reward notice on first import, into the demos progress bar."""
    import subprocess
    import sys

    code = "from rclip_policy.envs.kitchen import _kitchen_robot\n_kitchen_robot('microwave').close()\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert "AdroitHand" not in out.stderr + out.stdout


def test_file_weights_enter_the_run_id_by_content(tmp_path: Path) -> None:
    """A weight file replaced in place gets new run ids (its sha256 is hashed), for built-ins and plug-ins."""
    from rclip_policy.encoders import build_encoder, save_encoder

    ckpt = save_encoder(build_encoder("clip", weights="random:RCLIP-Tiny", seed=0), tmp_path / "w" / "clip-a")
    ids = []
    for seed in (0, 1):
        if seed:
            save_encoder(build_encoder("clip", weights="random:RCLIP-Tiny", seed=seed), tmp_path / "w" / "clip-a")
        for enc in ("clip", "timm:test_vit"):
            ids.append(planned_runs(_tiny(tmp_path, encoder=enc, weights=f"file:{ckpt}"))[0].run_ids["switch_on_light"])
    assert ids[0] != ids[2] and ids[1] != ids[3]  # same path, new content: new run ids
