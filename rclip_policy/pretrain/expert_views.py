"""Expert states of the benchmark's tasks, rendered canonically and under visual shifts (the invariance gate's data).

For each task and reset seed the scripted expert runs in the canonical kitchen (until success or the task's
horizon; the episode ends at success, as a demonstration does). ``frames`` evenly spaced states of the episode are
kept and each is rendered canonically and under every shift: the same env is reset with the same seed and the
shift, and the recorded actions are replayed, so the simulator state is identical (checked: qpos equal bit for
bit; :func:`episode_views` raises otherwise). A pixel roll (``roll``: the canonical frames and masks translated
sideways, wrapping around) is a control without rendering. A scene version (``scenes``, e.g. ``light-arm``:
``envs.scenes``) is another view of the same states: the episode replayed in an env of that scene, whose physics
is the default scene's (checked the same way), so the view measures what drawing the kitchen differently does to
the features (issue 28: may tables move to a cheaper scene with encoders pretrained on the default one?).
With ``step_reference`` the canonical episode is also rendered one env step after each kept state (key
``NEXT``; the step before, for the last): one step of the task, the unit a BC policy has to resolve, which
``invariance`` reports the displacements in beside the episode's path.

    views = collect_views(ViewsConfig(views=("camera=0.01", "light=0.3"), roll=2))
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rclip_policy import gl  # noqa: F401  - sets MUJOCO_GL before mujoco is imported

import numpy as np

from rclip_policy.common.seeds import eval_seeds
from rclip_policy.envs.kitchen import KitchenPixelEnv, ResetRandomization
from rclip_policy.envs.render import object_geom_ids
from rclip_policy.envs.scenes import DEFAULT_SCENE, check_scene
from rclip_policy.envs.shifts import KettleShift, ShiftSet
from rclip_policy.envs.tasks import get_task, task_names
from rclip_policy.experts.scripted import make_expert
from rclip_policy.experts.versions import ORIGINAL_EXPERT

__all__ = ["CANON", "NEXT", "ViewsConfig", "Views", "kept_steps", "neighbour_steps", "roll_label", "scene_label",
           "episode_views", "collect_views"]

CANON = ""  # the canonical view's key
NEXT = "next step"  # the canonical render one env step from each kept state (the task-step reference)


def roll_label(pixels: int) -> str:
    return f"roll {pixels}px"


def scene_label(scene: str) -> str:
    return f"scene {scene}"


@dataclass(frozen=True)
class ViewsConfig:
    """Which expert states and which views of them (defaults: the ±10 cm sweep's demos and test seeds).

    Attributes:
        tasks: task slugs.
        seeds: reset seeds (default: the first 3 test seeds, 1,000,000 + 0..2).
        frames: kept states per episode, evenly spaced, first and last included.
        shifts: shift-set labels rendered beside the canonical view (state-preserving shifts only).
        roll: also the canonical frames translated by this many pixels (0: not).
        scene: the scene version of the canonical and shifted renders (``envs.scenes``; a build's invariance gate
            renders in the scene its encoders were pretrained in).
        scenes: also the states rendered in these other scene versions, compared with the canonical view.
        mount_shift: the reset's mount shift, +- metres (the demos' randomisation).
        noise: the expert's action noise (the demos').
        image_size: frame size in pixels.
        step_reference: also render each kept state's neighbouring step canonically (``NEXT``), the task-step unit
            of ``invariance``'s ``steps`` figures (10 more canonical frames per episode).
    """

    tasks: tuple[str, ...] = tuple(task_names())
    seeds: tuple[int, ...] = tuple(eval_seeds(3))
    frames: int = 10
    shifts: tuple[str, ...] = ()
    roll: int = 2
    scene: str = DEFAULT_SCENE
    scenes: tuple[str, ...] = ()
    mount_shift: float = 0.1
    noise: float = 0.1
    image_size: int = 128
    step_reference: bool = True

    def __post_init__(self) -> None:
        for t in self.tasks:
            get_task(t)  # UnknownNameError listing the tasks
        sets = [ShiftSet.parse(s) for s in self.shifts]  # errors list the valid shifts
        if any(isinstance(one, KettleShift) for s in sets for one in s.shifts):
            raise ValueError("the kettle shift changes the simulator state; these views compare features of the "
                             "same state (use camera, light, texture or distractor)")
        if not self.tasks:
            raise ValueError("give at least one task")
        if self.roll < 0 or self.roll >= self.image_size:
            raise ValueError(f"--roll must be 0 .. {self.image_size - 1} pixels, got {self.roll}")
        if self.frames < 3:
            raise ValueError(f"--frames must be >= 3 (first, last and one between), got {self.frames}")
        check_scene(self.scene)  # UnknownNameError listing the scenes; ValueError: the decimation library is missing
        for scene in self.scenes:
            if check_scene(scene).name == self.scene:
                raise ValueError(f"scene {scene!r} is the canonical view's own; give another scene version")
        object.__setattr__(self, "shifts", tuple(s.label for s in sets))

    @property
    def views(self) -> tuple[str, ...]:
        """The labels of the views compared with the canonical one: the shifts, the pixel roll, the scenes."""
        return (*self.shifts, *((roll_label(self.roll),) if self.roll else ()), *map(scene_label, self.scenes))


@dataclass
class Views:
    """One expert episode's kept states, rendered canonically (key ``CANON``) and under each shift (its label)."""

    task: str
    seed: int
    length: int
    success: bool
    steps: np.ndarray  # (K,) kept step indices, 0 .. length
    rgb: dict[str, np.ndarray] = field(default_factory=dict)  # (K, H, W, 3) uint8
    mask: dict[str, np.ndarray] = field(default_factory=dict)  # (K, H, W) uint8


def kept_steps(length: int, frames: int) -> np.ndarray:
    """``frames`` evenly spaced step indices over 0..``length`` (first and last included; fewer when short)."""
    return np.unique(np.round(np.linspace(0, length, frames)).astype(int))


def neighbour_steps(steps: np.ndarray, length: int) -> np.ndarray:
    """The step after each kept step, or before it for the episode's last state (same order as ``steps``)."""
    return np.where(steps < length, steps + 1, steps - 1)


def _expert_actions(env: KitchenPixelEnv, seed: int, noise: float) -> tuple[np.ndarray, bool]:
    """The expert's actions from ``env.reset(seed=seed)`` until success or the horizon (state only)."""
    env.shift = None
    env.reset(seed=seed)
    # seeded as in data.demos.rollout_expert; the original expert, as the committed gate figures were made
    expert = make_expert(env, noise=noise, seed=seed, version=ORIGINAL_EXPERT)
    actions, success = [], False
    for _ in range(env.horizon):
        action = expert.act()
        _, _, terminated, truncated, info = env.step(action)
        actions.append(action)
        success = bool(info["success"])
        if terminated or truncated:
            break
    return np.stack(actions), success


def _replay(env: KitchenPixelEnv, seed: int, actions: np.ndarray, steps: np.ndarray, shift: str | None,
            geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb, mask, qpos) at ``steps`` of the episode ``actions`` replay from ``reset(seed)`` under ``shift``.
    Frames are rendered right after the step, as ``KitchenPixelEnv`` renders its observations."""
    env.shift = shift
    env.reset(seed=seed)
    rgb, mask, qpos = [], [], []
    for t in range(int(steps[-1]) + 1):
        if t > 0:
            env.step(actions[t - 1])
        if t in steps:
            rgb.append(env.renderer.rgb(env.data))
            mask.append(env.renderer.mask(env.data, geoms))
            qpos.append(env.data.qpos.copy())
    env.shift = None
    return np.stack(rgb), np.stack(mask), np.stack(qpos)


def _replay_at(env: KitchenPixelEnv, seed: int, actions: np.ndarray, steps: np.ndarray, shift: str | None,
               geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_replay` at ``steps`` in the given order (duplicates and any order allowed): one replay."""
    uniq = np.unique(steps)
    at = np.searchsorted(uniq, steps)
    return tuple(a[at] for a in _replay(env, seed, actions, uniq, shift, geoms))


def episode_views(env: KitchenPixelEnv, seed: int, cfg: ViewsConfig,
                  scene_envs: dict[str, KitchenPixelEnv] | None = None) -> Views:
    """The expert episode of ``seed`` and its kept states under no shift and every shift of ``cfg``; and in every
    scene of ``scene_envs`` (scene name -> an env of the same task in that scene)."""
    actions, success = _expert_actions(env, seed, cfg.noise)
    steps = kept_steps(len(actions), cfg.frames)
    geoms = object_geom_ids(env.model, env.task.object_bodies)
    views = Views(env.task.slug, seed, len(actions), success, steps)
    # the kept states and (step_reference) their neighbouring steps, canonical, from one replay
    canon_steps = np.concatenate([steps, neighbour_steps(steps, len(actions))]) if cfg.step_reference else steps
    rgb, mask, qpos = _replay_at(env, seed, actions, canon_steps, None, geoms)
    k = len(steps)
    views.rgb[CANON], views.mask[CANON], qpos0 = rgb[:k], mask[:k], qpos[:k]
    if cfg.step_reference:
        views.rgb[NEXT], views.mask[NEXT] = rgb[k:], mask[k:]
    for shift in cfg.shifts:
        views.rgb[shift], views.mask[shift], qpos = _replay(env, seed, actions, steps, shift, geoms)
        if not np.array_equal(qpos, qpos0):  # the premise: the same state, only its picture differs
            raise RuntimeError(f"{shift} changed the simulator state of {env.task.slug} seed {seed}")
    if cfg.roll:  # a control without rendering: the canonical frame (and mask) moved sideways, wrapping around
        label = roll_label(cfg.roll)
        views.rgb[label], views.mask[label] = (np.roll(a, cfg.roll, axis=2) for a in
                                               (views.rgb[CANON], views.mask[CANON]))
    for scene, other in (scene_envs or {}).items():
        label = scene_label(scene)
        views.rgb[label], views.mask[label], qpos = _replay(other, seed, actions, steps, None, geoms)
        if not np.array_equal(qpos, qpos0):
            raise RuntimeError(f"scene {scene} changed the simulator state of {env.task.slug} seed {seed}")
    return views


def collect_views(cfg: ViewsConfig) -> list[Views]:
    """Every (task, seed) episode's views (one env per task, closed after it)."""
    out = []
    for task in cfg.tasks:
        # No observation rendering while stepping: only the kept states are rendered (``_replay``).
        make = lambda scene: KitchenPixelEnv(  # noqa: E731
            task, image_size=cfg.image_size, render_observations=False, scene=scene,
            randomization=ResetRandomization.with_mount_shift(cfg.mount_shift))
        env, scene_envs = make(cfg.scene), {}
        try:
            for scene in cfg.scenes:  # one at a time, so a failing one leaves the others closed below
                scene_envs[scene] = make(scene)
            out += [episode_views(env, seed, cfg, scene_envs) for seed in cfg.seeds]
        finally:
            for e in (env, *scene_envs.values()):
                e.close()
    return out
