"""The nested specs of a run: each part of the settings that one stage of the pipeline reads, and nothing more.

``KitchenRunConfig`` is the flat view (one field per command-line option, declared once with ``setting``); its
``specs()`` is the one resolver that splits it into a ``RunSpecs``: ``encoder`` (``encoder_source.EncoderChoice``),
``env`` (``EnvSpec``: rendering and reset randomisation), ``demos`` (``DemoSpec``), ``training``
(``TrainingSpec``: LIV head + BC), ``evaluation`` (``EvalSpec``: validation, test and shifted test episodes) and
``folders`` (``Folders``). ``identity.resolve_run`` holds them (``ResolvedRun.specs``, device resolved), and the
pipeline's functions take the spec they need: ``Session`` the env, demos, evaluation and folders,
``training.train_policy`` the training spec, the units the evaluation spec. ``rclip-bench plan`` shares the
encoder, env, demos and folders parts (``PlanConfig.encoder_choice()`` / ``env_spec()`` / ``demo_spec()`` /
``folders()``), so planning's LIV head reads the same specs as kitchen's (``planning.heads``).

Nothing here imports torch or MuJoCo: the configs below are built on first use.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rclip_policy.data.demo_shift import DemoShift
from rclip_policy.data.views import DemoAugment
from rclip_policy.envs.scenes import DEFAULT_SCENE
from rclip_policy.envs.tasks import DEFAULT_MOUNT_SHIFT
from rclip_policy.pipeline.encoder_source import EncoderChoice

if TYPE_CHECKING:
    from rclip_policy.data.demos import DemoConfig
    from rclip_policy.envs.kitchen import ResetRandomization

__all__ = ["EnvSpec", "DemoSpec", "TrainingSpec", "EvalSpec", "Folders", "RunSpecs"]


@dataclass(frozen=True)
class EnvSpec:
    """How the kitchen is rendered and reset: demos, validation and test episodes alike.

    Attributes:
        image_size: rendered frame size in pixels.
        camera: camera name (``envs.render.CAMERAS``).
        mount_shift: reset shift of the robot's mount, +- metres.
        scene: the scene version drawn (``envs.scenes``; the same physics in every one).
    """

    image_size: int = 128
    camera: str = "default"
    mount_shift: float = DEFAULT_MOUNT_SHIFT
    scene: str = DEFAULT_SCENE

    def randomization(self) -> ResetRandomization:
        """The reset randomisation of these envs (the default joint noise and this mount shift)."""
        from rclip_policy.envs.kitchen import ResetRandomization  # noqa: PLC0415 - MuJoCo

        return ResetRandomization.with_mount_shift(self.mount_shift)


@dataclass(frozen=True)
class DemoSpec:
    """The scripted-expert demonstrations a run trains on, per task.

    Attributes:
        env: the envs they are rendered in.
        demos: successful demonstrations per task.
        noise: std of the expert's Gaussian action noise.
        expert: the scripted expert's version (``experts.versions``; kitchen's default is its ``--expert``, v2;
            "v1", the original, here and for planning).
    """

    env: EnvSpec = EnvSpec()
    demos: int = 25
    noise: float = 0.1
    expert: str = "v1"

    def config(self, task: str) -> DemoConfig:
        """The ``data.demos.DemoConfig`` of ``task`` (what ``collect_demos`` collects or finds)."""
        from rclip_policy.data.demos import DemoConfig  # noqa: PLC0415 - MuJoCo

        return DemoConfig(task, episodes=self.demos, noise=self.noise, image_size=self.env.image_size,
                          camera=self.env.camera, mount_shift=self.env.mount_shift, expert=self.expert,
                          scene=self.env.scene)


@dataclass(frozen=True)
class TrainingSpec:
    """What is trained on the demo features: the LIV head, then BC.

    Attributes:
        head: LIV head kind (``mlp``, ``linear``, ``identity``).
        liv_steps: LIV-head optimiser steps.
        steps: BC gradient steps.
        eval_every: BC steps between validation evaluations.
        bc_hidden: BC MLP hidden widths.
        augment: the augmented views of the demo frames trained on (``data.views.DemoAugment``; the default: none).
        bc_noise: BC's Gaussian feature noise, in training-std units (``BCConfig.input_noise``; 0: none).
        bc_norm: BC's input normalisation, ``dim`` or ``block`` (``BCConfig.normalise``).
        demo_shift: the randomised renders of the demos trained on (``data.demo_shift.DemoShift``; default: none).
    """

    head: str = "mlp"
    liv_steps: int = 500
    steps: int = 20_000
    eval_every: int = 10_000
    bc_hidden: tuple[int, ...] = (256, 256)
    augment: DemoAugment = DemoAugment()
    bc_noise: float = 0.0
    demo_shift: DemoShift = DemoShift()
    bc_norm: str = "dim"

    def head_config(self, seed: int = 0) -> Any:
        """The ``baselines.heads.LIVHeadConfig`` the head is trained with."""
        from rclip_policy.baselines.heads import LIVHeadConfig  # noqa: PLC0415 - torch

        return LIVHeadConfig(kind=self.head, steps=self.liv_steps, seed=seed)

    def bc_config(self, seed: int = 0) -> Any:
        """The ``baselines.bc.BCConfig`` of the BC policy."""
        from rclip_policy.baselines.bc import BCConfig  # noqa: PLC0415 - torch

        return BCConfig(steps=self.steps, eval_every=self.eval_every, seed=seed, hidden=self.bc_hidden,
                        input_noise=self.bc_noise, normalise=self.bc_norm)


@dataclass(frozen=True)
class EvalSpec:
    """The validation, test and shifted test episodes of a run.

    Attributes:
        episodes: test episodes per task and checkpoint.
        val_episodes: validation episodes per periodic evaluation.
        horizon: episode length override (None: the task's).
        eval_envs: envs per task stepped in lock-step.
        eval_workers: processes for demos and episodes (0: one per usable core).
        video: save a video of the first test episode of the best checkpoint.
        shifts: shift-set labels the saved policies are re-tested under after training (``--eval-shift``).
        shift_episodes: test episodes per shift set (0: ``episodes``).
        shift_checkpoint: ``best``, ``final`` or ``both``.
    """

    episodes: int = 20
    val_episodes: int = 5
    horizon: int | None = None
    eval_envs: int = 1
    eval_workers: int = 0
    video: bool = False
    shifts: tuple[str, ...] = ()
    shift_episodes: int = 0
    shift_checkpoint: str = "both"

    @property
    def shift_test_episodes(self) -> int:
        """Test episodes per shift set: ``shift_episodes``, or ``episodes`` when it is 0."""
        return self.shift_episodes or self.episodes


@dataclass(frozen=True)
class Folders:
    """Where a run reads and writes: records (and videos) under ``out``, demos, encoded demo features."""

    out: Path = Path("runs")
    data_dir: Path = Path("data/demos")
    cache_dir: Path = Path("cache")

    @property
    def records(self) -> Path:
        return self.out / "records"

    def absolute(self) -> Folders:
        """These folders made absolute: a Ray worker may run elsewhere (another cwd, another node). Folders are not
        part of a run id."""
        return Folders(self.out.resolve(), self.data_dir.resolve(), self.cache_dir.resolve())


@dataclass(frozen=True)
class RunSpecs:
    """A run's settings as nested specs (``KitchenRunConfig.specs()``); ``device`` and ``threads`` are shared by
    every stage."""

    encoder: EncoderChoice
    env: EnvSpec
    demos: DemoSpec
    training: TrainingSpec
    evaluation: EvalSpec
    folders: Folders
    device: str = "cpu"
    threads: int = 1
