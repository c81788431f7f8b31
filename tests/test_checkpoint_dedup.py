"""One test of the best and the final checkpoint when they are the same weights (``pipeline.units``)."""

from __future__ import annotations

from pathlib import Path

import torch

from rclip_policy.baselines.bc import BCPolicy, BCResult
from rclip_policy.rollouts.rollout import RolloutResult
from rclip_policy.pipeline.identity import RunUnit
from rclip_policy.pipeline.specs import EvalSpec, Folders, TrainingSpec
from rclip_policy.pipeline.training import TrainedPolicy
from rclip_policy.pipeline.units import evaluate_checkpoints


class _CountingSession:
    """The part of ``Session`` that ``evaluate_checkpoints`` uses; ``test`` counts its calls and plays two episodes
    whose outcomes follow the sign of the first weight minus 0.5, so best and final differ when their weights do."""

    def __init__(self, steps: int) -> None:
        self.training, self.evaluation = TrainingSpec(steps=steps), EvalSpec(video=False)
        self.folders = Folders(out=Path("unused"))
        self.calls: list[str] = []

    def test(self, task, policy, head, video=None, which="best", seeds=None) -> RolloutResult:
        self.calls.append(which)
        ok = bool(policy.state_dict()[_FIRST].flatten()[0] > 0.5)
        return RolloutResult(task, [1_000_000, 1_000_001], [ok, not ok], [10, 12], 1.5)


_FIRST = "net.0.weight"


def _trained(best_step: int, steps: int, same: bool) -> TrainedPolicy:
    torch.manual_seed(0)
    policy = BCPolicy(image_dim=0, text_dim=0, proprio_dim=3, action_dim=2, hidden=(4,))
    final = {k: v.clone() for k, v in policy.state_dict().items()}
    best = {k: v.clone() for k, v in final.items()}  # equal values, other tensors
    if not same:
        best = {k: (1 - v if v.is_floating_point() else v) for k, v in best.items()}
    res = BCResult(policy, final, best, best_step, 0.5, 0.5, [(best_step, 0.5), (steps, 0.5)], [])
    return TrainedPolicy(res, None, [], {})


def _run(best_step: int, same: bool) -> tuple[_CountingSession, list[bool], dict]:
    s = _CountingSession(steps=20)
    unit = RunUnit(("open_microwave",), 0, {"open_microwave": "rid"})
    outcomes, details = evaluate_checkpoints(s, unit, "open_microwave", _trained(best_step, 20, same))
    return s, outcomes, details


def test_equal_weights_are_tested_once_and_recorded_for_both() -> None:
    for best_step in (20, 10):  # the last evaluation won, or an earlier one with the same weights
        s, outcomes, d = _run(best_step, same=True)
        assert s.calls == ["best"]
        assert d["best_test_success"] == d["final_test_success"] == 0.5 and d["final_outcomes"] == outcomes
        assert d["episode_lengths"] == d["final_episode_lengths"] == [10, 12] and d["test_seconds"] == 1.5
        assert d["best_step"] == best_step and d["final_step"] == 20


def test_different_weights_are_tested_twice() -> None:
    s, outcomes, d = _run(10, same=False)
    assert s.calls == ["best", "final"] and d["test_seconds"] == 3.0
    assert d["final_outcomes"] == [not o for o in outcomes]  # the final weights' own episodes
