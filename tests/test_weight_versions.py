"""Versioned shipped names (``shipped:clip-mini@v2``, ``encoders.versions``): which files they resolve to, that
they name one build for good (a rebuilt top-level file is not taken for it), and the refusals."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from rclip_policy.common.errors import MissingWeightsError, UnknownNameError
from rclip_policy.common.hashing import file_sha256
from rclip_policy.encoders.versions import BUILDS, _restore_from_git, versioned_path
from rclip_policy.encoders.weights import WEIGHTS_DIR, parse_weights, shipped_path, weights_fingerprint

V2 = BUILDS["v2"]
V3 = BUILDS["v3"]
V4 = BUILDS["v4"]
SMALL = "robotic-mini"  # stored on alpha-mini, which is stored on clip-mini


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RCLIP_WEIGHTS_CACHE", str(tmp_path / "cache"))


def _v2_files(dest: Path) -> Path:
    """``dest`` with build v2's files, restored from git history (the weights folder holds v4 now)."""
    probe = subprocess.run(["git", "-C", str(WEIGHTS_DIR), "cat-file", "-e", f"{V2.commit}^{{commit}}"],
                           capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"not a git checkout with commit {V2.commit}")
    assert _restore_from_git(SMALL, V2, WEIGHTS_DIR, dest)
    return dest


def _copy_chain(src: Path, dest: Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    for stem in ("clip-mini", "alpha-mini", SMALL):
        for ext in (".safetensors", ".json"):
            shutil.copyfile(src / f"{stem}{ext}", dest / f"{stem}{ext}")


def test_v4_is_the_build_in_the_weights_folder_now() -> None:
    for name, sha in V4.sha256.items():
        assert json.loads((WEIGHTS_DIR / f"{name}.json").read_text())["sha256"] == sha
        assert shipped_path(f"{name}@v4") == shipped_path(name)
        assert weights_fingerprint(f"shipped:{name}@v4") == weights_fingerprint(f"shipped:{name}")
    assert [str(p) for p in parse_weights("clip-mini@v2")] == ["shipped:clip-mini@v2"]  # bare shorthand


def test_v3_shares_v4s_image_towers_and_its_adapters_come_from_git_history() -> None:
    for name in ("clip-mini", "alpha-mini"):  # v4 kept v3's stages 1-2: the same files serve both names
        assert V3.sha256[name] == V4.sha256[name] and shipped_path(f"{name}@v3") == shipped_path(name)
    probe = subprocess.run(["git", "-C", str(WEIGHTS_DIR), "cat-file", "-e", f"{V3.commit}^{{commit}}"],
                           capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"not a git checkout with commit {V3.commit}")
    for name in ("robotic-mini", "robotic-mini-notriplet"):
        path = shipped_path(f"{name}@v3")
        assert path != shipped_path(name) and file_sha256(path) == V3.sha256[name]
        assert weights_fingerprint(f"shipped:{name}@v3") != weights_fingerprint(f"shipped:{name}")


def test_v5_is_kept_beside_the_default_and_loads_its_resnet_towers() -> None:
    from rclip_policy.encoders import build_encoder  # noqa: PLC0415

    v5 = BUILDS["v5"]
    for name, sha in v5.sha256.items():
        path = shipped_path(f"{name}@v5")
        assert path == WEIGHTS_DIR / "v5" / f"{name}.safetensors" and file_sha256(path) == sha
        assert weights_fingerprint(f"shipped:{name}@v5") != weights_fingerprint(f"shipped:{name}")
    alpha = build_encoder("alpha", weights="shipped:alpha-mini@v5")
    assert type(alpha.model.visual).__name__ == "AlphaModifiedResNet" and alpha.backbone == "RCLIP-Mini-RN"


def test_a_build_kept_in_a_subfolder_is_restored_from_that_folder_in_git(tmp_path) -> None:
    v5 = BUILDS["v5"]
    probe = subprocess.run(["git", "-C", str(WEIGHTS_DIR), "cat-file", "-e", f"{v5.commit}^{{commit}}"],
                           capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"not a git checkout with commit {v5.commit}")
    assert _restore_from_git(SMALL, v5, WEIGHTS_DIR, tmp_path / "v5")
    for stem in ("clip-mini", "alpha-mini", SMALL):
        assert file_sha256(tmp_path / "v5" / f"{stem}.safetensors") == v5.sha256[stem]


def test_v2_is_no_longer_taken_from_the_weights_folder(tmp_path) -> None:
    """The top-level files are v3's now: asking for v2 restores v2's files from git history (or says where)."""
    probe = subprocess.run(["git", "-C", str(WEIGHTS_DIR), "cat-file", "-e", f"{V2.commit}^{{commit}}"],
                           capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"not a git checkout with commit {V2.commit}")
    path = shipped_path("clip-mini@v2")
    assert path != shipped_path("clip-mini") and file_sha256(path) == V2.sha256["clip-mini"]
    assert weights_fingerprint("shipped:clip-mini@v2") != weights_fingerprint("shipped:clip-mini")


def test_a_kept_old_build_folder_is_found_and_a_rebuilt_top_level_file_is_not_taken(tmp_path) -> None:
    weights, v2 = tmp_path / "weights", _v2_files(tmp_path / "v2-files")
    _copy_chain(v2, weights / "v2")
    _copy_chain(v2, weights)
    meta = json.loads((weights / "alpha-mini.json").read_text())
    meta["sha256"] = "0" * 64  # the top-level alpha-mini is now another build
    (weights / "alpha-mini.json").write_text(json.dumps(meta))
    assert versioned_path(SMALL, "v2", weights) == weights / "v2" / f"{SMALL}.safetensors"
    shutil.rmtree(weights / "v2")
    assert versioned_path("clip-mini", "v2", weights) == weights / "clip-mini.safetensors"  # still v2's file
    with pytest.raises(MissingWeightsError, match=f"commit {V2.commit}"):  # no git history around tmp_path
        versioned_path(SMALL, "v2", weights)


def test_refusals_name_the_valid_versions_and_names() -> None:
    with pytest.raises(UnknownNameError, match="valid versions: v1, v2, v3, v4, v5"):
        shipped_path("clip-mini@v9")
    with pytest.raises(UnknownNameError, match="valid: clip-mini"):
        shipped_path("clop-mini@v2")


def test_an_old_build_is_restored_from_git_history(tmp_path) -> None:
    probe = subprocess.run(["git", "-C", str(WEIGHTS_DIR), "cat-file", "-e", f"{V2.commit}^{{commit}}"],
                           capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"not a git checkout with commit {V2.commit}")
    dest = tmp_path / "restored"
    assert _restore_from_git(SMALL, V2, WEIGHTS_DIR, dest)
    for stem in ("clip-mini", "alpha-mini", SMALL):  # the whole base chain, each file checked
        assert file_sha256(dest / f"{stem}.safetensors") == V2.sha256[stem]
    assert not (dest / "robotic-mini-notriplet.safetensors").exists()


@pytest.mark.parametrize("folder, version", [("kitchen-per-task", "v1"), ("kitchen-per-task-mount10-jitter0", "v2")])
def test_versioned_names_give_the_weights_fingerprints_of_the_committed_tables(folder, version) -> None:
    """The records of a committed table hold the fingerprint of the weights they were made with: the versioned
    name of their build gives it (v1 and v2 from git history)."""
    probe = subprocess.run(["git", "-C", str(WEIGHTS_DIR), "cat-file", "-e", f"{BUILDS[version].commit}^{{commit}}"],
                           capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"not a git checkout with commit {BUILDS[version].commit}")
    from rclip_policy.pretrain.config import SHIPPED_NAMES  # noqa: PLC0415

    root = Path(__file__).resolve().parent.parent / "results" / folder
    seen = {}
    for line in (root / "records.jsonl").read_text().splitlines():
        cfg = json.loads(line)["config"]
        if cfg["encoder"] in SHIPPED_NAMES and cfg.get("weights_fingerprint"):
            seen[cfg["encoder"]] = cfg["weights_fingerprint"]
    assert set(seen) == set(SHIPPED_NAMES)
    for encoder, fingerprint in seen.items():
        assert weights_fingerprint(f"shipped:{SHIPPED_NAMES[encoder]}@{version}") == fingerprint, encoder


def test_a_versioned_name_gets_the_run_identity_of_its_build_as_the_default() -> None:
    from rclip_policy.encoders.versions import unversioned  # noqa: PLC0415
    from rclip_policy.pipeline import KitchenRunConfig  # noqa: PLC0415
    from rclip_policy.pipeline.encoder_source import encoder_identity  # noqa: PLC0415

    assert unversioned("shipped:clip-mini@v2") == unversioned("clip-mini@v2") == "shipped:clip-mini"
    assert unversioned("file:x@v2.pt") == "file:x@v2.pt" and unversioned(None) is None
    for name, weights in (("clip", "shipped:clip-mini@v3"), ("robotic", "robotic-mini@v4")):
        assert encoder_identity(KitchenRunConfig(encoder=name, weights=weights).encoder_choice()) == \
            encoder_identity(KitchenRunConfig(encoder=name).encoder_choice())  # the default's files: the same run id


@pytest.mark.parametrize("folder, version", [("kitchen-per-task-mount10-jitter0", "v2")])
def test_a_versioned_name_finds_the_committed_records_of_its_build(tmp_path, folder, version) -> None:
    """A config naming a build by version plans the run ids of that build's committed table (so `kitchen` reruns
    resume from them instead of redoing them), once the default weights are another build. (Not v1: a v1 record
    of results/kitchen-per-task, alpha open_left_door seed 0, is not planned again even with the v1 weights'
    fingerprint, so its run id also hashes settings that changed since; its weights fingerprint is, above.)"""
    probe = subprocess.run(["git", "-C", str(WEIGHTS_DIR), "cat-file", "-e", f"{BUILDS[version].commit}^{{commit}}"],
                           capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"not a git checkout with commit {BUILDS[version].commit}")
    from fakes import tiny_run_config  # noqa: PLC0415
    from rclip_policy.eval.records import load_records  # noqa: PLC0415
    from rclip_policy.pipeline import planned_runs  # noqa: PLC0415
    from rclip_policy.pretrain.config import SHIPPED_NAMES  # noqa: PLC0415

    bundle = Path(__file__).resolve().parents[1] / "results" / folder / "records.jsonl"
    recs = [r for r in load_records([bundle]) if r.encoder in SHIPPED_NAMES]
    assert {r.encoder for r in recs} == set(SHIPPED_NAMES)
    for r in recs[::5]:
        cfg = tiny_run_config(tmp_path, encoder=r.encoder, tasks=(r.task,), seeds=(r.seed,), demos=50, episodes=10,
                              val_episodes=2, steps=20_000, eval_every=10_000, liv_steps=500, image_size=128,
                              horizon=None, mount_shift=r.config["mount_shift"],
                              weights=f"shipped:{SHIPPED_NAMES[r.encoder]}@{version}", expert="v1")
        assert planned_runs(cfg)[0].run_ids[r.task] == r.run_id, (r.encoder, r.task, r.seed)
