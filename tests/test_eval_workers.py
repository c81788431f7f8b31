"""Evaluation over worker processes (``rollouts.parallel``): the same per-episode outcomes as one process, and
``eval_workers`` outside the run id."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from rclip_policy.baselines.bc import BCPolicy
from rclip_policy.encoders.contract import text_dim
from rclip_policy.common import workers
from rclip_policy.rollouts.parallel import ParallelEvaluator, make_evaluator
from rclip_policy.rollouts.rollout import ExpertAgent, FeatureAgent, KitchenEvaluator

SEEDS = list(range(1_000_000, 1_000_006))


@pytest.mark.heavy
@pytest.mark.timeout(900)
def test_expert_outcomes_match_one_process() -> None:
    """Six noisy-expert episodes whose horizon lets some succeed: successes and lengths per seed, in seed order,
    are those of one process, with lock-step chunks of 2 spread over 2 workers."""
    kw = dict(image_size=32, horizon=68, n_envs=2)
    with KitchenEvaluator(**kw) as one:
        want = one.evaluate(ExpertAgent(noise=0.3), "slide_cabinet", SEEDS)
    assert 0 < sum(want.successes) < len(SEEDS)  # a mix, so a shuffled or shifted result would show
    with ParallelEvaluator(2, **kw) as two:
        got = two.evaluate(ExpertAgent(noise=0.3), "slide_cabinet", SEEDS)
        again = two.evaluate(ExpertAgent(noise=0.3), "slide_cabinet", SEEDS[::-1])  # reused workers and envs
    assert (got.seeds, got.successes, got.lengths) == (want.seeds, want.successes, want.lengths)
    assert again.successes == want.successes[::-1] and again.lengths == want.lengths[::-1]
    assert 0 < two.peak_rss_mb < 2500


@pytest.mark.heavy
@pytest.mark.timeout(900)
def test_pixel_agent_matches_one_process(encoders, tmp_path) -> None:
    """A BC policy on a masked encoder (alpha, random Tiny weights): rendered frames, masks and batched encoder
    passes in the workers drive the same episodes (the first one's video byte for byte)."""
    enc = encoders["alpha"]
    torch.manual_seed(0)
    policy = BCPolicy(image_dim=enc.embed_dim, text_dim=text_dim(enc), hidden=(16,))
    kw = dict(image_size=32, horizon=12, n_envs=2)
    with KitchenEvaluator(**kw) as one:
        want = one.evaluate(FeatureAgent(policy, enc), "open_microwave", SEEDS[:3], video=tmp_path / "one.gif")
    with ParallelEvaluator(2, **kw) as two:
        got = two.evaluate(FeatureAgent(policy, enc), "open_microwave", SEEDS[:3], video=tmp_path / "two.gif")
    assert (got.successes, got.lengths) == (want.successes, want.lengths)
    assert got.video.read_bytes() == want.video.read_bytes()


def test_worker_count_defaults_and_run_ids(monkeypatch, tmp_path) -> None:
    """0 means one worker per usable core (one core: no pool); eval_workers is not part of the run id."""
    from rclip_policy.pipeline.config import KitchenRunConfig
    from rclip_policy.pipeline.identity import planned_runs

    monkeypatch.setattr(workers, "usable_cores", lambda: 1)
    assert isinstance(make_evaluator(0), KitchenEvaluator)
    monkeypatch.setattr(workers, "usable_cores", lambda: 3)
    pool = make_evaluator(0)
    assert isinstance(pool, ParallelEvaluator) and pool.workers == 3 and pool._pool is None  # started on first use
    assert isinstance(make_evaluator(1), KitchenEvaluator)
    cfg = KitchenRunConfig(encoder="proprio", out=tmp_path)
    ids = [u.run_ids for u in planned_runs(cfg)]
    assert [u.run_ids for u in planned_runs(dataclasses.replace(cfg, eval_workers=4))] == ids


@pytest.mark.heavy
@pytest.mark.timeout(900)
def test_demos_over_workers_are_the_same_dataset(tmp_path) -> None:
    """Demo collection over 2 workers keeps the same seeds with the same frames, masks and actions."""
    import numpy as np

    from rclip_policy.data.demos import DemoConfig, collect_demos, load_demos

    cfg = DemoConfig("slide_cabinet", episodes=3, image_size=32, noise=0.3)
    one = load_demos(collect_demos(cfg, tmp_path / "one", progress=False))
    two = load_demos(collect_demos(cfg, tmp_path / "two", progress=False, workers=2))
    assert [e.seed for e in two] == [e.seed for e in one]
    for a, b in zip(one, two):
        for key in ("rgb", "mask", "proprio", "actions", "success"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert not (tmp_path / "two" / ".staging" / cfg.name).exists()
