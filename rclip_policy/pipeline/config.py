"""``KitchenRunConfig``: the settings of one benchmark invocation, each declared once, and their checks.

Every field is declared with ``setting(default, help, ...)``: its help text, lower bound and command-line form
live next to it, and ``rclip-bench kitchen`` builds its options from them (``settings()``), so adding a field is
one edit here (the CLI, the bounds check and the class docstring follow).

Two checks, cheapest first: ``check_settings`` (bounds, seeds, task names, folders; imports neither torch nor an
encoder) and ``check_config`` (those, then the encoder names resolved once, the head name and the device, which
need torch / the registry; ``validate_config`` is its label-only form).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import MISSING, asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from rclip_policy.common.errors import UnknownNameError
from rclip_policy.common.rows import CEILING
from rclip_policy.data.demo_shift import NO_DEMO_SHIFT, DemoShift, demo_shift_label
from rclip_policy.data.views import NO_AUGMENT, DemoAugment, augment_label
from rclip_policy.envs.scenes import DEFAULT_SCENE, check_scene, scene_names
from rclip_policy.envs.tasks import DEFAULT_MOUNT_SHIFT
from rclip_policy.envs.shifts import format_shift_sets, parse_shift_sets
from rclip_policy.envs.tasks import get_task, task_names
from rclip_policy.experts.versions import DEFAULT_EXPERT, expert_names, get_expert
from rclip_policy.pipeline.encoder_source import EncoderChoice, ResolvedEncoder, resolve_encoder_choice
from rclip_policy.pipeline.specs import DemoSpec, EnvSpec, EvalSpec, Folders, RunSpecs, TrainingSpec

__all__ = ["KitchenRunConfig", "CHECKPOINT_CHOICES", "checkpoint_names", "Setting", "setting", "settings", "ALL_TASKS", "parse_seeds", "parse_widths", "format_ints", "check_settings", "check_config",
           "validate_config",
           "resolve_tasks", "check_device", "resolve_device"]

ALL_TASKS = "all"
AUTO_DEVICE = "auto"
CHECKPOINT_CHOICES = ("best", "final", "both")  # what `evaluate` / --eval-shift re-test
BC_NORM_CHOICES = ("dim", "block")  # baselines.bc.NORMALISATIONS, named here without importing torch
_DEVICE_RE = re.compile(r"^(auto|cpu|mps|cuda(:\d+)?)$")


def checkpoint_names(choice: str, encoder: str | None = None) -> tuple[str, ...]:
    """The checkpoints a ``CHECKPOINT_CHOICES`` value re-tests: ``both`` is best and final; the expert ceiling
    (``encoder``) has one "checkpoint", ``best``, whatever the choice."""
    if choice not in CHECKPOINT_CHOICES:
        raise ValueError(f"unknown checkpoint {choice!r}; valid: {', '.join(CHECKPOINT_CHOICES)}")
    if encoder == CEILING:
        return ("best",)
    return ("best", "final") if choice == "both" else (choice,)


@dataclass(frozen=True)
class Setting:
    """How one ``KitchenRunConfig`` field is documented, bounded and given on the command line.

    Attributes:
        help: what the field means (the ``--help`` text of its option).
        note: background for the docstring only (why this default, what it costs).
        min: smallest allowed value (None: unbounded); None values of optional fields are always allowed.
        cli: whether ``rclip-bench kitchen`` has an option for it (False: the CLI sets it another way).
        parse: command-line text -> value, for fields that are not a plain str / int / float / bool / Path.
        show: value -> command-line text (the inverse of ``parse``; the option's default).
    """

    help: str
    note: str = ""
    min: float | None = None
    cli: bool = True
    parse: Callable[[str], Any] | None = None
    show: Callable[[Any], str] | None = None


def setting(default: Any, help: str, **kw: Any) -> Any:  # noqa: A002 - the word users see
    """A dataclass field with its ``Setting`` (keywords as in ``Setting``)."""
    return field(default=default, metadata={"setting": Setting(help, **kw)})


def format_ints(values: Sequence[int]) -> str:
    """(0, 1, 2) -> '0,1,2'."""
    return ",".join(str(v) for v in values)


def parse_seeds(text: str) -> tuple[int, ...]:
    """'0,1,2' or '0-2' -> (0, 1, 2); ValueError saying what is wrong otherwise."""
    text = text.strip()
    try:
        if "-" in text.lstrip("-"):
            lo, hi = (int(x) for x in text.split("-"))
            if lo > hi:
                raise ValueError(f"seed range {text!r} is reversed; write '{hi}-{lo}'")
            return tuple(range(lo, hi + 1))
        seeds = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError as err:
        if "reversed" in str(err):
            raise
        raise ValueError(f"seeds must look like '0,1,2' or '0-2', got {text!r}") from None
    if not seeds:
        raise ValueError(f"no seeds in {text!r}; give e.g. '0' or '0-2'")
    return seeds


def parse_widths(text: str) -> tuple[int, ...]:
    """'256,256' -> (256, 256); ValueError unless one or more widths >= 1."""
    try:
        out = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        out = ()
    if not out or min(out) < 1:
        raise ValueError(f"layer widths must look like '256,256' (each >= 1), got {text!r}")
    return out


@dataclass
class KitchenRunConfig:
    """One benchmark invocation (one encoder; several tasks and seeds): the flat view of its settings, one field
    per command-line option; ``specs()`` splits it into the nested specs the pipeline reads (``pipeline.specs``).
    The attributes below are generated from the fields' ``setting`` declarations."""

    encoder: str = setting("robotic", "encoder: a name (see `rclip-bench encoders`), timm:<model>[@size], "
                                      "package.module:factory, or proprio / expert",
                           note="``proprio``: BC on proprioception only (the floor row); ``expert``: the scripted "
                                "expert (the ceiling). The Python API also takes an encoder object (anything that "
                                "follows ``rclip_policy.encoders.contract``).")
    text_encoder: str | None = setting(None, "take the instruction features from this encoder's text tower "
                                             "(for image-only encoders, e.g. --text-encoder clip)",
                                       note="part of the run id and of the encoder's label in the tables "
                                            "(``<encoder>+text:<name>``).")
    text: str = setting("encoder", "instruction features: 'encoder' (the encoder's own text tower, or "
                                   "--text-encoder's) or 'onehot' (a one-hot task code, LIV's Table 5 row)",
                        note="one-hot codes and another model's text have no similarity to the image features, so "
                             "LIV's image-text terms are off for them (the record says so).")
    tasks: tuple[str, ...] = setting(("open_microwave",), "task slugs; ('all',) means every task of the registry",
                                     cli=False)  # the CLI's --task sets tasks and multitask together
    multitask: bool = setting(False, "train ONE instruction-conditioned policy over all tasks (LIV's protocol)",
                              note="instead of one policy per task.", cli=False)
    seeds: tuple[int, ...] = setting((0,), "policy seeds: '0,1,2' or '0-2' (one record per task and seed)",
                                     note="BC and LIV-head initialisation and sampling.", parse=parse_seeds,
                                     show=format_ints)
    demos: int = setting(25, "expert demonstrations per task", note="R3M: 25 per view; LIV: 50.", min=1)
    episodes: int = setting(20, "test episodes per task and checkpoint", note="seeds 1_000_000 + i.", min=1)
    val_episodes: int = setting(5, "validation episodes per periodic evaluation (0: none; the final checkpoint "
                                   "is the best)", note="seeds 2_000_000 + i; they select the best checkpoint.",
                                min=0)
    steps: int = setting(20_000, "BC gradient steps (R3M: 20k)", note="~30 s on one CPU core at batch 32.", min=1)
    eval_every: int = setting(10_000, "BC steps between validation evaluations (and at the last step)",
                              note="R3M evaluates every 1000 steps; every 10000 (twice per run) keeps validation "
                                   "rollouts (~8 s per failed episode) affordable.", min=1)
    liv_steps: int = setting(500, "LIV-head optimiser steps (ignored by --head identity)", min=0)
    head: str = setting("mlp", "LIV head: mlp, linear or identity (raw encoder features)")
    camera: str = setting("default", "camera name", note="see ``rclip_policy.envs.render.CAMERAS``.")
    image_size: int = setting(128, "rendered frame size in pixels (the encoder resizes to its input)", min=16)
    noise: float = setting(0.1, "std of the expert's Gaussian action noise in the demonstrations", min=0.0)
    expert: str = setting(DEFAULT_EXPERT, f"scripted expert version of the demonstrations and the ceiling row: "
                                          f"{', '.join(expert_names())} (v1: the original, of every table before "
                                          "issue 30)",
                          note="``rclip_policy.experts.versions``; part of the run id and of the demo datasets' "
                               "names when not v1, so ``--expert v1`` finds the committed records (see "
                               "docs/experts-and-demos.md).")
    mount_shift: float = setting(DEFAULT_MOUNT_SHIFT, "reset shift of the robot's mount, +- metres (demos, "
                                 "validation and test alike)",
                                 note="A blind policy replays the demonstrated motion well at 0.04 (58% with one "
                                      "policy per task); wider shifts make the policy look. Part of the run id "
                                      "when not the default.", min=0.0)
    scene: str = setting(DEFAULT_SCENE, f"scene version the frames are rendered in: {', '.join(scene_names())} "
                                        "(v1: the shipped kitchen, of every table so far; light-arm: the arm's "
                                        "visual meshes at 10% of their faces, a rendered step at ~0.6x; fast: "
                                        "light-arm with coarser round shapes, ~0.4x; the same physics)",
                         note="``rclip_policy.envs.scenes``; part of the run id (encoder rows) and of the demo "
                              "datasets' names when not v1, so features and records of different pixels never mix "
                              "(docs/rendering.md \"Scene versions\").")
    bc_hidden: tuple[int, ...] = setting((256, 256), "BC MLP hidden widths, e.g. '1024,1024' (R3M / LIV: 256,256)",
                                         note="1024-1024 did not fit the five tasks better as one multi-task "
                                              "policy (``benchmarks/bc_fit.py``).", parse=parse_widths,
                                         show=format_ints)
    augment: str = setting(NO_AUGMENT, "augment the demo frames before the frozen encoder (K views per frame, "
                                       "encoded once and cached; BC and the LIV head train on them): 'none', a "
                                       "preset (drq, color) or key=value pairs, e.g. 'drq', "
                                       "'shift=4,brightness=0.3,views=4' (docs/augment.md)",
                           note="``data.views.DemoAugment``: parsed into its canonical label (presets expanded). "
                                "Part of the run id when not 'none' (encoder rows only: the proprio floor has no "
                                "frames), so the committed tables keep theirs.", parse=augment_label)
    bc_noise: float = setting(0.0, "BC's Gaussian noise on the encoder features of each training batch, in "
                                   "units of each dimension's training std (0: none)",
                              note="``BCConfig.input_noise``: a policy-side robustness option beside --augment "
                                   "(docs/augment.md). In the run id (BC's settings) only when not 0.", min=0.0)
    bc_norm: str = setting("dim", "BC's input normalisation: 'dim' (each feature dimension by its training std) or "
                                  "'block' (one scale for the image features, one for the instruction's)",
                           note="``BCConfig.normalise``: per-dimension scaling magnifies the dimensions the demos "
                                "barely move, where a visual shift moves them (docs/augment.md, \"Input "
                                "normalisation\"). In the run id (BC's settings) only when not 'dim'.")
    demo_shift: str = setting(NO_DEMO_SHIFT, "render each demo again K times under a random camera move, light "
                                             "change and surface recolouring inside the training range (rendered "
                                             "and encoded once, cached; BC and the LIV head train on them too): "
                                             "'none' or family=max pairs, e.g. 'camera=0.005,light=0.2,texture=0.1,"
                                             "views=2' (limits camera 0.01, light 0.3, texture 0.2; "
                                             "docs/demo-randomisation.md)",
                              note="``data.demo_shift.DemoShift``: parsed into its canonical label. Part of the run "
                                   "id when not 'none' (encoder rows only), so the committed tables keep theirs; "
                                   "composes with --augment (both sets of views are trained on).",
                              parse=demo_shift_label)
    out: Path = setting(Path("runs"), "output folder: records in OUT/records/<run_id>/record.json, videos in "
                                      "OUT/videos/")
    data_dir: Path = setting(Path("data/demos"), "where demonstration datasets are collected / found")
    cache_dir: Path = setting(Path("cache"), "where encoded demonstration features are cached")
    weights: str | None = setting(None, "encoder weight source overriding the encoder's default",
                                  note="see ``rclip_policy.encoders.weights``.")
    device: str = setting("cpu", "torch device of the encoder, head and policy: cpu, cuda, cuda:N, or auto "
                                 "(cuda when present, else cpu)",
                          note="``auto`` is resolved once, by ``identity.resolve_run``, so the run id holds the device "
                               "used (cpu runs keep their ids). On CUDA the frozen encoder runs in bfloat16 "
                               "(``encoder_source.encoder_dtype``; the feature cache keys on the dtype); head and BC stay float32.")
    video: bool = setting(False, "save a video of the first test episode of the best checkpoint",
                          note="mp4, GIF without ffmpeg.")
    eval_envs: int = setting(1, "envs per task stepped in lock-step during evaluation",
                             note="Rendering dominates a step, so batching saves only ~5% with the Mini encoders, "
                                  "while each env holds ~0.6 GB (MuJoCo kitchen + GL buffers).", min=1)
    eval_workers: int = setting(0, "processes that collect the demos and run the validation and test episodes "
                                   "(0: one per CPU the run may use; in a sweep: its --cpus-per-run)",
                                note="Demos and per-episode outcomes are the same for any count (``data.parallel``, "
                                     "``rollouts.parallel``), so it is not part of the run id. Each evaluation worker "
                                     "holds its envs and the encoder.", min=0)
    horizon: int | None = setting(None, "evaluation episode length override (default: the task's horizon)",
                                  note="a budget knob for smoke tests.", min=1)
    threads: int = setting(1, "torch threads while the run lasts (1: run two sweeps side by side on 2 cores)",
                           note="A run renders and encodes one env step at a time, where a second thread gains "
                                "little; two processes that each spin two OpenMP threads on 2 cores slowed "
                                "evaluation ~10x. Not part of the run id.", min=1)
    eval_shift: tuple[str, ...] = setting((), "after training, also test each run's saved policy under these "
                                              "shifts (see `rclip-bench shifts`): shift sets separated by ';', e.g. "
                                              "'camera=0.05;light=0.5,texture=0.5'",
                                          note="Evaluation only (``pipeline.evaluate.evaluate_shifts``, the path of "
                                               "``rclip-bench evaluate --shift``): not part of the run id; the "
                                               "results go to their own evaluation files beside the record.",
                                          parse=parse_shift_sets, show=format_shift_sets)
    eval_shift_episodes: int = setting(0, "test episodes per --eval-shift set (0: the run's own --episodes)",
                                       note="the first N of the run's test seeds, so the shifted and canonical "
                                            "outcomes stay paired. Evaluation only: not part of the run id.", min=0)
    eval_shift_checkpoint: str = setting("both", "checkpoint(s) --eval-shift re-tests: best, final or both",
                                         note="one checkpoint halves the cost. Evaluation only.")

    def __post_init__(self) -> None:
        self.tasks = (self.tasks,) if isinstance(self.tasks, str) else tuple(self.tasks)
        self.seeds = tuple(int(s) for s in self.seeds)
        self.bc_hidden = tuple(int(w) for w in self.bc_hidden)
        self.eval_shift = parse_shift_sets(self.eval_shift) if isinstance(self.eval_shift, str) else \
            tuple(parse_shift_sets(str(x))[0] for x in self.eval_shift)  # canonical labels
        self.out, self.data_dir, self.cache_dir = Path(self.out), Path(self.data_dir), Path(self.cache_dir)
        self.augment = augment_label(self.augment)  # canonical: 'drq' and 'shift=4' are one setting
        self.demo_shift = demo_shift_label(self.demo_shift)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able copy (paths as strings, tuples as lists)."""
        d = asdict(replace(self, encoder=self.encoder_name_or_label()))  # an encoder object: by its name
        return {k: (str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    def encoder_choice(self) -> EncoderChoice:
        """The encoder part of these settings (``encoder_source``: label, identity, build)."""
        return EncoderChoice(self.encoder, self.text_encoder, self.text, self.weights, self.device)

    def specs(self) -> RunSpecs:
        """These settings as the nested specs the pipeline reads (``pipeline.specs``): the one place that maps
        the flat fields onto them."""
        env = EnvSpec(self.image_size, self.camera, self.mount_shift, self.scene)
        return RunSpecs(
            encoder=self.encoder_choice(), env=env, demos=DemoSpec(env, self.demos, self.noise, self.expert),
            training=TrainingSpec(self.head, self.liv_steps, self.steps, self.eval_every, self.bc_hidden,
                                  DemoAugment.parse(self.augment), self.bc_noise, DemoShift.parse(self.demo_shift),
                                  self.bc_norm),
            evaluation=EvalSpec(self.episodes, self.val_episodes, self.horizon, self.eval_envs, self.eval_workers,
                                self.video, self.eval_shift, self.eval_shift_episodes, self.eval_shift_checkpoint),
            folders=Folders(self.out, self.data_dir, self.cache_dir), device=self.device, threads=self.threads)

    def encoder_name_or_label(self) -> str:
        """``encoder`` as text: the name given, or an encoder object's ``name`` (``EncoderChoice.name``)."""
        return self.encoder_choice().name()


def settings(cls: type = KitchenRunConfig) -> dict[str, tuple[Any, Setting]]:
    """Field name -> (default, ``Setting``) of a dataclass declared with ``setting``, in declaration order."""
    out = {}
    for f in fields(cls):
        if "setting" in f.metadata:
            default = f.default if f.default is not MISSING else f.default_factory()  # type: ignore[misc]
            out[f.name] = (default, f.metadata["setting"])
    return out


def _document(cls: type) -> None:
    """Append the generated ``Attributes:`` section (help + note of every setting) to ``cls.__doc__``."""
    lines = [f"        {name}: {s.help}." + (f" {s.note}" if s.note else "") for name, (_, s) in settings(cls).items()]
    cls.__doc__ = (cls.__doc__ or "") + "\n\n    Attributes:\n" + "\n".join(lines) + "\n"


_document(KitchenRunConfig)


# ------------------------------------------------------------------------------------------------ checks
def resolve_tasks(tasks: Sequence[str]) -> list[str]:
    """Task slugs in order, ``all`` expanded; an unknown slug raises ``UnknownNameError`` listing the valid ones."""
    if list(tasks) == [ALL_TASKS]:
        return task_names()
    if not tasks:
        raise ValueError(f"no tasks given; valid tasks: {', '.join(task_names())} (or '{ALL_TASKS}')")
    return [get_task(t).slug for t in tasks]


def check_settings(cfg: KitchenRunConfig) -> list[str]:
    """The checks that need neither torch nor an encoder: task names, seeds, bounds, folders. Returns the task
    slugs; raises ``UnknownNameError`` (bad task) or ``ValueError`` saying what to change."""
    tasks = resolve_tasks(cfg.tasks)
    if len(set(tasks)) != len(tasks):
        raise ValueError(f"duplicate tasks in {tasks}")
    if not cfg.seeds:
        raise ValueError("seeds must not be empty")
    get_expert(cfg.expert)  # UnknownNameError listing the versions
    check_scene(cfg.scene)  # UnknownNameError listing the scenes; ValueError: the decimation library is missing
    for name, (_, s) in settings(type(cfg)).items():
        value = getattr(cfg, name)
        if s.min is not None and value is not None and not value >= s.min:  # `not >=` also refuses NaN
            raise ValueError(f"{name} must be >= {s.min:g}, got {value}")
    if cfg.eval_shift_checkpoint not in CHECKPOINT_CHOICES:
        raise ValueError(f"eval_shift_checkpoint must be one of {', '.join(CHECKPOINT_CHOICES)}, "
                         f"got {cfg.eval_shift_checkpoint!r}")
    if cfg.bc_norm not in BC_NORM_CHOICES:
        raise ValueError(f"bc_norm must be one of {', '.join(BC_NORM_CHOICES)}, got {cfg.bc_norm!r}")
    if DemoAugment.parse(cfg.augment).choices_only and cfg.demo_shift == NO_DEMO_SHIFT:
        raise ValueError(f"--augment {cfg.augment} chooses what trains on --demo-shift's renders but there are "
                         "none: add --demo-shift (e.g. camera=0.006,views=2) or an augmentation range (e.g. drq)")
    if not cfg.bc_hidden or min(cfg.bc_hidden) < 1:
        raise ValueError(f"bc_hidden must be one or more layer widths >= 1, got {cfg.bc_hidden}")
    check_device(cfg.device)
    for name in ("out", "data_dir", "cache_dir"):
        path = getattr(cfg, name)
        if path.exists() and not path.is_dir():
            raise ValueError(f"{name} {path} is a file, not a folder; pass a folder (it is created if missing)")
    return tasks


def check_device(device: str) -> str:
    """``device`` when it names a device (auto, cpu, cuda, cuda:N, mps), else a ``ValueError`` (no torch)."""
    if not _DEVICE_RE.match(str(device)):
        raise ValueError(f"unknown device {device!r}; use auto (cuda when present), cpu, cuda or cuda:N")
    return device


def resolve_device(device: str) -> str:
    """``auto`` -> ``cuda`` when ``torch.cuda.is_available()`` else ``cpu``; other names are checked (a CUDA
    device that is not there is a ``ValueError`` saying what to pass instead)."""
    import torch  # noqa: PLC0415 - only here: check_settings stays torch-free

    if device == AUTO_DEVICE:
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} asked for, but CUDA is not available here; use --device cpu or auto")
    if device.startswith("cuda:") and int(device.split(":")[1]) >= torch.cuda.device_count():
        raise ValueError(f"device {device!r}: only {torch.cuda.device_count()} CUDA device(s) here")
    return device


def check_config(cfg: KitchenRunConfig) -> tuple[ResolvedEncoder, list[str]]:
    """Check names and budgets before any work; returns (the encoder resolved once, task slugs).

    ``check_settings``, then the encoder names and text source (``encoder_source.resolve_encoder_choice``), the
    head name and the device. ``cfg`` is not changed: ``identity.resolve_run`` (which calls this) resolves the
    device into its own copy."""
    tasks = check_settings(cfg)
    encoder = resolve_encoder_choice(cfg.encoder_choice())  # no torch for built-in / timm names (plug-ins imported)
    from rclip_policy.baselines.heads import HEAD_KINDS  # noqa: PLC0415 - torch, after the cheap checks

    if cfg.head not in HEAD_KINDS:
        raise UnknownNameError(f"unknown head {cfg.head!r}; valid heads: {', '.join(HEAD_KINDS)}")
    resolve_device(cfg.device)  # a CUDA device that is not there fails here
    return encoder, tasks


def validate_config(cfg: KitchenRunConfig) -> tuple[str, list[str]]:
    """``check_config`` with the encoder's label: the canonical encoder name, plus ``+text:<source>`` with a
    text source (``encoder_source``), and the task slugs."""
    encoder, tasks = check_config(cfg)
    return encoder.label, tasks
