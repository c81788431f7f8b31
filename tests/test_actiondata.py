"""Robotic-CLIP at scale, single process: the dataset readers on synthetic data in each published layout, frame
sampling, the query report, GroundingDINO + SAM masking with tiny random models, tar shards (resumable, bad data
skipped with reasons), stage-3 training from the shards, and the result loading as ``--encoder robotic``.
The two-process torchrun chain is tests/test_actiondata_torchrun.py (heavy)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("transformers")
pytest.importorskip("av")
pytest.importorskip("webdataset")

from rclip_policy.actiondata.masking import MaskerConfig  # noqa: E402
from rclip_policy.actiondata.preprocess import PreprocessConfig, ShardMismatchError, preprocess  # noqa: E402
from rclip_policy.actiondata.queries import query_report  # noqa: E402
from rclip_policy.actiondata.readers import fill_template, read_dataset  # noqa: E402
from rclip_policy.actiondata.records import FrameReadError, read_frames, sample_pair, stored_frame_indices  # noqa: E402
from rclip_policy.actiondata.shards import PairDataset, load_index  # noqa: E402
from rclip_policy.actiondata.synthetic import make_synthetic  # noqa: E402
from rclip_policy.actiondata.tiny import save_tiny_models, tiny_grounded_sam  # noqa: E402

WORDS = ["red", "block", "cup", "bowl"]
PRE = PreprocessConfig(frames_per_video=4, frame_size=32, videos_per_shard=3, models="tiny")


def _records(layout: str, root: Path):
    path = make_synthetic(layout, root / layout, n_videos=4, n_frames=6)
    opts = {"instructions": root / layout / "instructions.json"} if layout == "roboset" else {}
    return read_dataset(layout, path, **opts)


def _centre_x(frame: np.ndarray) -> float:
    ys, xs = np.nonzero(np.abs(frame.astype(int) - 128).sum(-1) > 60)  # the coloured square on the grey table
    return float(xs.mean())


@pytest.mark.parametrize("layout", ["ssv2", "bridge", "roboset", "jsonl"])
def test_readers_follow_the_published_layouts_and_read_frames_in_time_order(tmp_path, layout):
    records = _records(layout, tmp_path)
    good = [r for r in records if r.instruction == "push the red block to the left"]
    assert good, [r.instruction for r in records]
    frames, idx = read_frames(good[0], 4)
    assert frames.shape == (4, 48, 64, 3) and frames.dtype == np.uint8 and idx == [0, 2, 3, 5]
    xs = [_centre_x(f) for f in frames]
    assert xs == sorted(xs, reverse=True)  # pushed to the left: the block's x falls frame by frame
    bad = 0
    for r in records:
        try:
            read_frames(r, 4)
        except FrameReadError:
            bad += 1
    assert bad == 1  # the generator's one unreadable video / frame / file


def test_ssv2_labels_and_jsonl_fields():
    assert fill_template("Putting [something] into [something]", ["pen", "cup"]) == "Putting pen into cup"
    assert stored_frame_indices(10, 4) == [0, 3, 6, 9] and stored_frame_indices(3, 8) == [0, 1, 2]
    assert stored_frame_indices(1, 4) == [0] and stored_frame_indices(0, 4) == []
    pairs = [sample_pair(5, np.random.default_rng([0, 0, i])) for i in range(50)]
    assert all(0 <= a < b < 5 for a, b in pairs) and len(set(pairs)) > 5
    assert pairs == [sample_pair(5, np.random.default_rng([0, 0, i])) for i in range(50)]  # seeded
    with pytest.raises(ValueError, match="at least 2"):
        sample_pair(1, np.random.default_rng(0))


def test_query_report_counts_action_words_and_objects(tmp_path):
    report = query_report(_records("ssv2", tmp_path), tagger="rules")["ssv2"]
    # 4 good + an unreadable one (its label is fine) + "Pretending to do something" (no verb, no placeholder)
    assert (report["videos"], report["with_action"], report["with_object"], report["usable"]) == (6, 5, 5, 5)
    bridge = query_report(_records("bridge", tmp_path), tagger="rules")["bridge"]
    assert (bridge["videos"], bridge["with_action"], bridge["usable"]) == (6, 6, 5)  # "open it": no object


@pytest.fixture(scope="module")
def masker():
    return tiny_grounded_sam(WORDS)


@pytest.fixture(scope="module")
def shard_dir(tmp_path_factory, masker):
    root = tmp_path_factory.mktemp("chain")
    records = _records("bridge", root)
    out = root / "shards"
    summary = preprocess(records, masker, PRE, out, progress=False)
    return out, records, summary


def test_masks_go_to_shards_and_bad_data_is_skipped_with_its_reason(shard_dir):
    out, records, summary = shard_dir
    assert summary["complete"] and summary["shards_done"] == 2 and summary["records"] == 6
    assert summary["samples"] == 4 and summary["skipped"] == 2
    assert summary["skipped_by_reason"] == {"unreadable": 1, "no object": 1}
    skipped = [s for k in (0, 1) for s in json.loads((out / f"shard-0000{k}.json").read_text())["skipped"]]
    assert {s["reason"].split(":")[0] for s in skipped} == {"unreadable", "no object"}
    index = load_index([out])
    assert len(index) == 4 and all(e.n_frames >= 2 for e in index)
    item = PairDataset(index, seed=3)[(1, 0)]
    t1, t2 = item["t"]
    assert t1 < t2 and item["rgb_t1"].shape == (32, 32, 3) and item["mask_t1"].shape == (32, 32)
    assert item["mask_t1"].dtype == bool and item["mask_t1"].any()
    import webdataset as wds

    first = next(iter(wds.WebDataset(str(out / "shard-00000.tar"), shardshuffle=False)))
    meta = json.loads(first["json"])
    assert meta["query"]["action"] == ["push"] and meta["query"]["objects"] == ["red block"]


def test_preprocessing_resumes_and_refuses_other_settings(shard_dir, masker):
    out, records, _ = shard_dir
    stamp = (out / "shard-00000.tar").stat().st_mtime_ns
    again = preprocess(records, masker, PRE, out, progress=False)
    assert again["samples"] == 4 and (out / "shard-00000.tar").stat().st_mtime_ns == stamp  # nothing redone
    with pytest.raises(ShardMismatchError, match="frame_size"):
        preprocess(records, masker, PreprocessConfig(frames_per_video=4, frame_size=48, videos_per_shard=3,
                                                     models="tiny"), out, progress=False)


def test_empty_masks_are_skipped_and_local_checkpoints_load(tmp_path, masker):
    records = [r for r in _records("jsonl", tmp_path) if r.key in ("0", "1")]
    blind = tiny_grounded_sam(WORDS, MaskerConfig(box_threshold=1.01, text_threshold=0.0))  # no box passes
    summary = preprocess(records, blind, PRE, tmp_path / "blind", progress=False)
    assert summary["samples"] == 0 and summary["skipped_by_reason"] == {"empty mask": 2}
    gd, sam = save_tiny_models(tmp_path / "models", WORDS)
    from rclip_policy.actiondata.masking import GroundedSam

    loaded = GroundedSam.from_pretrained(gd, sam, masker.cfg)
    frames, _ = read_frames(records[0], 3)
    assert np.array_equal(loaded.masks(frames, ["red block"]), masker.masks(frames, ["red block"]))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        GroundedSam.from_pretrained(tmp_path / "absent", sam)


def test_training_from_shards_resumes_and_loads_as_robotic_in_every_command(shard_dir, tmp_path):
    from rclip_policy.encoders import build_encoder
    from rclip_policy.pretrain.loop import TrainingStateError
    from rclip_policy.pretrain.robotic_scale import ScaleTrainConfig, train_from_shards

    out, _, _ = shard_dir
    cfg = ScaleTrainConfig(alpha="random:RCLIP-Tiny", steps=2, micro_batch=2, accum=2, lr=1e-3, warmup=1,
                           workers=0, log_every=1, ckpt_every=0)
    ck = tmp_path / "ck" / "robotic"
    r = train_from_shards([out], ck, cfg, device="cpu", progress=False)
    assert r["steps"] == 2 and r["world"] == 1 and len(r["history"]) == 2
    r2 = train_from_shards([out], ck, ScaleTrainConfig(**{**cfg.__dict__, "steps": 3}), device="cpu", progress=False)
    assert r2["resumed_from"] == 2 and r2["steps"] == 3
    log = [json.loads(x) for x in (tmp_path / "ck" / "robotic.log.jsonl").read_text().splitlines()]
    assert [row["step"] for row in log] == [1, 2, 3] and all(np.isfinite(row["loss"]) for row in log)
    with pytest.raises(TrainingStateError, match="lr"):
        train_from_shards([out], ck, ScaleTrainConfig(**{**cfg.__dict__, "steps": 4, "lr": 1e-2}), device="cpu",
                          progress=False)

    weights = f"file:{r2['checkpoint']}"
    enc = build_encoder("robotic", weights=weights)
    trained = torch.load(tmp_path / "ck" / "robotic.train.pt", weights_only=True)["adapter"]
    assert all(torch.equal(enc.adapter.state_dict()[k], v) for k, v in trained.items())
    # every command builds its encoder through these two paths (kitchen / evaluate / shifts / sweep; plan)
    from fakes import tiny_run_config
    from rclip_policy.pipeline.encoder_source import build_run_encoder
    from rclip_policy.planning.config import PlanConfig
    from rclip_policy.planning.identity import resolve_plan
    from rclip_policy.planning.run import _build_encoder

    kitchen = tiny_run_config(tmp_path, encoder="robotic", weights=weights).encoder_choice()
    assert build_run_encoder(kitchen).kind == "robotic"
    plan = PlanConfig(encoder="robotic", weights=weights, tasks=("switch_on_light",))
    assert _build_encoder(resolve_plan(plan).source).kind == "robotic"


def test_cli_synth_queries_and_clean_errors(tmp_path):
    from typer.testing import CliRunner

    from rclip_policy.cli import app

    runner = CliRunner()
    flat = lambda r: " ".join(r.output.split())  # noqa: E731 - rich wraps long lines
    res = runner.invoke(app, ["actiondata", "synth", "bridge", str(tmp_path / "b"), "--videos", "2"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["actiondata", "queries", "--dataset", "bridge", "--root", str(tmp_path / "b"),
                              "--tagger", "rules", "--json", str(tmp_path / "q.json")])
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "q.json").read_text())["bridge"]["usable"] == 3  # 2 + the unreadable one
    res = runner.invoke(app, ["actiondata", "queries", "--dataset", "kinetics", "--root", str(tmp_path)])
    assert res.exit_code == 2 and "valid layouts: ssv2, bridge, roboset, jsonl" in flat(res)
    res = runner.invoke(app, ["actiondata", "masks", "--dataset", "bridge", "--root", str(tmp_path / "b"),
                              "--out", str(tmp_path / "s")])
    assert res.exit_code == 2 and "--tiny-models" in flat(res)
    res = runner.invoke(app, ["actiondata", "train", "--shards", str(tmp_path / "none"), "--out", str(tmp_path / "x"),
                              "--alpha", "random:RCLIP-Tiny", "--device", "cpu"])
    assert res.exit_code == 2 and "no shard manifests" in flat(res)


def test_training_starts_from_a_registry_alpha_with_the_papers_adapter():
    from rclip_policy.encoders import build_encoder
    from rclip_policy.encoders.configs import PAPER_ADAPTER
    from rclip_policy.pretrain.robotic_scale import ScaleTrainConfig, make_encoder_for_training

    enc = make_encoder_for_training(ScaleTrainConfig(alpha="shipped:alpha-mini", adapter="paper"), torch.device("cpu"))
    assert enc.adapter_cfg == PAPER_ADAPTER and enc.provenance["alpha_weights"] == "shipped:alpha-mini"
    assert sum(p.numel() for p in enc.adapter.parameters()) > 80e6  # the 12-layer ViT-B/16-sized adapter
    alpha = build_encoder("alpha")
    assert all(torch.equal(v, enc.model.state_dict()[k]) for k, v in alpha.model.state_dict().items())  # frozen towers
    with pytest.raises(ValueError, match="adapter must be one of default, paper"):
        ScaleTrainConfig(adapter="huge").validate()
