"""Action clips for the Robotic-CLIP stage: scripted-expert rollouts under appearance randomisation, camera jitter
and action noise, rendered at a few evenly spaced frames, with the acted-on object's mask per frame.

Every clip is stored forward (the expert's own direction, e.g. "open microwave"); the training stream also uses
it time-reversed with the opposite verb ("close microwave"), which gives both directions of each action.
Besides the five benchmark tasks there is "open right door" (the env's own hinge-cabinet task).

Overlap with the policy benchmark, stated plainly: same simulator, same kitchen, same objects and the same
scripted experts; what differs is the seeds (clips use ``CLIP_SEED_OFFSET`` + i, demonstrations 0.., evaluation
1,000,000..), the appearance randomisation and camera jitter, and that clips keep only a few frames.
``exclude`` leaves a task's object out entirely, for a zero-shot check.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from rclip_policy import gl  # noqa: F401

import mujoco
import numpy as np

from rclip_policy.common.seeds import CLIP_SEED_OFFSET
from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.envs.render import CAMERAS, SceneRenderer, object_geom_ids
from rclip_policy.envs.tasks import TaskSpec, get_task, pretraining_tasks
from rclip_policy.experts.scripted import make_expert
from rclip_policy.experts.versions import ORIGINAL_EXPERT
from rclip_policy.pretrain.scenes import SceneRecipe, appearance_originals, randomize_appearance

__all__ = ["ActionSpec", "ACTIONS", "pretraining_actions", "ClipRecipe", "CLIP_SEED_OFFSET", "clip_shard_maker", "all_instructions"]


@dataclass(frozen=True)
class ActionSpec:
    """An action with its forward and time-reversed instruction."""

    task: TaskSpec
    forward: str
    reverse: str


def pretraining_actions() -> tuple[ActionSpec, ...]:
    """The registry's clip actions now: each pretraining task's instruction forward, ``reverse_instruction``
    backward (``envs.tasks.pretraining_tasks``)."""
    tasks = [get_task(s) for s in pretraining_tasks()]
    return tuple(ActionSpec(t, t.instruction, t.reverse_instruction) for t in tasks)  # type: ignore[arg-type]


# A clip's action index points into this tuple: fixed at import, so the shards of a build keep their meaning
# while tasks are registered later.
ACTIONS: tuple[ActionSpec, ...] = pretraining_actions()


def all_instructions() -> list[str]:
    """Every action x object instruction (both directions): the candidate set of the Robotic-CLIP gate."""
    return [s for a in ACTIONS for s in (a.forward, a.reverse)]


@dataclass(frozen=True)
class ClipRecipe:
    """How action clips are made.

    Attributes:
        frames: frames kept per clip (evenly spaced from the first step to the success step).
        noise: expert action-noise std.
        scene: appearance/camera randomisation (its image_size is the clip resolution).
        exclude: task slugs whose clips are left out (zero-shot check).
    """

    frames: int = 8
    noise: float = 0.15
    scene: SceneRecipe = SceneRecipe(arm_noise=0.0)
    exclude: tuple[str, ...] = ()

    def actions(self) -> list[int]:
        return [i for i, a in enumerate(ACTIONS) if a.task.slug not in self.exclude]


class ClipMaker:
    """Rolls out experts and renders the kept frames of each clip."""

    def __init__(self, recipe: ClipRecipe):
        self.recipe = recipe
        self.envs: dict[int, tuple[KitchenPixelEnv, SceneRenderer, np.ndarray, dict]] = {}

    def _env(self, action: int):
        if action not in self.envs:
            task = ACTIONS[action].task
            env = KitchenPixelEnv(task, image_size=16, render_observations=False, horizon=task.horizon,
                                  scene=self.recipe.scene.scene_version)
            size = self.recipe.scene.image_size
            ren = SceneRenderer(env.model, size, size, self.recipe.scene.camera)
            originals = appearance_originals(env.model)
            self.envs[action] = (env, ren, object_geom_ids(env.model, task.object_bodies), originals)
        return self.envs[action]

    def make(self, rng: np.random.Generator, action: int, seed: int) -> dict[str, np.ndarray] | None:
        env, ren, geoms, originals = self._env(action)
        env.reset(seed=seed)
        # the shipped builds' clips were rendered with the original expert: a rebuild must render the same
        expert = make_expert(env, noise=self.recipe.noise, seed=seed, version=ORIGINAL_EXPERT)
        qpos = [env.data.qpos.copy()]
        for _ in range(env.horizon):
            _, _, terminated, truncated, _ = env.step(expert.act())
            qpos.append(env.data.qpos.copy())
            if terminated or truncated:
                break
        if not terminated:
            return None
        randomize_appearance(env.model, originals, rng, self.recipe.scene)
        cam = CAMERAS[self.recipe.scene.camera]
        if not isinstance(cam, str) and not self.recipe.scene.canonical:
            ren.set_camera(cam.jittered(rng, self.recipe.scene.camera_jitter))
        keep = np.linspace(0, len(qpos) - 1, self.recipe.frames).round().astype(int)
        rgb, mask = [], []
        for t in keep:
            env.data.qpos[:] = qpos[t]
            mujoco.mj_forward(env.model, env.data)
            rgb.append(ren.rgb(env.data))
            mask.append(ren.mask(env.data, geoms))
        return {"rgb": np.stack(rgb), "mask": np.stack(mask), "action": np.int64(action), "seed": np.int64(seed), "length": np.int64(len(qpos) - 1)}


def clip_shard_maker(recipe: ClipRecipe, per_shard: int, seed_offset: int = CLIP_SEED_OFFSET) -> Callable[[np.random.Generator, int], dict[str, np.ndarray]]:
    """A shard generator for ``cache.build_shards``: ``per_shard`` clips cycling over the recipe's actions."""
    maker: list[ClipMaker] = []
    actions = recipe.actions()

    def make(rng: np.random.Generator, index: int) -> dict[str, np.ndarray]:
        if not maker:
            maker.append(ClipMaker(recipe))
        clips = []
        for j in range(per_shard):
            n = index * per_shard + j
            clip = maker[0].make(rng, actions[n % len(actions)], seed_offset + n)
            if clip is not None:  # a failed expert rollout is dropped (rare: experts succeed ~100%)
                clips.append(clip)
        return {k: np.stack([c[k] for c in clips]) for k in clips[0]}

    return make
