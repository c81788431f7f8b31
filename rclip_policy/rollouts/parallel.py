"""Evaluation episodes spread over worker processes, with the same per-episode outcomes as one process.

``ParallelEvaluator`` has :class:`~rclip_policy.rollouts.rollout.KitchenEvaluator`'s ``evaluate`` / ``close``: it cuts
the seeds into the chunks one process would run (``n_envs`` episodes in lock-step), and runs each chunk in a
worker of a ``spawn`` process pool (an EGL context cannot cross a fork). Each worker
holds its own ``KitchenEvaluator`` (envs and GL contexts, made once, kept across evaluations), one llvmpipe thread
and the run's torch thread count. A chunk's episodes see the same resets (``env.reset(seed)`` resets MuJoCo's
data), the same batches and the same weights as in one process, so their outcomes are the same
(``tests/test_eval_workers.py``).

The frozen encoder goes to each worker once (the pool's initializer; a new pool for another encoder); per
evaluation only the agent's small parts travel (BC policy, LIV head). :func:`make_evaluator` picks one process
or a pool from a worker count; :func:`~rclip_policy.common.workers.usable_cores` is the default count (the CPUs
this process may run on); the pool is :func:`~rclip_policy.common.workers.render_pool`.
"""

from __future__ import annotations

import resource
import time
import uuid
from collections.abc import Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from rclip_policy.common.workers import render_pool, resolve_workers, usable_cores
from rclip_policy.rollouts.rollout import Agent, FeatureAgent, KitchenEvaluator, RolloutResult, write_video

__all__ = ["ParallelEvaluator", "make_evaluator", "resolve_workers", "usable_cores"]


@dataclass(frozen=True)
class _PortableFeatureAgent:
    """A ``FeatureAgent`` without its encoder (the worker holds that): what travels per evaluation."""

    policy: Any
    head: Any
    device: str


# -- the worker side ------------------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _init_worker(evaluator_kwargs: dict[str, Any], encoder: Any, threads: int) -> None:
    torch.set_num_threads(threads)
    _WORKER.update(evaluator=KitchenEvaluator(**evaluator_kwargs), encoder=encoder, agent=(None, None))


def _worker_agent(token: str, agent: Any) -> Agent:
    """The agent of evaluation ``token``, rebuilt once per worker and evaluation (its text cache stays warm)."""
    if _WORKER["agent"][0] != token:
        if isinstance(agent, _PortableFeatureAgent):
            agent = FeatureAgent(agent.policy, _WORKER["encoder"], agent.head, agent.device)
        _WORKER["agent"] = (token, agent)
    return _WORKER["agent"][1]


def _run_chunk(token: str, agent: Any, task: str, seeds: list[int], render: bool, mask: bool,
               record: bool) -> tuple[list[bool], list[int], list[np.ndarray] | None, int]:
    """One chunk's episodes in this worker: (successes, lengths, frames of its first env or None, peak RSS kB)."""
    evaluator: KitchenEvaluator = _WORKER["evaluator"]
    envs = evaluator.envs(task, len(seeds), render, mask)
    frames: list[np.ndarray] | None = [] if record else None
    ok, steps = evaluator._run_chunk(_worker_agent(token, agent), envs, seeds, frames)
    return ok, steps, frames, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


# -- the parent side ------------------------------------------------------------------------------------
class ParallelEvaluator:
    """``KitchenEvaluator``'s evaluations over ``workers`` processes (see the module docstring).

    Args:
        workers: worker processes (started on first use, kept until ``close``).
        threads: torch threads per worker (the run's ``threads``: the same arithmetic as one process).
        image_size, camera, n_envs, horizon, randomization, shift, scene: as for ``KitchenEvaluator``.

    ``peak_rss_mb``: the largest peak resident memory a worker reported (MB).
    """

    def __init__(self, workers: int, threads: int = 1, **evaluator_kwargs: Any) -> None:
        self.workers, self.threads = int(workers), int(threads)
        self._kwargs = evaluator_kwargs
        probe = KitchenEvaluator(**evaluator_kwargs)  # builds no env: the settings as KitchenEvaluator reads them
        self.n_envs, self.shift = probe.n_envs, probe.shift
        self._pool: ProcessPoolExecutor | None = None
        self._pool_encoder: Any = None
        self.peak_rss_mb = 0.0

    def _executor(self, encoder: Any) -> ProcessPoolExecutor:
        if self._pool is not None and self._pool_encoder is not encoder:
            self.close()  # another encoder: a new pool, so each worker holds exactly one
        if self._pool is None:
            self._pool = render_pool(self.workers, _init_worker, (self._kwargs, encoder, self.threads))
            self._pool_encoder = encoder
        return self._pool

    def evaluate(self, agent: Agent, task: str, seeds: Sequence[int], video: str | Path | None = None,
                 progress: bool = False, desc: str | None = None) -> RolloutResult:
        """As ``KitchenEvaluator.evaluate``: one episode per seed, the chunks spread over the workers."""
        t0 = time.perf_counter()
        seeds = [int(s) for s in seeds]
        render, mask = bool(agent.uses_pixels or video is not None), bool(agent.uses_mask)
        encoder, portable = _split(agent)
        pool, token = self._executor(encoder), uuid.uuid4().hex
        chunks = [seeds[lo:lo + self.n_envs] for lo in range(0, len(seeds), self.n_envs)]
        futures: dict[Future, int] = {
            pool.submit(_run_chunk, token, portable, task, c, render, mask, video is not None and i == 0): i
            for i, c in enumerate(chunks)}
        results: dict[int, tuple] = {}
        with tqdm(total=len(seeds), desc=desc or f"eval {task}", unit="ep", disable=not progress, leave=False) as bar:
            try:
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.update(len(chunks[futures[fut]]))
            except BrokenProcessPool as err:
                self.close()
                raise RuntimeError(f"an evaluation worker of {task} died ({err}); rerun with --eval-workers 1 to "
                                   "see the error in this process") from err
            finally:
                for fut in futures:
                    fut.cancel()
        successes = [ok for i in range(len(chunks)) for ok in results[i][0]]
        lengths = [n for i in range(len(chunks)) for n in results[i][1]]
        self.peak_rss_mb = max([self.peak_rss_mb] + [r[3] / 1024 for r in results.values()])
        frames = results[0][2] if chunks else None
        path = write_video(frames, video) if video is not None and frames else None
        return RolloutResult(task, seeds, successes, lengths, time.perf_counter() - t0, path)

    def close(self) -> None:
        """Stop the workers (their envs and GL contexts go with them)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool, self._pool_encoder = None, None

    def __enter__(self) -> ParallelEvaluator:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _split(agent: Agent) -> tuple[Any, Any]:
    """(encoder to hold in the workers or None, what travels per evaluation) of an agent."""
    if isinstance(agent, FeatureAgent) and agent.encoder is not None:
        return agent.encoder, _PortableFeatureAgent(agent.policy, agent.head, str(agent.device))
    return None, agent  # proprio BC, the expert, other picklable agents: whole


def make_evaluator(workers: int, threads: int = 1, **evaluator_kwargs: Any) -> KitchenEvaluator | ParallelEvaluator:
    """One process (``workers`` 1: ``KitchenEvaluator``) or a pool of ``workers`` (``ParallelEvaluator``); 0: one
    worker per usable core (one process on a single core)."""
    workers = resolve_workers(workers)
    if workers <= 1:
        return KitchenEvaluator(**evaluator_kwargs)
    return ParallelEvaluator(workers, threads, **evaluator_kwargs)
