"""The reward-quality report: Spearman rho of text-frame similarity with time, per encoder and task."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

import rclip_policy.encoders as encoders
from rclip_policy.data.episodes import Episode
from rclip_policy.rollouts import reward_report as rr

from fakes import FakeEncoder


class BrightnessEncoder(FakeEncoder):
    """Image feature [b, 1 - b] from the frame's mean brightness b; text feature [1, 0]: cos rises with b."""

    name, uses_mask = "bright", False

    def __init__(self) -> None:
        super().__init__(embed_dim=2)

    def image_features(self, rgb, mask) -> torch.Tensor:
        b = torch.as_tensor(np.asarray(rgb), dtype=torch.float32).mean(dim=(1, 2, 3)) / 255.0
        return torch.stack([b, 1 - b], 1)

    def text_features(self, texts) -> torch.Tensor:
        return torch.tensor([[1.0, 0.0]]).repeat(len(texts), 1)


def _episodes(task: str, n: int, brighter: bool) -> list[Episode]:
    out = []
    for s in range(n):
        t = 6 + s
        level = np.linspace(20, 230, t + 1)[:: 1 if brighter else -1]
        rgb = np.broadcast_to(level[:, None, None, None], (t + 1, 8, 8, 3)).astype(np.uint8).copy()
        out.append(Episode(task=task, instruction=f"do {task}", seed=s, rgb=rgb, mask=np.ones((t + 1, 8, 8), np.uint8),
                           proprio=np.zeros((t + 1, 9), np.float32), actions=np.zeros((t, 9), np.float32),
                           rewards=np.zeros(t, np.float32), success=np.r_[np.zeros(t - 1, bool), [True]]))
    return out


@pytest.fixture
def fake(monkeypatch, tmp_path):
    seen: list = []

    def collect(cfg, out, progress=True):
        seen.append(cfg)
        target = Path(out) / cfg.name
        target.mkdir(parents=True, exist_ok=True)
        (target / "rclip.json").write_text(json.dumps({"task": cfg.task, "n": cfg.episodes}))
        return target

    def load(path):
        meta = json.loads((Path(path) / "rclip.json").read_text())
        return _episodes(meta["task"], meta["n"], brighter=meta["task"] == "open_microwave")

    monkeypatch.setattr(rr, "collect_demos", collect)
    monkeypatch.setattr(rr, "load_demos", load)
    monkeypatch.setattr(encoders, "build_encoder", lambda *a, **k: BrightnessEncoder())
    return seen


def test_report_signs_files_and_heldout_seeds(fake, tmp_path) -> None:
    rep = rr.reward_report(["clip"], ["open_microwave", "slide_cabinet"], demos=3, data_dir=tmp_path / "d",
                           cache_dir=tmp_path / "c", out=tmp_path / "out", progress=False)
    assert rep.rho["clip"]["open_microwave"] == pytest.approx([1.0] * 3)  # similarity rises every step
    assert rep.rho["clip"]["slide_cabinet"] == pytest.approx([-1.0] * 3)  # and falls in reversed demos
    assert rep.mean_rho("clip") == pytest.approx(0.0)
    assert len(rep.curves["clip"]["open_microwave"]) == rr.GRID
    assert all(cfg.first_seed == rr.HELDOUT_DEMO_SEED for cfg in fake)  # never the training demo seeds
    md = (tmp_path / "out" / "reward_quality.md").read_text()
    assert "| clip | +1.00 | -1.00 | +0.00 |" in md
    assert (tmp_path / "out" / "reward_similarity.png").read_bytes()[:4] == b"\x89PNG"
    assert json.loads((tmp_path / "out" / "reward_quality.json").read_text())["demos"] == 3
