"""Run ids: which settings and weights they hash (so records are reused exactly when a run would be the same),
and the pinned ids of a fixed config and of the published records (a change orphans stored records).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from rclip_policy.eval.records import load_records
from rclip_policy.pipeline import KitchenRunConfig, planned_runs, train_policy
from rclip_policy.pipeline.specs import TrainingSpec

from fakes import committed_weights
from fakes import episode_features as _features
from fakes import tiny_run_config as _tiny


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


@pytest.mark.render
def test_mount_shift_reaches_demos_and_evaluation_and_the_run_id(tmp_path: Path) -> None:
    from rclip_policy.pipeline import Session, resolve_run, validate_config

    # one demo (the real expert, rendered, on the shifted mount) is enough to see the shift reach the dataset
    default, wide = _tiny(tmp_path, demos=1), _tiny(tmp_path, mount_shift=0.1, demos=1)
    assert "mount_shift" not in resolve_run(default).settings["switch_on_light"]  # earlier run ids stay valid
    assert resolve_run(wide).settings["switch_on_light"]["mount_shift"] == 0.1
    assert planned_runs(wide)[0].run_ids != planned_runs(default)[0].run_ids
    s = Session(wide, progress=False)
    assert s.evaluator.randomization.mount_xy == 0.1
    assert len(s.features("switch_on_light")) == 1
    s.close()
    assert [d.name for d in (tmp_path / "demos" / "rclip").iterdir() if d.is_dir()] == [
        "switch_on_light-default-32px-noise010-seed0-n1-mount100mm-v0"]
    with pytest.raises(ValueError, match="mount_shift must be >= 0"):
        validate_config(_tiny(tmp_path, mount_shift=-0.1))


def test_the_scene_enters_the_run_id_of_encoder_rows_only_when_not_the_default(tmp_path: Path) -> None:
    """v1 keeps every run id; light-arm gives encoder rows new ones and reaches the demos and the evaluator; the
    proprio floor and the expert ceiling never see a frame (the same physics): their ids stay."""
    from rclip_policy.pipeline import Session, resolve_run

    default, light = _tiny(tmp_path, encoder="random"), _tiny(tmp_path, encoder="random", scene="light-arm")
    assert "scene" not in resolve_run(default).settings["switch_on_light"]
    assert resolve_run(light).settings["switch_on_light"]["scene"] == "light-arm"
    assert planned_runs(light)[0].run_ids != planned_runs(default)[0].run_ids
    for row in ("proprio", "expert"):
        assert planned_runs(_tiny(tmp_path, encoder=row, scene="light-arm"))[0].run_ids == \
            planned_runs(_tiny(tmp_path, encoder=row))[0].run_ids
    run = resolve_run(light)
    assert run.specs.demos.config("switch_on_light").scene == "light-arm"
    s = Session(light, progress=False)
    assert s.evaluator.envs("switch_on_light", 1, render=False)[0].scene.name == "light-arm"
    s.close()


def test_bc_hidden_reaches_the_policy_and_the_run_id(tmp_path: Path) -> None:
    from rclip_policy.pipeline import resolve_run, validate_config

    trained = train_policy(_features(), TrainingSpec(liv_steps=2, steps=3, eval_every=3, bc_hidden=(16, 8)), 0)
    assert trained.result.policy.hidden == (16, 8)
    assert [m.out_features for m in trained.result.policy.net if isinstance(m, torch.nn.Linear)] == [16, 8, 9]
    assert resolve_run(_tiny(tmp_path)).settings["switch_on_light"]["bc"]["hidden"] == [256, 256]
    wide = _tiny(tmp_path, bc_hidden=(1024, 1024))
    assert resolve_run(wide).settings["switch_on_light"]["bc"]["hidden"] == [1024, 1024]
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
                    val_episodes=2, steps=20_000, eval_every=10_000, liv_steps=500, image_size=128, horizon=None,
                    expert="v1")  # the committed tables' expert
        assert planned_runs(cfg)[0].run_ids[r.task] == r.run_id, (r.encoder, r.task, r.seed)


def test_run_id_of_a_fixed_config_is_pinned() -> None:
    """The run id (and the settings it hashes) of one fixed config, as computed before pipeline.py became a
    package: a refactor that changes either orphans every stored record (resume and dedup break)."""
    from rclip_policy.pipeline import check_config, run_config

    cfg = KitchenRunConfig(encoder="random", tasks=("slide_cabinet", "switch_on_light"), multitask=True, seeds=(0, 1),
                           demos=10, episodes=4, val_episodes=0, steps=1000, eval_every=500, liv_steps=100,
                           head="linear", image_size=64, noise=0.05, mount_shift=0.1, bc_hidden=(512,), horizon=50,
                           out=Path("elsewhere"), video=True, threads=2,  # paths, video, threads: not hashed
                           expert="v1")  # the original expert: left out of the settings
    encoder, tasks = check_config(cfg)
    settings = run_config(cfg.specs(), encoder, tasks, cfg.multitask)
    assert settings["bc"] == {"batch_size": 32, "eval_every": 500, "hidden": [512], "log_every": 100, "lr": 0.001,
                              "min_std": 0.001, "steps": 1000}
    assert settings["train_tasks"] == ["slide_cabinet", "switch_on_light"] and settings["weights_fingerprint"] is None
    assert [u.run_ids for u in planned_runs(cfg)] == [
        {"slide_cabinet": "random__slide_cabinet__s0__f5bff8f7b0",
         "switch_on_light": "random__switch_on_light__s0__f5bff8f7b0"},
        {"slide_cabinet": "random__slide_cabinet__s1__f5bff8f7b0",
         "switch_on_light": "random__switch_on_light__s1__f5bff8f7b0"}]
    assert "expert" not in settings
    assert planned_runs(KitchenRunConfig(encoder="proprio", expert="v1"))[0].run_ids == {
        "open_microwave": "proprio__open_microwave__s0__1d23e22f76"}
    assert planned_runs(KitchenRunConfig(encoder="expert", expert="v1"))[0].run_ids == {
        "open_microwave": "expert__open_microwave__s0__e491bdf066"}


def test_published_records_of_the_shipped_encoders_keep_their_run_ids(tmp_path: Path) -> None:
    """Every record of a published table (all six rows, made with the then shipped build v2) is found again by a
    config with its settings and the build's versioned name (``shipped:clip-mini@v2``, restored from git history
    now that v3 is shipped): ``rclip-bench kitchen`` resumes from it instead of redoing it."""
    bundle = Path(__file__).resolve().parents[1] / "results" / "kitchen-per-task-mount10-jitter0" / "records.jsonl"
    recs = load_records([bundle])
    assert len(recs) == 60 and len({r.encoder for r in recs}) == 6
    for r in recs:
        c = r.config
        cfg = _tiny(tmp_path, encoder=r.encoder, tasks=(r.task,), seeds=(r.seed,), demos=50, episodes=10,
                    val_episodes=2, steps=20_000, eval_every=10_000, liv_steps=500, image_size=128, horizon=None,
                    mount_shift=c["mount_shift"], weights=committed_weights(c), expert="v1")
        assert planned_runs(cfg)[0].run_ids[r.task] == r.run_id, (r.encoder, r.task, r.seed)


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


# ------------------------------------------------------------------------- identity from named fields
def _with_new_field(cls: type) -> type:
    """A subclass of config dataclass ``cls`` with one more field (default given): a later version of it."""
    from dataclasses import field, make_dataclass

    return make_dataclass(f"{cls.__name__}Plus", [("added_later", int, field(default=7))], bases=(cls,),
                          frozen=cls.__dataclass_params__.frozen)


def test_identity_fields_take_the_named_fields_and_set_extras() -> None:
    from rclip_policy.baselines.bc import BCConfig
    from rclip_policy.common.hashing import identity_fields

    assert identity_fields(BCConfig(seed=3)) == {"hidden": [256, 256], "lr": 0.001, "batch_size": 32,
                                                  "steps": 20_000, "eval_every": 1000, "min_std": 0.001,
                                                  "log_every": 100}  # the seed never: the run id holds it
    plus = _with_new_field(BCConfig)
    assert identity_fields(plus()) == identity_fields(BCConfig())  # at its default: not hashed
    assert identity_fields(plus(added_later=8))["added_later"] == 8  # set: hashed, a new run id


@pytest.mark.parametrize("which", ["bc", "liv_head", "liv_loss", "run_config"])
def test_adding_a_config_field_with_a_default_keeps_every_run_id(which, tmp_path: Path, monkeypatch) -> None:
    """A field added (with a default) to BCConfig, LIVHeadConfig, its LIVLossConfig or the run config leaves the
    run ids of every row unchanged, so no stored record is orphaned."""
    from dataclasses import field

    from rclip_policy.baselines import bc, heads
    from rclip_policy.baselines.heads import LIVHeadConfig
    from rclip_policy.baselines.liv import LIVLossConfig

    configs = [KitchenRunConfig(encoder=e, tasks=("slide_cabinet", "turn_on_stove"), seeds=(0, 1), out=tmp_path)
               for e in ("random", "proprio", "expert")]
    configs.append(KitchenRunConfig(encoder="random", head="identity", tasks=("slide_cabinet",), multitask=True))
    before = [[u.run_ids for u in planned_runs(c)] for c in configs]
    if which == "bc":
        monkeypatch.setattr(bc, "BCConfig", _with_new_field(bc.BCConfig))
    elif which == "liv_head":
        monkeypatch.setattr(heads, "LIVHeadConfig", _with_new_field(LIVHeadConfig))
    elif which == "liv_loss":
        loss = _with_new_field(LIVLossConfig)
        head = _with_new_field(LIVHeadConfig)
        monkeypatch.setattr(heads, "LIVHeadConfig", lambda **kw: head(**kw, loss=loss()))
    else:
        plus = _with_new_field(KitchenRunConfig)
        configs = [plus(**{f: getattr(c, f) for f in c.__dataclass_fields__}) for c in configs]
    assert [[u.run_ids for u in planned_runs(c)] for c in configs] == before


def test_adding_an_mppi_field_with_a_default_keeps_planning_run_ids(monkeypatch) -> None:
    from rclip_policy.planning import config as plan_config
    from rclip_policy.planning.config import PlanConfig
    from rclip_policy.planning.identity import planned_ids
    from rclip_policy.planning.mppi import MPPIParams

    cfg = PlanConfig(reward="oracle", tasks=("slide_cabinet",), seeds=(0, 1))
    before = planned_ids(cfg)
    plus = _with_new_field(MPPIParams)
    monkeypatch.setattr(plan_config, "MPPIParams", plus)
    assert type(cfg.specs().mppi) is plus and planned_ids(cfg) == before


def test_every_committed_record_keeps_its_run_id() -> None:
    """Each committed record's run id is the hash of its stored settings, so the records of results/ are found
    again by the configs that made them."""
    from rclip_policy.eval.records import run_id
    from rclip_policy.common.hashing import config_hash

    results = Path(__file__).resolve().parents[1] / "results"
    bundles = sorted(results.rglob("records.jsonl"))
    assert len(bundles) >= 7
    n = 0
    for rec in load_records(bundles):
        settings = {k: v for k, v in rec.config.items() if k not in ("details", "seed")}
        if not str(settings.get("protocol", "")).startswith("plan-"):  # planning settings keep the task
            settings.pop("task", None)
        assert run_id(rec.encoder, rec.task, rec.seed, config_hash(settings)) == rec.run_id, rec.run_id
        n += 1
    assert n > 500


def test_committed_planning_records_keep_their_run_ids_from_their_configs() -> None:
    """A ``PlanConfig`` with each committed planning record's settings plans that record's run id again."""
    from rclip_policy.planning.config import PlanConfig
    from rclip_policy.planning.identity import planned_ids

    bundle = Path(__file__).resolve().parents[1] / "results" / "kitchen-planning" / "records.jsonl"
    recs = load_records([bundle])
    assert len(recs) == 50 and len({r.encoder for r in recs}) == 10
    for r in recs:
        c, m = r.config, r.config.get("mppi", {})
        kw = dict(reward=c["reward"], tasks=(r.task,), seeds=(r.seed,), episodes=c["episodes"],
                  episode_length=c["episode_length"], mount_shift=c["mount_shift"],
                  warm_start=c["warm_start"]["enabled"], warm_start_kind=c["warm_start"].get("kind", "approach"))
        if m:
            kw |= dict(samples=m["samples"], horizon=m["horizon"], iterations=m["iterations"],
                       temperature=m["temperature"], noise_std=m["noise_std"], smoothing=tuple(m["smoothing"]),
                       gamma=c["gamma"])
        if c["reward"] == "liv":
            kw |= dict(encoder=c["encoder"], head=c["head"], camera=c["camera"], image_size=c["image_size"],
                       device=c["device"], weights=committed_weights(c))
            if c["head"] == "liv":
                kw |= dict(demos=c["demos"], noise=c["noise"], liv_steps=c["liv"]["steps"])
        assert planned_ids(PlanConfig(**kw)) == {(r.task, r.seed): r.run_id}, r.run_id


def test_the_expert_version_enters_the_run_id_only_where_it_changes_the_task(tmp_path: Path) -> None:
    """v1 (every committed record) keeps its run ids; v2, the default, changes the microwave and stove scripts, so
    those get new ids (BC rows, the proprio floor and the ceiling alike), while the left door, the slide cabinet and
    the light switch, whose demos v2 leaves bit-identical, keep theirs; a multi-task policy trained on a changed
    task gets a new one. An unknown version lists the valid ones."""
    from rclip_policy.common.errors import UnknownNameError
    from rclip_policy.experts import DEFAULT_EXPERT
    from rclip_policy.pipeline import check_config, run_config, validate_config

    assert DEFAULT_EXPERT == "v2"
    tasks = ("open_microwave", "open_left_door", "slide_cabinet", "switch_on_light", "turn_on_stove")
    for encoder in ("proprio", "expert", "random"):
        v1, v2 = _tiny(tmp_path, encoder=encoder, expert="v1", tasks=tasks), _tiny(tmp_path, encoder=encoder,
                                                                                  tasks=tasks)
        assert "expert" not in run_config(v1.specs(), check_config(v1)[0], ["open_microwave"], False)
        assert run_config(v2.specs(), check_config(v2)[0], ["open_microwave"], False)["expert"] == "v2"
        old, new = ({t: i for u in planned_runs(c) for t, i in u.run_ids.items()} for c in (v1, v2))
        assert [t for t in tasks if old[t] != new[t]] == ["open_microwave", "turn_on_stove"]
    def ids(expert: str, *group: str) -> dict[str, str]:
        return planned_runs(_tiny(tmp_path, expert=expert, tasks=group, multitask=True))[0].run_ids

    assert ids("v1", "slide_cabinet", "turn_on_stove") != ids("v2", "slide_cabinet", "turn_on_stove")
    assert ids("v1", "slide_cabinet", "switch_on_light") == ids("v2", "slide_cabinet", "switch_on_light")
    assert planned_runs(KitchenRunConfig(encoder="expert"))[0].run_ids == {  # pinned: v2's default ids
        "open_microwave": "expert__open_microwave__s0__00fd709364"}
    assert planned_runs(KitchenRunConfig(encoder="proprio"))[0].run_ids == {
        "open_microwave": "proprio__open_microwave__s0__d4c8f37138"}
    with pytest.raises(UnknownNameError, match="valid versions: v1, v2"):
        validate_config(_tiny(tmp_path, expert="v0"))


def test_a_ceiling_record_without_an_expert_version_is_re_evaluated_with_the_original(tmp_path: Path) -> None:
    """``rclip-bench evaluate`` re-runs a ceiling record from its settings: a committed one (no ``expert`` key)
    with v1, a v2 one with v2, so a re-test reproduces the record it re-tests."""
    from rclip_policy.eval.records import RunRecord
    from rclip_policy.pipeline.evaluate import _Runner

    runner = _Runner(tmp_path, None, None, None, False)
    old = RunRecord("expert", "open_microwave", 0, {"mount_shift": 0.1}, "c", {}, [True])
    new = RunRecord("expert", "open_microwave", 0, {"mount_shift": 0.1, "expert": "v2"}, "c", {}, [True])
    assert runner.expert_config(old).expert == "v1" and runner.expert_config(new).expert == "v2"
