"""The feature cache (miss then hit, keys, corrupt files, frame-dependent text rows) and train/test feature
parity: what a policy sees in a rollout is what BC trained on.

Fast: the fake encoder of ``fakes.py`` and synthetic demo episodes instead of collected ones.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from rclip_policy import pipeline
from rclip_policy.baselines.heads import LIVHead
from rclip_policy.data.episodes import Episode
from rclip_policy.rollouts.feature_cache import CacheWarning, cached_features, encoder_digest
from rclip_policy.rollouts.rollout import FeatureAgent

from fakes import FEATURE_DIM as D
from fakes import FakeEncoder
from fakes import episode as _episode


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
