"""Language-conditioned BC: dataset assembly, input normalisation, determinism, checkpoint bookkeeping."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rclip_policy.baselines.bc import BCConfig, BCDataset, BCPolicy, load_policy, save_policy, train_bc




def _episodes(n: int = 3, t: int = 5, di: int = 4, dt: int = 3, seed: int = 0):
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(n):
        obs = rng.normal(size=(t + 1, di)).astype(np.float32)
        txt = rng.normal(size=(1, dt)).astype(np.float32)
        prop = rng.normal(size=(t + 1, 9)).astype(np.float32)
        act = np.tanh(rng.normal(size=(t, 9))).astype(np.float32)
        eps.append((obs, txt, prop, act))
    return eps


def test_from_episodes_aligns_steps() -> None:
    eps = _episodes(n=2, t=5)
    ds = BCDataset.from_episodes(eps)
    assert len(ds) == 10 and ds.dims == (4, 3, 9)
    assert np.array_equal(ds.image[:5], eps[0][0][:5])  # observation t pairs with action t; o_T dropped
    assert np.array_equal(ds.text[5:], np.repeat(eps[1][1], 5, axis=0))  # (1, Dt) text broadcast
    assert np.array_equal(ds.actions[5:], eps[1][3])
    assert ds.inputs().shape == (10, 16)
    obs, txt, prop, act = eps[0]
    with pytest.raises(ValueError, match="obs_feats has 4 rows"):
        BCDataset.from_episodes([(obs[:4], txt, prop, act)])
    with pytest.raises(ValueError, match="proprio has 5 rows"):
        BCDataset.from_episodes([(obs, txt, prop[:5], act)])


def test_multitask_concat_and_proprio_only() -> None:
    a, b = BCDataset.from_episodes(_episodes(seed=1)), BCDataset.from_episodes(_episodes(seed=2))
    both = BCDataset.concat([a, b])
    assert len(both) == len(a) + len(b) and np.array_equal(both.proprio[len(a):], b.proprio)
    floor = both.proprio_only()
    assert floor.dims == (0, 0, 9) and floor.inputs().shape == (len(both), 9)
    none_feats = BCDataset.from_episodes([(None, None, p, act) for _, _, p, act in _episodes()])
    assert none_feats.dims == (0, 0, 9)


def test_normalisation_buffers() -> None:
    # column 0: [0, 2, 4, 6] -> mean 3, population std sqrt(5); column 1 constant 7 -> centred only (std 1)
    x = np.array([[0, 7], [2, 7], [4, 7], [6, 7]], np.float32)
    pol = BCPolicy(image_dim=0, text_dim=0, proprio_dim=2, action_dim=1, hidden=(4,))
    pol.set_normalisation(x)
    assert pol.in_mean.tolist() == pytest.approx([3.0, 7.0])
    assert pol.in_std.tolist() == pytest.approx([math.sqrt(5), 1.0])
    assert set(pol.state_dict()) >= {"in_mean", "in_std"}  # buffers travel with the checkpoint


def test_act_is_clipped_and_deterministic() -> None:
    pol = BCPolicy(2, 1, 9)
    with torch.no_grad():
        pol.net[-1].bias.copy_(torch.tensor([5.0, -5.0, 0.0, 0, 0, 0, 0, 0, 0]))
        pol.net[-1].weight.zero_()
    a = pol.act(np.ones((3, 12), np.float32))
    assert a.shape == (3, 9) and a[:, 0].tolist() == [1.0, 1.0, 1.0] and a[:, 1].tolist() == [-1.0] * 3
    assert pol.act(np.ones(12, np.float32)).shape == (9,)
    x = np.random.default_rng(0).normal(size=(4, 12)).astype(np.float32)
    assert np.array_equal(pol.act(x), pol.act(x))


def test_same_seed_same_weights_and_curve() -> None:
    ds = BCDataset.from_episodes(_episodes())
    cfg = BCConfig(steps=60, log_every=10, seed=5)
    state = torch.get_rng_state()
    r1, r2 = train_bc(ds, cfg, "cpu"), train_bc(ds, cfg, "cpu")
    assert torch.equal(torch.get_rng_state(), state)  # the caller's global RNG is untouched
    assert r1.loss_curve == r2.loss_curve and len(r1.loss_curve) == 6
    assert all(torch.equal(r1.final_state[k], r2.final_state[k]) for k in r1.final_state)
    r3 = train_bc(ds, BCConfig(steps=60, log_every=10, seed=6), "cpu")
    assert r3.loss_curve != r1.loss_curve


def test_best_and_final_checkpoints() -> None:
    ds = BCDataset.from_episodes(_episodes())
    script = {3: 0.2, 6: 0.6, 9: 0.6, 10: 0.1}  # evaluations at multiples of 3 and at the last step (10)
    seen: dict[int, dict] = {}

    def evaluate(policy: BCPolicy, step: int) -> float:
        assert not policy.training
        seen[step] = {k: v.clone() for k, v in policy.state_dict().items()}
        return script[step]

    res = train_bc(ds, BCConfig(steps=10, eval_every=3), "cpu", evaluate)
    assert res.eval_curve == [(3, 0.2), (6, 0.6), (9, 0.6), (10, 0.1)]
    assert (res.best_step, res.best_success, res.final_success) == (6, 0.6, 0.1)  # earliest best on ties
    assert all(torch.equal(res.best_state[k], seen[6][k]) for k in seen[6])
    assert all(torch.equal(res.final_state[k], seen[10][k]) for k in seen[10])
    assert not torch.equal(res.best_state["net.0.weight"], res.final_state["net.0.weight"])
    best = res.load("best")
    assert torch.equal(best.state_dict()["net.0.weight"], seen[6]["net.0.weight"])
    assert torch.equal(res.policy.state_dict()["net.0.weight"], seen[10]["net.0.weight"])


def test_without_evaluate_best_is_final() -> None:
    res = train_bc(BCDataset.from_episodes(_episodes()), BCConfig(steps=5), "cpu")
    assert res.eval_curve == [] and res.best_step == 5 and math.isnan(res.best_success)
    assert all(torch.equal(res.best_state[k], res.final_state[k]) for k in res.final_state)


def test_overfits_tiny_dataset(tmp_path) -> None:
    rng = np.random.default_rng(0)
    eps = [(rng.normal(size=(5, 4)), rng.normal(size=(1, 3)), rng.normal(size=(5, 9)),
            rng.uniform(-0.9, 0.9, size=(4, 9))) for _ in range(2)]
    ds = BCDataset.from_episodes(eps)  # 8 samples
    res = train_bc(ds, BCConfig(steps=800, log_every=1), "cpu")
    assert res.loss_curve[-1][1] < 1e-3 < 0.1 < res.loss_curve[0][1]
    pred = res.policy.act(ds.inputs())
    assert np.abs(pred - ds.actions).max() < 0.05
    loaded = load_policy(save_policy(tmp_path / "bc.pt", res, which="final"), "cpu")
    assert np.array_equal(loaded.act(ds.inputs()), pred)


def test_proprio_only_policy_trains() -> None:
    ds = BCDataset.from_episodes(_episodes()).proprio_only()
    res = train_bc(ds, BCConfig(steps=300, log_every=50), "cpu")
    assert res.policy.in_dim == 9
    assert res.loss_curve[-1][1] < res.loss_curve[0][1]
