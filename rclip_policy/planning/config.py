"""``PlanConfig``: the settings of one ``rclip-bench plan`` invocation, their defaults and their checks.

Budget defaults: VIP-like (VIP's released MPPI config plans 12 steps ahead, 1 iteration, inside a 50-step episode)
with 16 sampled sequences instead of VIP's 32, so that one episode fits the 2-minute aim on these 2 shared CPU
cores (32 samples took ~170 s an episode with Robotic-CLIP). LIV's published budget (128 sequences, 1 iteration,
horizon 50) is ``--samples 128 --horizon 50`` (``PUBLISHED_BUDGET``). docs/planning.md gives the costs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rclip_policy.envs.tasks import DEFAULT_MOUNT_SHIFT
from rclip_policy.envs.tasks import get_task
from rclip_policy.pipeline.encoder_source import EncoderChoice
from rclip_policy.pipeline.specs import DemoSpec, EnvSpec, Folders
from rclip_policy.common.rows import PLAN_CEILING, PLAN_FLOOR
from rclip_policy.planning.mppi import MPPIParams
from rclip_policy.planning.specs import EpisodeSpec, PlanSpecs, RewardSpec
from rclip_policy.planning.warmstart import check_warm_start

__all__ = ["PlanConfig", "HEADS", "REWARDS", "PUBLISHED_BUDGET", "check_plan_config",
           "row_label"]

HEADS = ("identity", "liv")  # raw frozen features ("pre-trained"), or the LIV head trained on the task's demos
REWARDS = ("liv", "oracle", "none")  # none: the warm start alone (the floor row)
PUBLISHED_BUDGET = {"samples": 128, "iterations": 1, "horizon": 50}  # LIV Table 10


@dataclass
class PlanConfig:
    """One planning invocation: one row (encoder + head, or oracle, or warm start) on some tasks and seeds.

    Flat, one field per ``rclip-bench plan`` option; ``specs()`` splits it into the nested specs the planning
    layers read (``planning.specs``), the parts it shares with ``rclip-bench kitchen`` as kitchen's own
    (``pipeline.specs``). ``planning.identity.resolve_plan`` validates and resolves it once.

    Attributes:
        encoder: encoder name (``rclip-bench encoders``); ignored for ``reward`` oracle / none.
        tasks: task slugs.
        seeds: planner seeds (one record per task and seed): MPPI's sampling noise and, with ``head='liv'``, the
            head's initialisation and sampling.
        episodes: planned test episodes per task and seed (reset seeds ``common.seeds.eval_seeds``, as BC's).
        samples: action sequences sampled per MPPI iteration (default 16; VIP 32; LIV 128).
        horizon: planning horizon in env steps (VIP 12; LIV 50, which LIV may have meant as the episode length).
        iterations: MPPI iterations per executed step (VIP and LIV: 1).
        episode_length: executed env steps per episode (LIV / VIP: 50; the task's own horizon is 120-180).
        temperature: trajopt's ``kappa``: sample weights are ``exp(kappa * (R - max R))`` (trajopt default 5).
        noise_std: std of the Gaussian perturbation before filtering (trajopt's sigma, 1.0 per action dim).
        smoothing: trajopt's filter (beta_0, beta_1, beta_2): ``eps_t = b0 eps_t + b1 eps_t-1 + b2 eps_t-2``
            (default 0.25, 0.8, 0.0), i.e. temporally correlated, smooth perturbations.
        head: ``identity`` (raw frozen features: "pre-trained") or ``liv`` (the kitchen pipeline's mlp LIV head
            trained on the task's demos: "LIV fine-tuned").
        reward: ``liv`` (LIV potential towards the instruction), ``oracle`` (negative distance of the task's joints
            to their goal, from simulator state: the ceiling) or ``none`` (warm start only, no planning: the floor).
        gamma: LIV discount: the potential is ``cos / (1 - gamma)`` (the oracle's distance is scaled alike).
        warm_start: use the open-loop warm start as the initial mean (False: zero actions).
        warm_start_kind: which warm start (``planning.warmstart.WARM_STARTS``): ``approach`` (default: the expert's
            first phase, 10-16 cm in front of the object) or ``reach`` (its first two phases: up to the contact
            position, before the grasp / push / sweep / pinch).
        demos, noise, liv_steps: the head's demonstrations per task, their action noise, its optimiser steps (as
            ``rclip-bench kitchen``'s defaults).
        image_size, camera, mount_shift: rendering and reset randomisation (as BC's test episodes).
        expert: the scripted expert's version of the head's demonstrations (``experts.versions``): "v1", the
            version of the committed planning table (part of the run id only when another one is asked for).
        weights: encoder weight source override.
        device: torch device of the encoder and head.
        out, data_dir, cache_dir: records under OUT/records, demos, encoded demo features.
        threads: torch threads while the run lasts (not part of the run id).
    """

    encoder: str = "robotic"
    tasks: tuple[str, ...] = ("open_microwave",)
    seeds: tuple[int, ...] = (0,)
    episodes: int = 3
    samples: int = 16
    horizon: int = 12
    iterations: int = 1
    episode_length: int = 50
    temperature: float = 5.0
    noise_std: float = 1.0
    smoothing: tuple[float, float, float] = (0.25, 0.8, 0.0)
    head: str = "identity"
    reward: str = "liv"
    gamma: float = 0.98
    warm_start: bool = True
    warm_start_kind: str = "approach"
    demos: int = 25
    noise: float = 0.1
    liv_steps: int = 500
    image_size: int = 128
    camera: str = "default"
    mount_shift: float = DEFAULT_MOUNT_SHIFT
    expert: str = "v1"
    weights: str | None = None
    device: str = "cpu"
    out: Path = field(default=Path("runs"))
    data_dir: Path = field(default=Path("data/demos"))
    cache_dir: Path = field(default=Path("cache"))
    threads: int = 1

    def specs(self) -> PlanSpecs:
        """These settings as the nested specs the planning layers read (``planning.specs``): the one place that
        maps the flat fields onto them (the shared parts are kitchen's ``EncoderChoice``, ``EnvSpec``,
        ``DemoSpec`` and ``Folders``)."""
        env = EnvSpec(self.image_size, self.camera, self.mount_shift)
        return PlanSpecs(
            encoder=EncoderChoice(self.encoder, weights=self.weights, device=self.device), env=env,
            demos=DemoSpec(env, self.demos, self.noise, self.expert),
            folders=Folders(self.out, self.data_dir, self.cache_dir),
            episodes=EpisodeSpec(self.episodes, self.episode_length, self.warm_start, self.warm_start_kind),
            reward=RewardSpec(self.reward, self.head, self.gamma, self.liv_steps),
            mppi=MPPIParams(self.samples, self.horizon, self.iterations, self.temperature, self.noise_std,
                            self.smoothing),
            device=self.device, threads=self.threads)

    def __post_init__(self) -> None:
        self.tasks = (self.tasks,) if isinstance(self.tasks, str) else tuple(self.tasks)
        self.seeds = tuple(int(s) for s in self.seeds)
        self.smoothing = tuple(float(b) for b in self.smoothing)  # type: ignore[assignment]
        self.out, self.data_dir, self.cache_dir = Path(self.out), Path(self.data_dir), Path(self.cache_dir)


_POSITIVE = ("episodes", "samples", "horizon", "iterations", "episode_length", "demos", "image_size", "threads")


def check_plan_config(cfg: PlanConfig) -> list[str]:
    """Checks that need neither torch nor an encoder; returns the task slugs. ``ValueError`` / ``UnknownNameError``
    saying what is wrong and what to pass instead."""
    tasks = [get_task(t).slug for t in cfg.tasks]
    if not tasks:
        raise ValueError("no tasks given")
    if not cfg.seeds:
        raise ValueError("seeds must not be empty")
    for name in _POSITIVE:
        if not getattr(cfg, name) >= 1:
            raise ValueError(f"{name} must be >= 1, got {getattr(cfg, name)}")
    if cfg.horizon > cfg.episode_length:
        raise ValueError(f"planning horizon {cfg.horizon} is longer than the episode ({cfg.episode_length} steps); "
                         f"pass --horizon <= {cfg.episode_length} or a longer --episode-length")
    if cfg.head not in HEADS:
        raise ValueError(f"unknown head {cfg.head!r}; valid heads: {', '.join(HEADS)}")
    if cfg.reward not in REWARDS:
        raise ValueError(f"unknown reward {cfg.reward!r}; valid rewards: {', '.join(REWARDS)}")
    if not (cfg.temperature > 0 and cfg.noise_std >= 0 and 0 < cfg.gamma < 1):
        raise ValueError(f"need temperature > 0, noise_std >= 0 and 0 < gamma < 1; got {cfg.temperature}, "
                         f"{cfg.noise_std}, {cfg.gamma}")
    check_warm_start(cfg.warm_start_kind)
    if len(cfg.smoothing) != 3:
        raise ValueError(f"smoothing needs three filter coefficients (beta_0, beta_1, beta_2), got {cfg.smoothing}")
    return tasks


def row_label(reward: RewardSpec, encoder_label: str) -> str:
    """The table row (the records' ``encoder`` field) of a row's ``reward`` spec: ``robotic (pre-trained)``,
    ``robotic (LIV fine-tuned)``, ``oracle`` or ``warm-start``."""
    if reward.reward == "oracle":
        return PLAN_CEILING
    if reward.reward == "none":
        return PLAN_FLOOR
    return f"{encoder_label} ({'pre-trained' if reward.head == 'identity' else 'LIV fine-tuned'})"
