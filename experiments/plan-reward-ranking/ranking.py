"""At the states the planner visits, does an encoder's LIV reward rank the sampled futures as the oracle does?

MPPI uses a reward only through the weights ``exp(kappa (R_k - max R))`` of the K samples of one planning step, so
whether the planner can follow a reward is decided by how that reward RANKS the samples it is shown there. This
script runs the oracle-reward MPPI episode of ``rclip-bench plan --reward oracle --warm-start reach
--noise-std 0.1`` (one test reset, one planner seed) with the planner's own pieces, and at a few of its states
(``--steps``: after 0, 10, 20, 30 executed steps) draws ``--samples`` extra perturbations of the planner's current
mean (``mppi.perturb`` with the row's noise and filter, clipped as ``MPPI.optimise`` clips; a separate RNG, so the
episode is the one ``plan`` executes), rolls each out from the saved state (``sim.rollout``), and scores every
sample with the oracle and with each encoder's reward exactly as ``plan`` builds them (``run._scorer``: raw
features for ``--head identity``; the same last frame + mask for all encoders).

Per sample (``samples.csv``): the oracle score, each encoder's score, how far the task's joints moved, how far
the end-effector moved and how much closer it came to the task's site. Per state and encoder (``summary.csv``,
printed): Spearman rho of the encoder's score against the oracle's over all samples and over the samples that
moved the object (when at least ``MIN_MOVED`` did), the fraction of samples that moved it, the MPPI weight
(``mppi.mppi_weights``, the row's temperature) the encoder puts on the oracle's top ``--top`` samples against the
oracle's own (NaN when ties leave that set undefined), the fraction of samples that brought the task closer to
its goal (moved it, oracle score > 0) and the weight the encoder puts on them, the encoder weights' effective
sample size, the oracle score the encoder's weights average to (``oracle_w``; ``oracle_mean``: uniform weights),
and rho of the encoder's score against the end-effector's displacement and its approach to the site.

Reused (not reimplemented): ``PlanConfig`` / ``identity.resolve_plan`` / ``run._env`` / ``run._build_encoder`` /
``run._scorer`` (env, encoder and scorers as ``plan`` builds them, from each row resolved once), ``warmstart.prior_sequence`` and the RNG
stream ``run._run_one`` seeds, ``episode._planned_action`` (one executed planning step, timed as ``plan``
times it), ``sim.save_state`` / ``rollout`` / ``restore_state``, ``pretrain.gates.spearman_rho``.

    nice -n 19 python experiments/plan-reward-ranking/ranking.py                         # slide_cabinet
    python experiments/plan-reward-ranking/ranking.py --task turn_on_stove --out runs/plan-reward-ranking/stove
"""

from __future__ import annotations

import argparse
import csv
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rclip_policy import gl  # noqa: F401  - sets MUJOCO_GL before mujoco is imported

import mujoco
import numpy as np
import torch

from rclip_policy.envs.tasks import get_task
from rclip_policy.planning.config import PlanConfig
from rclip_policy.planning.episode import Timer, _planned_action
from rclip_policy.planning.mppi import MPPI, mppi_weights, perturb
from rclip_policy.planning.identity import resolve_plan
from rclip_policy.planning.run import _build_encoder, _env, _scorer
from rclip_policy.planning.sim import restore_state, rollout, save_state
from rclip_policy.planning.warmstart import prior_sequence
from rclip_policy.pretrain.gates import spearman_rho

__all__ = ["RankingConfig", "MIN_MOVED", "ORACLE", "top_share", "mask_share", "effective_samples", "state_rows",
           "probe_state", "ranking", "markdown", "main"]

ENCODERS = ("clip", "alpha", "robotic", "robotic-notriplet")
ORACLE = "oracle"
MIN_MOVED = 5  # fewer samples that moved the object than this: no rho among them
EE_SITE = "end_effector"  # the Franka's site the scripted expert's IK drives (experts/ik.py)


@dataclass
class RankingConfig:
    """The planning row probed (as ``rclip-bench plan --warm-start reach --noise-std 0.1``) and the probe."""

    task: str = "slide_cabinet"
    reset_seed: int = 1_000_000
    planner_seed: int = 0
    steps: tuple[int, ...] = (0, 10, 20, 30)
    samples: int = 64
    top: int = 8
    encoders: tuple[str, ...] = ENCODERS
    head: str = "identity"
    moved_eps: float = 1e-3  # |joint change| above this counts as moved (m or rad)
    full_episode: bool = False  # run the oracle episode to its end (checks it is the one ``plan`` executes)
    probe_seed: int = 12345
    plan: PlanConfig = field(default_factory=lambda: PlanConfig(
        reward="oracle", warm_start_kind="reach", noise_std=0.1, episodes=1))

    def __post_init__(self) -> None:
        self.task = get_task(self.task).slug  # its error lists the tasks
        self.plan.tasks = (self.task,)
        if not self.encoders:
            raise ValueError("no encoders given; pass e.g. --encoders clip,robotic")
        if not 1 <= self.top < self.samples:
            raise ValueError(f"--top must be in [1, samples - 1], got {self.top} with {self.samples} samples")
        if not self.steps or min(self.steps) < 0 or max(self.steps) >= self.plan.episode_length:
            raise ValueError(f"--steps must lie in [0, {self.plan.episode_length - 1}], got {self.steps}")
        self.steps = tuple(sorted(set(self.steps)))

    def encoder_plan(self, encoder: str) -> PlanConfig:
        """The LIV row of ``encoder`` with the oracle row's budget (``plan --encoder E --head H``)."""
        d = dict(vars(self.plan))
        return PlanConfig(**(d | {"reward": "liv", "encoder": encoder, "head": self.head}))


def top_share(weights: np.ndarray, oracle: np.ndarray, k: int) -> float:
    """The weight ``weights`` (K,) puts on the ``k`` samples the oracle scores highest; NaN when that set is not
    defined (the k-th and the (k+1)-th best oracle scores tie, e.g. when fewer than k samples moved the object)."""
    oracle = np.asarray(oracle, dtype=np.float64)
    order = np.argsort(-oracle, kind="stable")
    if k < len(oracle) and oracle[order[k - 1]] == oracle[order[k]]:
        return float("nan")
    return float(np.asarray(weights)[order[:k]].sum())


def mask_share(weights: np.ndarray, mask: np.ndarray) -> float:
    """The weight on the samples where ``mask`` holds (e.g. those that moved the object forward); NaN if none."""
    mask = np.asarray(mask, dtype=bool)
    return float(np.asarray(weights)[mask].sum()) if mask.any() else float("nan")


def effective_samples(weights: np.ndarray) -> float:
    """Kish's effective sample size ``1 / sum w^2`` of normalised weights: K when uniform, 1 when one sample."""
    w = np.asarray(weights, dtype=np.float64)
    return float(1.0 / np.sum(w * w))


def state_rows(step: int, samples: dict[str, np.ndarray], names: tuple[str, ...], temperature: float, top: int,
               moved_eps: float) -> list[dict[str, Any]]:
    """Summary rows of one probed state: one per score in ``names`` (the oracle's first: its own reference).

    ``samples`` holds (K,) arrays: ``oracle``, one per encoder name, ``moved`` (|joint change|), ``ee_move``
    (end-effector displacement) and ``ee_approach`` (decrease of its distance to the task's site)."""
    oracle, moved = samples[ORACLE], samples["moved"] > moved_eps
    gain = moved & (oracle > 0)  # moved the object towards the goal
    w_oracle = mppi_weights(oracle, temperature)
    rows = []
    for name in names:
        score = samples[name]
        w = mppi_weights(score, temperature)
        rows.append({
            "step": step, "score": name, "n": len(score), "frac_moved": float(moved.mean()),
            "rho_oracle": spearman_rho(score, oracle),
            "rho_moved": spearman_rho(score[moved], oracle[moved]) if moved.sum() >= MIN_MOVED else float("nan"),
            "share_top": top_share(w, oracle, top), "share_top_oracle": top_share(w_oracle, oracle, top),
            "frac_gain": float(gain.mean()), "share_gain": mask_share(w, gain),
            "oracle_w": float(w @ oracle), "oracle_mean": float(oracle.mean()),
            "ess": effective_samples(w), "spread": float(np.ptp(score)),
            "rho_ee_move": spearman_rho(score, samples["ee_move"]),
            "rho_ee_approach": spearman_rho(score, samples["ee_approach"]),
        })
    return rows


def _site_ids(env: Any) -> tuple[int, int]:
    """(task's site, end-effector site) ids."""
    name2id = lambda name: mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, name)  # noqa: E731
    return name2id(env.task.site), name2id(EE_SITE)


def _ee_and_site(env: Any, site: int, ee: int) -> tuple[np.ndarray, np.ndarray]:
    return env.data.site_xpos[ee].copy(), env.data.site_xpos[site].copy()


def _where(env: Any, t: int) -> dict[str, float]:
    """The executed episode at step ``t``: the task's joint distance and the end-effector's distance to its site."""
    ee, site = _ee_and_site(env, *_site_ids(env))
    return {"step": t, "distance": float(env.task.distance(env.data.qpos)), "ee_site": float(np.linalg.norm(ee - site))}


def probe_state(env: Any, obs: dict, mean: np.ndarray, scorers: dict[str, Any], rng: np.random.Generator,
                cfg: RankingConfig) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Score ``cfg.samples`` perturbations of ``mean`` from the env's current state with every scorer; the env is
    left in that state. Returns the per-sample arrays (``state_rows``' input) and seconds per part."""
    p = cfg.plan.specs().mppi
    site, ee = _site_ids(env)
    state, joints = save_state(env), list(env.task.qpos_indices)
    q0, (ee0, site0) = env.data.qpos[joints].copy(), _ee_and_site(env, site, ee)
    seqs = np.clip(perturb(mean, cfg.samples, rng, p.noise_std, p.smoothing), p.low, p.high)  # as MPPI.optimise
    framer = next((s for s in scorers.values() if getattr(s, "needs_mask", False)), None) or scorers[cfg.encoders[0]]
    dists, frames, moved, ee_move, approach = [], [], [], [], []
    t0 = time.perf_counter()
    for seq in seqs:
        rollout(env, state, seq)
        dists.append(scorers[ORACLE].capture(env))
        frames.append(framer.capture(env))  # rgb (+ mask): one render serves every encoder
        e1, s1 = _ee_and_site(env, site, ee)
        moved.append(float(np.linalg.norm(env.data.qpos[joints] - q0)))
        ee_move.append(float(np.linalg.norm(e1 - ee0)))
        approach.append(float(np.linalg.norm(ee0 - site0) - np.linalg.norm(e1 - s1)))
    restore_state(env, state)
    seconds = {"rollouts+renders": time.perf_counter() - t0}
    out = {"moved": np.array(moved), "ee_move": np.array(ee_move), "ee_approach": np.array(approach)}
    for name, scorer in scorers.items():
        t0 = time.perf_counter()
        scorer.begin(env, obs)  # the step's S(o_t) and text, as the planning step does
        out[name] = np.asarray(scorer.score(dists if name == ORACLE else frames), dtype=np.float64)
        seconds[f"score {name}"] = time.perf_counter() - t0
    return out, seconds


def _scorers(cfg: RankingConfig) -> tuple[dict[str, Any], Any]:
    """The oracle and each encoder's scorer as ``plan`` builds them, and the env (frames + masks rendered)."""
    scorers: dict[str, Any] = {ORACLE: _scorer(resolve_plan(cfg.plan), None, cfg.task, cfg.planner_seed, False)}
    built = []
    for name in cfg.encoders:
        row = resolve_plan(cfg.encoder_plan(name))  # once per row, as `plan` resolves it
        encoder = _build_encoder(row.source)
        scorers[name] = _scorer(row, encoder, cfg.task, cfg.planner_seed, False)
        built.append((scorers[name].needs_mask, row, encoder))
    _, row, encoder = max(built, key=lambda b: b[0])  # an encoder with masks, if any: they are rendered too
    env = _env(row, cfg.task, encoder)  # renders the observations (and masks) the LIV rows see
    return scorers, env


def ranking(cfg: RankingConfig) -> tuple[list[dict], list[dict], dict[str, Any]]:
    """Run the oracle episode with probes; returns (per-sample rows, summary rows, episode info with timings)."""
    torch.set_num_threads(cfg.plan.threads)
    t_start = time.perf_counter()
    scorers, env = _scorers(cfg)
    names = (ORACLE, *cfg.encoders)
    params, timer, probe_rng = cfg.plan.specs().mppi, Timer(), np.random.default_rng(cfg.probe_seed)
    prior = prior_sequence(cfg.task, cfg.plan.episode_length, cfg.plan.warm_start, cfg.plan.image_size,
                           cfg.plan.camera, cfg.plan.warm_start_kind)
    rng = np.random.default_rng([cfg.planner_seed, cfg.reset_seed])  # run._run_one's stream: plan's episode
    info: dict[str, Any] = {"build_seconds": time.perf_counter() - t_start, "probe_seconds": {}}
    sample_rows, summary = [], []
    try:
        obs, step_info = env.reset(seed=cfg.reset_seed)
        for s in scorers.values():
            s.start(env, obs)
        planner, t, last = MPPI(params, prior, rng), 0, max(cfg.steps)
        info["trajectory"] = [_where(env, 0)]
        while True:
            if t in cfg.steps:
                samples, secs = probe_state(env, obs, planner.mean, scorers, probe_rng, cfg)
                info["probe_seconds"][t] = secs
                summary += state_rows(t, samples, names, params.temperature, cfg.top, cfg.moved_eps)
                sample_rows += [{"step": t, "sample": k} | {n: float(v[k]) for n, v in samples.items()}
                                for k in range(cfg.samples)]
                print(f"step {t}: probed in {sum(secs.values()):.0f} s", flush=True)
            if t >= cfg.plan.episode_length or (t >= last and not cfg.full_episode):
                break
            action = _planned_action(env, obs, planner, scorers[ORACLE], timer)
            obs, _, terminated, _, step_info = env.step(action)
            t += 1
            info["trajectory"].append(_where(env, t))
            if step_info["success"] or terminated:
                break
    finally:
        env.close()
    info |= {"executed_steps": t, "success": bool(step_info["success"]), "distance": float(step_info["distance"]),
             "seconds": time.perf_counter() - t_start}
    if t < last:
        print(f"the episode ended after {t} steps: states after {[s for s in cfg.steps if s > t]} not probed")
    return sample_rows, summary, info


_COLS = ("step", "score", "frac_moved", "rho_oracle", "rho_moved", "share_top", "share_top_oracle", "frac_gain",
         "share_gain", "oracle_w", "oracle_mean", "ess",
         "spread", "rho_ee_move", "rho_ee_approach")


def markdown(rows: list[dict]) -> str:
    """The summary as a markdown table (floats to 2 decimals, NaN as '-')."""
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return "-" if np.isnan(v) else f"{v:.2f}"
        return str(v)

    lines = ["| " + " | ".join(_COLS) + " |", "|" + "---|" * len(_COLS)]
    lines += ["| " + " | ".join(cell(r[c]) for c in _COLS) + " |" for r in rows]
    return "\n".join(lines)


def _write_csv(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _parse(argv: list[str] | None) -> tuple[RankingConfig, Path]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default=RankingConfig.task)
    ap.add_argument("--reset-seed", type=int, default=RankingConfig.reset_seed, help="the test reset probed")
    ap.add_argument("--planner-seed", type=int, default=RankingConfig.planner_seed)
    ap.add_argument("--steps", default="0,10,20,30", help="probe after these many executed steps")
    ap.add_argument("--samples", type=int, default=RankingConfig.samples, help="perturbations scored per state")
    ap.add_argument("--top", type=int, default=RankingConfig.top, help="the oracle's top-k samples for share_top")
    ap.add_argument("--encoders", default=",".join(ENCODERS), help="comma-separated encoder names")
    ap.add_argument("--head", default=RankingConfig.head, choices=("identity", "liv"))
    ap.add_argument("--moved-eps", type=float, default=RankingConfig.moved_eps)
    ap.add_argument("--full-episode", action="store_true", help="plan on to the episode's end (checks the outcome)")
    ap.add_argument("--out", type=Path, default=Path("runs/plan-reward-ranking"))
    a = ap.parse_args(argv)
    cfg = RankingConfig(task=a.task, reset_seed=a.reset_seed, planner_seed=a.planner_seed,
                        steps=tuple(int(s) for s in a.steps.split(",")), samples=a.samples, top=a.top,
                        encoders=tuple(e.strip() for e in a.encoders.split(",") if e.strip()), head=a.head,
                        moved_eps=a.moved_eps, full_episode=a.full_episode)
    return cfg, a.out


def main(argv: list[str] | None = None) -> None:
    cfg, out = _parse(argv)
    sample_rows, summary, info = ranking(cfg)
    _write_csv(out / "samples.csv", sample_rows)
    _write_csv(out / "summary.csv", summary)
    _write_csv(out / "trajectory.csv", info["trajectory"])
    print(markdown(summary))
    probe = sum(sum(s.values()) for s in info["probe_seconds"].values())
    print(f"\n{cfg.task}, reset {cfg.reset_seed}, planner seed {cfg.planner_seed}: {info['executed_steps']} executed "
          f"steps, success {info['success']}, final distance {info['distance']:.4f}; wall {info['seconds']:.0f} s "
          f"(build {info['build_seconds']:.0f} s, probes {probe:.0f} s); CSVs under {out}")


if __name__ == "__main__":
    main()
