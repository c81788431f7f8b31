"""Where do the door policies fail? Step-by-step gripper / handle / door state of saved policies' test episodes.

Session 26 found that the `--demo-shift` door policies (0 of 60) score below the door's own blind floor, so losing
the mount offset is not the whole story. This probe re-runs saved door policies on their first test episodes (the
same seeds, envs and checkpoint as the table: ``SavedPolicy.run_config``, one process) and the scripted expert on
the same resets, and records per step, from the simulator state (nothing of it reaches the policy):

- ``dist``: end-effector site to the left door's handle site (``hinge_site1``), m;
- ``gap``: finger gap (qpos 7 + 8), m (open ~0.08; the expert closed on the bar: ~0.045; shut on nothing < 0.004);
- ``door``: the left door's angle (qpos 20; 0 shut, goal -1.25 rad);
- ``ee - handle``: the same distance as a vector (world x, y, z), and the episode's mount offset (x, y).

If a policy ignored the mount offset, its reach would land at the same place relative to the robot, and its
closest-approach error (x, y) would follow the offset one for one (slope 1); a policy that reads it, slope 0. The
per-run least-squares slope of the error on the offset says which.

Per episode it prints success, the closest approach (m, and the step), the gap there, the most opened angle, the
step the door first passed -0.1 rad, and the end state; then per run the phase each failure stopped at:
``never near`` (closest > 5 cm), ``near, no grasp`` (closest <= 5 cm, the gap never closed below 6 cm while
within 5 cm), ``grasped, door shut`` (closed near the handle, door never past -0.1 rad) and ``opened part way``.

usage: python rollout_probe.py EPISODES RUN_DIR [RUN_DIR ...] [--checkpoint best|final]
"""
from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from rclip_policy.common.seeds import eval_seeds  # rclip_policy first: it sets MUJOCO_GL before mujoco loads
from rclip_policy.pipeline.saved import load_run_policy
from rclip_policy.pipeline.session import Session
from rclip_policy.rollouts.rollout import ExpertAgent, FeatureAgent

import mujoco  # noqa: E402 - after rclip_policy (the GL backend)

HANDLE, DOOR_QPOS, NEAR, CLOSED, OPENING = "hinge_site1", 20, 0.05, 0.06, -0.1


class Recorder:
    """An agent that passes through to ``inner`` and keeps, per slot, one (dist, gap, door) row per step."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.uses_pixels, self.uses_mask = inner, inner.uses_pixels, inner.uses_mask
        self.envs: list[Any] = []
        self.traces: list[list[tuple[float, float, float]]] = []
        self.episodes: list[np.ndarray] = []

    def _state(self, env: Any) -> tuple[float, ...]:
        """dist, gap, door, ee - handle (x, y, z), mount offset (x, y)."""
        e = env.unwrapped if hasattr(env, "unwrapped") else env
        m, d = e.model, e.data
        ee = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "end_effector")]
        handle = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, HANDLE)]
        return (float(np.linalg.norm(ee - handle)), float(d.qpos[7] + d.qpos[8]), float(d.qpos[DOOR_QPOS]),
                *map(float, ee - handle), *map(float, e.mount_offset))

    def reset(self, envs: Any, obs: Any, seeds: Any) -> None:
        self.episodes += [np.array(t) for t in self.traces]  # the previous chunk's episodes
        self.envs, self.traces = list(envs), [[self._state(e)] for e in envs]
        self.inner.reset(envs, obs, seeds)

    def act(self, slots: Any, obs: Any) -> np.ndarray:
        out = self.inner.act(slots, obs)
        for i in slots:  # the state the action is taken in; the step's own result is the next row
            self.traces[i].append(self._state(self.envs[i]))
        return out

    def finish(self) -> list[np.ndarray]:
        self.episodes += [np.array(t) for t in self.traces]
        self.traces = []
        return self.episodes


def phase(tr: np.ndarray, success: bool) -> str:
    """Where an episode stopped (the module docstring's four phases)."""
    dist, gap, door = tr[:, 0], tr[:, 1], tr[:, 2]
    if success:
        return "success"
    if dist.min() > NEAR:
        return "never near"
    if not np.any((dist <= NEAR) & (gap < CLOSED)):
        return "near, no grasp"
    return "grasped, door shut" if door.min() > OPENING else "opened part way"


def report(label: str, traces: list[np.ndarray], successes: list[bool]) -> None:
    print(f"\n{label}")
    print("  ep  success  closest (m) @step  gap there  most open  first past -0.1  end: dist gap door   phase"
          "             ee-handle at closest (cm)  mount (cm)")
    for k, (tr, ok) in enumerate(zip(traces, successes)):
        i = int(tr[:, 0].argmin())
        past = np.flatnonzero(tr[:, 2] < OPENING)
        first = str(past[0]) if len(past) else "-"
        print(f"  {k:2d}  {str(ok):7s}  {tr[i, 0]:.3f} @{i:<4d}     {tr[i, 1]:.3f}      {tr[:, 2].min():+.2f}      "
              f"{first:>5s}          {tr[-1, 0]:.3f} {tr[-1, 1]:.3f} {tr[-1, 2]:+.2f}   {phase(tr, ok):18s} "
              f"{100 * tr[i, 3]:+5.1f} {100 * tr[i, 4]:+5.1f} {100 * tr[i, 5]:+5.1f}       "
              f"{100 * tr[0, 6]:+5.1f} {100 * tr[0, 7]:+5.1f}")
    closest = np.array([t[:, 0].min() for t in traces])
    print("  phases:", dict(Counter(phase(t, ok) for t, ok in zip(traces, successes))))
    print(f"  closest approach: median {np.median(closest):.3f} m, within 2 cm in {int((closest <= 0.02).sum())} "
          f"of {len(closest)}, within 5 cm in {int((closest <= NEAR).sum())}")
    err = np.array([t[int(t[:, 0].argmin()), 3:5] for t in traces])
    mount = np.array([t[0, 6:8] for t in traces])
    slope = [float(np.polyfit(mount[:, k], err[:, k], 1)[0]) for k in range(2)]
    print(f"  closest-approach error (x, y): mean {100 * err[:, 0].mean():+.1f}, {100 * err[:, 1].mean():+.1f} cm; "
          f"slope on the mount offset x {slope[0]:+.2f}, y {slope[1]:+.2f} (1: offset ignored, 0: read)")


def probe(run_dir: Path, episodes: int, checkpoint: str, expert: bool) -> None:
    saved = load_run_policy(run_dir)
    s = Session(saved.run_config(eval_workers=1), progress=False)
    try:
        s.build_encoder()
        seeds = eval_seeds(episodes)
        agents = [(f"{run_dir.name} ({checkpoint} checkpoint)",
                   FeatureAgent(saved.policy(checkpoint, s.device), s.encoder, saved.head(s.device), s.device))]
        if expert:
            agents.append((f"scripted expert on the same resets ({s.run.specs.demos.expert})",
                           ExpertAgent(version=s.run.specs.demos.expert)))
        for label, agent in agents:
            rec = Recorder(agent)
            res = s.evaluator.evaluate(rec, saved.meta["task"], seeds)
            report(label, rec.finish(), res.successes)
    finally:
        s.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("episodes", type=int)
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--checkpoint", default="best", choices=("best", "final"))
    args = ap.parse_args()
    for k, run in enumerate(args.runs):
        probe(run, args.episodes, args.checkpoint, expert=(k == 0))  # the expert once: the resets are the same


if __name__ == "__main__":
    main()
