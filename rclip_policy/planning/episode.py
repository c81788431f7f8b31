"""One planned episode in the kitchen: MPPI over the simulator (or the warm start alone), timed by part.

Each executed step saves the simulator state, rolls every sampled sequence out from it (``sim.rollout``), lets
the scorer capture the final state (a rendered frame or the joint distance), scores all captures of the
iteration at once, updates the MPPI mean, restores the state and executes the mean's first action. Success is the
task's criterion on the executed trajectory (the env terminates on the step it holds).
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rclip_policy.planning.mppi import MPPI, MPPIParams
from rclip_policy.planning.rewards import Scorer
from rclip_policy.planning.sim import SimState, restore_state, rollout, save_state

__all__ = ["Timer", "EpisodeOutcome", "score_sequences", "plan_episode"]


@dataclass
class Timer:
    """Seconds per part: ``physics`` (rollouts), ``render`` (last frames), ``encode`` (scores), ``mppi`` (the
    sampling and the update), ``execute`` (the executed steps, with their observations); ``counts`` of calls."""

    seconds: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    @contextmanager
    def part(self, name: str, n: int = 1) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] += time.perf_counter() - t0
            self.counts[name] += n


@dataclass
class EpisodeOutcome:
    """``success`` (the task's criterion held on an executed step), ``length`` (executed steps), ``distance``
    (the task's joint distance at the end), ``seconds`` (wall)."""

    success: bool
    length: int
    distance: float
    seconds: float


def score_sequences(env: Any, state: SimState, seqs: np.ndarray, scorer: Scorer, timer: Timer) -> np.ndarray:
    """Returns (K,) of the K sequences (K, H, A), each rolled out from ``state``; the env is left at ``state``."""
    captures = []
    for seq in seqs:
        with timer.part("physics", len(seq)):
            rollout(env, state, seq)
        with timer.part("render" if scorer.needs_frames else "physics", 1 if scorer.needs_frames else 0):
            captures.append(scorer.capture(env))
    with timer.part("encode" if scorer.needs_frames else "mppi", len(captures) if scorer.needs_frames else 0):
        returns = scorer.score(captures)
    restore_state(env, state)
    return returns


def _planned_action(env: Any, obs: dict, planner: MPPI, scorer: Scorer, timer: Timer) -> np.ndarray:
    state = save_state(env)
    with timer.part("encode" if scorer.needs_frames else "mppi", 0):
        scorer.begin(env, obs)
    t0 = time.perf_counter()
    before = dict(timer.seconds)
    action = planner.act(lambda seqs: score_sequences(env, state, seqs, scorer, timer))
    inner = sum(timer.seconds[k] - before.get(k, 0.0) for k in timer.seconds)
    timer.seconds["mppi"] += time.perf_counter() - t0 - inner  # sampling + averaging, net of the rollouts
    return action


def plan_episode(env: Any, reset_seed: int, length: int, prior: np.ndarray, scorer: Scorer | None,
                 params: MPPIParams, rng: np.random.Generator, timer: Timer | None = None) -> EpisodeOutcome:
    """Plan and execute one episode of ``length`` steps from ``env.reset(seed=reset_seed)``.

    ``scorer`` None executes ``prior`` open loop (the warm-start floor). ``env`` should render observations only
    when the scorer needs frames."""
    timer = timer if timer is not None else Timer()
    t_start = time.perf_counter()
    obs, info = env.reset(seed=reset_seed)
    planner = None
    if scorer is not None:
        scorer.start(env, obs)
        planner = MPPI(params, prior, rng)
    success, t = False, 0
    for t in range(1, length + 1):
        action = prior[t - 1] if planner is None else _planned_action(env, obs, planner, scorer, timer)
        with timer.part("execute"):
            obs, _, terminated, _, info = env.step(action)
        if info["success"] or terminated:
            success = bool(info["success"])
            break
    return EpisodeOutcome(success, t, float(info["distance"]), time.perf_counter() - t_start)
