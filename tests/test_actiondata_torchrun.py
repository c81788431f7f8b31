"""The whole Robotic-CLIP-at-scale chain under ``torchrun --nproc-per-node 2`` (gloo, CPU), through the CLI as a
user runs it: synthetic SSv2 videos -> queries -> masks with tiny GroundingDINO + SAM (shards dealt to the two
processes) -> DDP training of the adapter -> the checkpoint. Checks that both processes' adapters are equal at
every checkpoint (the digests each checkpoint records), that the loss falls on the synthetic data, and that the
result loads as ``--encoder robotic``. Heavy: ~1-2 min on 2 busy cores (two processes import torch,
open_clip and transformers)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("transformers")
pytest.importorskip("av")
pytest.importorskip("webdataset")

ROOT = Path(__file__).resolve().parents[1]


def _torchrun(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    torchrun = shutil.which("torchrun") or f"{sys.executable} -m torch.distributed.run"
    cmd = [*torchrun.split(), "--standalone", "--nproc-per-node", "2", "-m", "rclip_policy.cli", "actiondata", *args]
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
           "OMP_NUM_THREADS": "1", "CUDA_VISIBLE_DEVICES": ""}
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return res


@pytest.mark.heavy
@pytest.mark.timeout(900)
def test_whole_chain_under_torchrun_two_processes(tmp_path):
    from rclip_policy.actiondata.synthetic import make_synthetic

    root = make_synthetic("ssv2", tmp_path / "ssv2", n_videos=12, n_frames=6)
    shards = tmp_path / "shards"
    _torchrun("masks", "--dataset", "ssv2", "--root", str(root), "--out", str(shards), "--tiny-models",
              "--frames-per-video", "4", "--frame-size", "32", "--videos-per-shard", "3", "--no-progress",
              cwd=tmp_path)
    summary = json.loads((shards / "manifest.json").read_text())
    assert summary["complete"] and summary["shards_done"] == 5  # 14 records / 3, dealt to ranks 0 and 1
    assert summary["samples"] == 12 and summary["skipped_by_reason"] == {"unreadable": 1, "no action word": 1}
    assert summary["queries"]["ssv2"]["usable"] == 13

    ck = tmp_path / "ck" / "robotic"
    _torchrun("train", "--shards", str(shards), "--out", str(ck), "--alpha", "random:RCLIP-Tiny", "--steps", "16",
              "--micro-batch", "3", "--accum", "2", "--lr", "5e-3", "--warmup", "2", "--workers", "0",
              "--ckpt-every", "8", "--log-every", "1", "--device", "cpu", "--no-progress", cwd=tmp_path)
    config = json.loads(ck.with_suffix(".json").read_text())
    record = config["provenance"]["robotic_scale"]
    assert record["step"] == 16 and record["world"] == 2
    digests = record["replica_digests"]
    assert len(digests) == 2 and digests[0] == digests[1]  # DDP kept the two replicas equal

    losses = [json.loads(x)["loss"] for x in ck.with_name("robotic.log.jsonl").read_text().splitlines()]
    assert len(losses) == 16
    assert np.mean(losses[-4:]) < losses[0] - 0.01, losses  # the loss falls on the synthetic data

    from rclip_policy.encoders import build_encoder

    enc = build_encoder("robotic", weights=f"file:{ck.with_suffix('.safetensors')}")
    assert enc.kind == "robotic" and enc.adapter_cfg.image_size == 32
