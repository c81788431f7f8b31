"""``rclip-bench encoders build``: the shipped checkpoints are up to date for the default config (build tags),
stored dataset keys, bad options, the smoke build end to end (heavy), ``--exclude``, and the provenance's
dirty flag.

``test_smoke_build_end_to_end`` (slow, heavy) renders the smoke data into a tmp dir and runs every stage for a
few steps (66-142 s measured on 2 shared cores).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from rclip_policy.encoders import build_encoder, load_encoder
from rclip_policy.encoders import weights as weights_mod
from rclip_policy.pretrain.cache import content_key
from rclip_policy.pretrain.data import pretraining_data_folders, recipe_key
from rclip_policy.pretrain.clips import ACTIONS, ClipRecipe
from rclip_policy.pretrain.datasets import ClipSet
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.scenes import SceneRecipe
from rclip_policy.pretrain.stage1_clip import ClipStageConfig

K = len(OBJECTS)


def _shipped_json(name: str) -> dict:
    return json.loads((weights_mod.WEIGHTS_DIR / f"{name}.json").read_text())


def test_default_build_finds_the_shipped_checkpoints_up_to_date():
    """The build's staleness inputs for the default config (data folders, base checkpoints, every stage setting
    including defaults) are those the shipped checkpoints were built from: ``rclip-bench encoders build`` on the
    shipped weights trains nothing (checked without rendering: the folder names are computed, not made). The
    recipe is the one the last-built shipped file names (v4 rebuilt only the adapters, whose stages 1-2 are v3's
    settings: clip-mini's JSON says v3; v2's JSONs predate the field: "v2")."""
    from dataclasses import replace

    from rclip_policy.pretrain.config import SHIPPED_NAMES, BuildConfig
    from rclip_policy.pretrain.data import pretraining_data_folders
    from rclip_policy.pretrain.presets import RECIPES
    from rclip_policy.pretrain.tags import cfg_tag, stage_tag, tag_json, up_to_date

    recipe = _shipped_json("robotic-mini")["provenance"].get("recipe", "v2")
    assert recipe == BuildConfig.recipe  # the default recipe is the shipped build's
    cfg = BuildConfig(recipe=recipe).resolved()
    assert cfg.out.resolve() == weights_mod.WEIGHTS_DIR.resolve()
    data = pretraining_data_folders(cfg.data_root, "full", camera_jitter=cfg.camera_jitter)
    for name, shipped in SHIPPED_NAMES.items():
        tag = stage_tag(name, cfg, data)
        assert tag_json(tag) == tag_json(_shipped_json(shipped)["provenance"]["build_tag"]), name
        assert up_to_date(cfg.out / shipped, tag), name
    # a changed setting, seed or input is a different tag
    tag = _shipped_json("clip-mini")["provenance"]["build_tag"]["cfg"]
    full = RECIPES[recipe]["clip"]
    assert tag_json(cfg_tag(full)) == tag_json(tag)
    assert tag_json(cfg_tag(replace(full, object_weights=(1.0,) * K))) != tag_json(tag)
    assert tag_json(cfg_tag(ClipStageConfig())) != tag_json(tag)  # the shipped build uses the crops
    for other in (BuildConfig(seed=1, recipe=recipe), BuildConfig(camera_jitter=0.5, recipe=recipe),
                  BuildConfig(substitution="add", recipe=recipe)):
        other = other.resolved()
        data = pretraining_data_folders(other.data_root, "full", camera_jitter=other.camera_jitter)
        assert not up_to_date(other.out / "robotic-mini", stage_tag("robotic", other, data))


def test_content_key_keeps_the_values_of_stored_datasets():
    # computed by the code that rendered the shipped build's data (commit eea60b1)
    assert content_key({"a": 1, "b": [1, 2]}) == "8c33385614de"
    recipe = {**asdict(SceneRecipe(image_size=64)), "n": 12, "seed": 1}
    assert content_key(recipe) == content_key(dict(reversed(list(recipe.items()))))  # key order does not matter


def test_the_default_scene_keeps_the_shipped_builds_data_folders_and_another_gets_its_own():
    from rclip_policy.encoders.weights import WEIGHTS_DIR

    recorded = json.loads((WEIGHTS_DIR / "clip-mini.json").read_text())["provenance"]["data"]
    folders = pretraining_data_folders("root", "full")
    assert {k: Path(v).name for k, v in vars(folders).items()} == {k: recorded[k]["folder"] for k in vars(folders)}
    light = pretraining_data_folders("root", "full", scene="light-arm")
    assert not {Path(v).name for v in vars(light).values()} & {Path(v).name for v in vars(folders).values()}
    key = recipe_key(ClipRecipe(scene=SceneRecipe(scene_version="light-arm")), {"n": 6})
    assert key["scene"]["scene_version"] == "light-arm" and "scene_version" not in recipe_key(ClipRecipe(), {})["scene"]


def test_build_config_names_bad_options():
    from rclip_policy.pretrain.config import BuildConfig

    with pytest.raises(ValueError, match="unknown stage 'robot'; valid stages: clip, alpha, robotic, all"):
        BuildConfig(stage="robot").resolved()
    with pytest.raises(ValueError, match="unknown substitution 'swap'; valid: replace, add"):
        BuildConfig(substitution="swap").validate()
    with pytest.raises(Exception, match="valid scenes: v1, light-arm"):
        BuildConfig(scene="heavy-arm").validate()
    resolved = BuildConfig(smoke=True, seed=4, substitution="add", work=Path("w")).resolved()
    assert resolved.out == Path("w/smoke/smoke-weights") and resolved.results == Path("w/smoke")
    assert {c.seed for c in resolved.stage_configs.values()} == {4}
    assert resolved.stage_configs["robotic"].substitution == "add"
    from typer.testing import CliRunner

    from rclip_policy.cli import app

    for args, message in ((["--stage", "robot"], "unknown stage 'robot'"), (["--exclude", "nope"], "unknown task 'nope'"),
                          (["--substitution", "swap"], "unknown substitution 'swap'"),
                          (["--scene", "heavy-arm"], "valid scenes: v1, light-arm")):
        res = CliRunner().invoke(app, ["encoders", "build", *args], env={"COLUMNS": "200"})
        assert res.exit_code == 2 and message in res.output, res.output


# ------------------------------------------------------------------------------------------------ smoke build
@pytest.mark.heavy
@pytest.mark.timeout(900)  # longer than the suite's 300 s
@pytest.mark.slow  # 66-142 s on 2 shared cores (rendering the smoke data, 4 trainings, the gates, 2 reruns)
def test_smoke_build_end_to_end(tmp_path):
    from typer.testing import CliRunner

    from rclip_policy.cli import app
    from rclip_policy.pretrain.build import BuildConfig, build_encoders

    cfg = BuildConfig(smoke=True, out=tmp_path / "weights", work=tmp_path / "work", data_root=tmp_path / "data",
                      threads=None)
    result = build_encoders(cfg, progress=False)
    paths = {k: Path(v) for k, v in result["paths"].items()}
    assert set(paths) == {"clip", "alpha", "robotic", "robotic-notriplet"}
    assert sum(result["sizes"].values()) < 40e6
    for name, path in paths.items():
        config = json.loads(path.with_suffix(".json").read_text())
        prov = config["provenance"]
        assert {"data", "seed", "commit", "stage_config", "train_seconds", "build_seconds"} <= set(prov)
        enc = build_encoder(name, weights=f"file:{path}")
        assert enc.kind == ("robotic" if name.startswith("robotic") else name) and not enc.training
        assert enc.encode_image(np.zeros((2, 64, 64, 3), np.uint8)).shape == (2, 256)
    assert "metrics" in json.loads(paths["clip"].with_suffix(".json").read_text())["provenance"]
    g = result["gates"]
    assert set(g["clip_zero_shot"]["per_object"]) == {o.name for o in OBJECTS}
    assert 0 <= g["alpha_naming"]["masked"] <= 1
    assert {"robotic", "robotic-notriplet", "clip (last)", "alpha (last-first)"} <= set(g["robotic"])
    assert Path(g["similarity_plot"]).is_file()
    # the stages' outputs chain: alpha on clip-mini, robotic on alpha-mini (stored as differences)
    assert json.loads(paths["robotic"].with_suffix(".json").read_text())["base"]["file"] == "alpha-mini.safetensors"
    # a finished build reruns without training, and without rewriting the checkpoints' JSON (through the CLI)
    jsons = {name: path.with_suffix(".json").read_bytes() for name, path in paths.items()}
    args = ["encoders", "build", "--smoke", "--out", str(tmp_path / "weights"), "--work", str(tmp_path / "work"),
            "--data-root", str(tmp_path / "data"), "--no-gates", "--no-progress"]
    again = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert again.exit_code == 0, again.output
    assert {name: path.with_suffix(".json").read_bytes() for name, path in paths.items()} == jsons
    assert load_encoder(paths["robotic"]).kind == "robotic"
    # another seed is another build: its training states (from seed 0) are refused, naming what changed
    other = CliRunner().invoke(app, [*args, "--seed", "1"], env={"COLUMNS": "200"})
    assert other.exit_code == 1 and "cfg.seed: 0 -> 1" in " ".join(other.output.split()), other.output
    # the build rendered in 2 worker processes; one process finds the same content keys (nothing re-rendered)
    from rclip_policy.pretrain.data import render_pretraining_data

    before = sorted(p.name for p in (tmp_path / "data").iterdir())
    data = render_pretraining_data(tmp_path / "data", "smoke", progress=False, workers=1)
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == before
    assert data.scenes.name in before and data.heldout_clips.name in before
    # the build's camera jitter (default 0, the fixed benchmark camera) reaches the training scenes and clips;
    # the canonical held-out scenes keep the key of the default recipe whatever the jitter
    recipe = {k: json.loads((Path(f) / "manifest.json").read_text())["recipe"] for k, f in vars(data).items()}
    assert recipe["scenes"]["camera_jitter"] == 0.0 == cfg.camera_jitter
    assert recipe["clips"]["scene"]["camera_jitter"] == 0.0 == recipe["heldout_clips"]["scene"]["camera_jitter"]
    jittered = content_key(recipe_key(SceneRecipe(image_size=64), {"n": 12, "seed": 1}))
    assert not data.scenes.name.endswith(jittered)
    canonical = SceneRecipe(image_size=64, canonical=True)
    assert data.heldout_scenes.name.endswith(content_key(recipe_key(canonical, {"n": 8, "seed": 2})))


def test_clipset_of_tasks_and_select():
    """``ClipSet.load(exclude=...)`` drops a task's clips through these two."""
    actions = np.arange(len(ACTIONS))
    clips = ClipSet(np.zeros((len(actions), 2, 4, 4, 3), np.uint8), np.zeros((len(actions), 2, 4, 4), np.uint8),
                    actions, actions * 10)
    slug = ACTIONS[0].task.slug
    mine = clips.of_tasks([slug])
    assert mine.tolist() == [a.task.slug == slug for a in ACTIONS] and mine.any() and not mine.all()
    rest = clips.select(~mine)
    assert len(rest) == int((~mine).sum()) and rest.seed.tolist() == (actions[~mine] * 10).tolist()


def test_provenance_dirty_flag_ignores_the_weights_folder(tmp_path):
    """A build writes the shipped weights itself; only other tracked changes mark its provenance dirty."""
    import subprocess

    from rclip_policy.common.provenance import git_commit, git_state

    git = lambda *a: subprocess.run(["git", *a], cwd=tmp_path, check=True, capture_output=True)  # noqa: E731
    (tmp_path / "weights").mkdir()
    (tmp_path / "weights" / "w.json").write_text("{}")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    clean = git_state(tmp_path, exclude=[tmp_path / "weights"])
    assert len(clean["commit"]) == 40 and clean["dirty"] is False and git_commit(tmp_path) == clean["commit"]
    (tmp_path / "weights" / "w.json").write_text('{"new": 1}')
    assert git_state(tmp_path, exclude=[tmp_path / "weights"])["dirty"] is False
    assert git_commit(tmp_path) == clean["commit"] + "-dirty"  # without the exclusion it counts
    (tmp_path / "code.py").write_text("x = 2\n")
    assert git_state(tmp_path, exclude=[tmp_path / "weights"])["dirty"] is True
    assert git_state(tmp_path / "weights" / "nowhere") == {"commit": None, "dirty": None}
    assert git_commit(tmp_path.parent / "not-a-repo-here") == "unknown"


def test_exclude_build_trains_only_stage_3_on_the_shipped_stages(tmp_path):
    """--exclude changes stage 3 only: with the default --stage all it copies the shipped clip-mini / alpha-mini
    into its own output folder instead of retraining them (~40 min)."""
    from rclip_policy.pretrain.build import _stages_to_run
    from rclip_policy.pretrain.config import SHIPPED_NAMES, BuildConfig

    cfg = BuildConfig(exclude=("open_microwave",), work=tmp_path / "work").resolved()
    assert cfg.out == tmp_path / "work" / "exclude-open_microwave" / "weights"
    cfg.out.mkdir(parents=True)
    assert _stages_to_run(cfg) == {"robotic"}
    for stage in ("clip", "alpha"):
        assert (cfg.out / f"{SHIPPED_NAMES[stage]}.safetensors").is_file()


def test_a_stage_records_the_commit_the_build_started_from(monkeypatch):
    from rclip_policy.pretrain import provenance as P
    from rclip_policy.pretrain.config import BuildConfig
    from rclip_policy.pretrain.stage1_clip import ClipStageConfig

    now = {"commit": "a" * 40, "dirty": False}
    monkeypatch.setattr(P, "_CODE_AT_START", None)
    monkeypatch.setattr(P, "code_version", lambda *a, **k: dict(now))
    assert P.code_at_start()["commit"] == "a" * 40  # the build's start
    args = (BuildConfig(), "clip", ClipStageConfig(), {}, {}, {}, 1.0, None)
    assert "code_at_save" not in P.stage_provenance(*args)  # nothing moved
    now["commit"] = "b" * 40  # a commit lands in the checkout while the stage trains
    prov = P.stage_provenance(*args)
    assert prov["commit"] == "a" * 40 and prov["code_at_save"] == {"commit": "b" * 40, "dirty": False}
