"""The pixel kitchen environment: one FrankaKitchen task with RGB frames, object masks and proprioception.

``KitchenPixelEnv`` drives gymnasium-robotics' Franka robot inside the kitchen model (``KitchenEnv.robot_env``)
and adds what the benchmark needs and the stock env lacks: offscreen pixels from a chosen camera, the binary
mask of the task's object from segmentation rendering, our own task registry (incl. "open left door", which the
env does not have), and seeded reset randomisation (the stock reset is the same for every seed).
"""

from __future__ import annotations

import contextlib
import io
import sys
from dataclasses import dataclass
from typing import Any

from rclip_policy import gl  # noqa: F401  - sets MUJOCO_GL before mujoco is imported

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from rclip_policy.envs.meshes import install_model, scene_model
from rclip_policy.envs.render import FreeCamera, SceneRenderer, VisualGeom, object_geom_ids, resolve_camera
from rclip_policy.envs.scenes import DEFAULT_SCENE, SceneVersion, get_scene
from rclip_policy.envs.shifts import ShiftScene, ShiftSet, VisualSnapshot, as_shift_set
from rclip_policy.envs.tasks import DEFAULT_MOUNT_SHIFT, TaskSpec, get_task

__all__ = ["ResetRandomization", "KitchenPixelEnv", "make_kitchen_env", "ROBOT_MOUNT_BODY", "DEFAULT_MOUNT_SHIFT"]

ROBOT_MOUNT_BODY = 1  # the unnamed body (pos 0, 0, 1.8) that carries panda0_link0


@dataclass(frozen=True)
class ResetRandomization:
    """Seeded reset perturbations (R3M randomised both the robot joints and the kitchen's placement).

    Attributes:
        joint_noise: half-width (rad) of the uniform noise added to each of the 7 arm joints at reset.
        mount_xy: half-width (m) of the uniform x/y shift of the robot's mount, i.e. of the kitchen's placement
            relative to the robot (the camera stays attached to the kitchen).
    """

    joint_noise: float = 0.1
    mount_xy: float = DEFAULT_MOUNT_SHIFT

    @classmethod
    def with_mount_shift(cls, mount_xy: float) -> "ResetRandomization":
        """The default joint noise with a mount shift of +-``mount_xy`` m (``--mount-shift``)."""
        if not mount_xy >= 0:
            raise ValueError(f"mount shift must be >= 0 m, got {mount_xy}")
        return cls(cls.joint_noise, float(mount_xy))

    @classmethod
    def off(cls) -> "ResetRandomization":
        return cls(0.0, 0.0)


def _import_kitchen_env() -> Any:
    """gymnasium-robotics' KitchenEnv class. Its package prints a notice about the AdroitHand envs' rewards (envs
    we never use) to stderr on first import, which lands in the middle of the demos progress bar: drop that one
    notice, pass anything else through."""
    buf = io.StringIO()
    with contextlib.redirect_stderr(buf):
        from gymnasium_robotics.envs.franka_kitchen.kitchen_env import KitchenEnv  # noqa: PLC0415
    rest = [line for line in buf.getvalue().splitlines(keepends=True) if "AdroitHand" not in line]
    sys.stderr.write("".join(rest))
    return KitchenEnv


def _kitchen_robot(env_key: str | None, scene: str | SceneVersion = DEFAULT_SCENE) -> Any:
    """The gymnasium-robotics kitchen env (gives us the kitchen model and the Franka servo logic), drawing
    ``scene`` (``envs.scenes``; another version's model replaces the loaded one: the same physics)."""
    KitchenEnv = _import_kitchen_env()  # noqa: N806 - a class

    tasks = [env_key] if env_key is not None else ["microwave"]  # left door: the env's key is irrelevant to us
    kitchen = KitchenEnv(tasks_to_complete=tasks, terminate_on_tasks_completed=False)
    model = scene_model(scene)
    if model is not None:
        install_model(kitchen, model)
    return kitchen


class KitchenPixelEnv(gym.Env):
    """One kitchen task with observations ``Dict(pixels, mask, proprio)``.

    - ``pixels``: (H, W, 3) uint8 frame from ``camera``; ``mask``: (H, W) uint8 {0,1} of the task's object;
      ``proprio``: (9,) float32 robot joint positions (7 arm + 2 fingers, with the env's observation noise).
    - reward 1.0 on the step the task succeeds; the episode terminates there; truncation at ``horizon``.
    - ``info``: ``success`` (bool), ``distance`` (to the goal), ``task``, ``instruction``.
    - ``shift``: an evaluation-time distribution shift (``envs.shifts``: a ``ShiftSet``, its text such as
      ``"camera=0.05,light=0.5"``, or None), applied at every reset with draws seeded by the reset seed (an unseeded
      reset uses the previous one's + 1) and never from ``np_random``: the arm / mount reset equals the canonical
      episode's of the same seed. The model's visual fields are restored at every reset.

    The offscreen renderer (``renderer``, one GL context: ~0.7 s to make on llvmpipe) is made on first use, so a
    state-only env (``render_observations=False``: expert scoring, proprio rollouts, planning) that never draws
    never pays for it.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(
        self,
        task: str | TaskSpec,
        image_size: int = 128,
        camera: str | FreeCamera = "default",
        randomization: ResetRandomization = ResetRandomization(),
        horizon: int | None = None,
        render_mode: str | None = "rgb_array",
        render_observations: bool = True,
        render_mask: bool = True,
        shift: ShiftSet | str | None = None,
        scene: str | SceneVersion = DEFAULT_SCENE,
    ) -> None:
        self.scene = get_scene(scene)  # an unknown name fails here, listing the valid ones
        self.task = task if isinstance(task, TaskSpec) else get_task(task)
        self.instruction = self.task.instruction
        self.image_size = int(image_size)
        self.randomization = randomization
        self.horizon = int(horizon or self.task.horizon)
        self.render_mode = render_mode
        # False: pixels and mask stay zero (state-only rollouts: expert scoring, raw step-rate benchmarks).
        self.render_observations = bool(render_observations)
        # False: the mask stays zero (saves the segmentation pass, ~20 of a ~50 ms step, for mask-free encoders).
        self.render_mask = bool(render_mask)
        self._kitchen = _kitchen_robot(self.task.env_key, self.scene)
        self._robot = self._kitchen.robot_env
        self.model: mujoco.MjModel = self._robot.model
        self.data: mujoco.MjData = self._robot.data
        self._mount_pos0 = self.model.body_pos[ROBOT_MOUNT_BODY].copy()
        self._init_qpos = np.array(self._robot.init_qpos, dtype=np.float64)
        self._geoms = object_geom_ids(self.model, self.task.object_bodies)
        self.shift = shift  # parsed by the setter
        self._camera = resolve_camera(camera)  # an unknown name fails here, not at the first frame
        # What the renderer draws from (this episode's camera and decorations); handed to it when it is made.
        self._view_camera: FreeCamera | str = self._camera
        self._decorations: list[VisualGeom] = []
        self._renderer: SceneRenderer | None = None
        self._visuals = VisualSnapshot(self.model)
        self._shift_seed: int | None = None
        s = self.image_size
        # Joint ranges widened by 0.1 rad/m: observation noise, and the reset finger qpos lies outside 0..0.04.
        prop_lo = (self.model.jnt_range[:9, 0] - 0.1).astype(np.float32)
        prop_hi = (self.model.jnt_range[:9, 1] + 0.1).astype(np.float32)
        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Box(0, 255, (s, s, 3), np.uint8),
                "mask": spaces.Box(0, 1, (s, s), np.uint8),
                "proprio": spaces.Box(prop_lo, prop_hi, (9,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (9,), np.float32)
        self._t = 0
        self._proprio = np.zeros(9, np.float32)

    # -- gymnasium API -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # The robot env owns the observation-noise RNG; derive its seed from ours so one seed fixes everything.
        self._robot.reset(seed=int(self.np_random.integers(2**31 - 1)))
        if seed is not None:
            self._shift_seed = seed
        else:  # unseeded: the shift's draws move on with the episode
            self._shift_seed = 0 if self._shift_seed is None else self._shift_seed + 1
        self._robot.set_state(self._shifted(self._randomize()), np.zeros(self.model.nv))
        self._t = 0
        self._proprio = self._robot._get_obs()[:9].astype(np.float32)  # also resets the servo's reference
        return self._observe(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        robot_obs, *_ = self._robot.step(action)
        self._proprio = robot_obs[:9].astype(np.float32)
        self._t += 1
        success = self.task.is_success(self.data.qpos)
        truncated = self._t >= self.horizon and not success
        return self._observe(), float(success), success, truncated, self._info(success)

    def render(self) -> np.ndarray:
        return self.renderer.rgb(self.data)

    @property
    def renderer(self) -> SceneRenderer:
        """The offscreen renderer of this env's model, made on first use, set to the episode's camera."""
        if self._renderer is None:
            self._renderer = SceneRenderer(self.model, self.image_size, self.image_size, self._view_camera)
            self._renderer.decorations = self._decorations
        return self._renderer

    @property
    def shift(self) -> ShiftSet | None:
        """The shift applied from the next reset on (set a ``ShiftSet``, its text, or None)."""
        return self._shift

    @shift.setter
    def shift(self, value: ShiftSet | str | None) -> None:
        self._shift = as_shift_set(value)

    @property
    def mount_offset(self) -> np.ndarray:
        """(2,) this episode's random x/y shift of the robot's mount (m), without the task's fixed offset."""
        pos = self.model.body_pos[ROBOT_MOUNT_BODY, :2] - self._mount_pos0[:2] - np.asarray(self.task.robot_offset)
        return pos.copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        self._robot.close()

    # -- helpers -------------------------------------------------------------------------------------------
    def _randomize(self) -> np.ndarray:
        """The episode's reset qpos (arm noise) and mount shift, drawn from ``np_random``."""
        rng, r = self.np_random, self.randomization
        qpos = self._init_qpos.copy()
        qpos[:7] += rng.uniform(-r.joint_noise, r.joint_noise, 7)
        lo, hi = self.model.jnt_range[:7, 0], self.model.jnt_range[:7, 1]
        qpos[:7] = np.clip(qpos[:7], lo, hi)
        self.model.body_pos[ROBOT_MOUNT_BODY] = self._mount_pos0
        self.model.body_pos[ROBOT_MOUNT_BODY, :2] += np.asarray(self.task.robot_offset)
        self.model.body_pos[ROBOT_MOUNT_BODY, :2] += rng.uniform(-r.mount_xy, r.mount_xy, 2)
        return qpos

    def _shifted(self, qpos: np.ndarray) -> np.ndarray:
        """Restore the canonical visuals and camera, then apply the shift (its own RNG) to them and ``qpos``."""
        self._visuals.restore(self.model)
        cam = self._camera if isinstance(self._camera, FreeCamera) else None
        scene = ShiftScene(self.model, qpos, cam)
        if self.shift is not None:
            self.shift.apply(scene, int(self._shift_seed))
        self._view_camera = scene.camera if scene.camera is not None else self._camera
        self._decorations = scene.decorations
        if self._renderer is not None:
            self._renderer.set_camera(self._view_camera)
            self._renderer.decorations = self._decorations
        return scene.qpos

    def _observe(self) -> dict[str, np.ndarray]:
        if not self.render_observations:
            s = self.image_size
            return {"pixels": np.zeros((s, s, 3), np.uint8), "mask": np.zeros((s, s), np.uint8), "proprio": self._proprio.copy()}
        s = self.image_size
        rgb, mask = self.renderer.observe(self.data, self._geoms if self.render_mask else None)
        return {"pixels": rgb, "mask": mask if mask is not None else np.zeros((s, s), np.uint8),
                "proprio": self._proprio.copy()}

    def _info(self, success: bool = False) -> dict[str, Any]:
        return {
            "success": bool(success),
            "distance": self.task.distance(self.data.qpos),
            "task": self.task.slug,
            "instruction": self.instruction,
        }


def make_kitchen_env(task: str, image_size: int = 128, camera: str | FreeCamera = "default", **kwargs: Any) -> KitchenPixelEnv:
    """Build the pixel env of one benchmark task (see ``KitchenPixelEnv`` for the keyword arguments)."""
    return KitchenPixelEnv(task, image_size=image_size, camera=camera, **kwargs)
