"""What ``rclip-bench encoders build`` does: :class:`BuildConfig`, the one place the build options' defaults live.

The CLI's options take their defaults from this class, so this module imports neither torch nor open_clip (the
per-stage presets, :mod:`.presets`, are looked up only by :meth:`BuildConfig.resolved`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from rclip_policy.envs.scenes import DEFAULT_SCENE, check_scene  # the registry only: no MuJoCo import

__all__ = ["STAGES", "SHIPPED_NAMES", "RECIPE_NAMES", "BuildConfig"]

STAGES = ("clip", "alpha", "robotic", "all")
SHIPPED_NAMES = {"clip": "clip-mini", "alpha": "alpha-mini", "robotic": "robotic-mini",
                 "robotic-notriplet": "robotic-mini-notriplet"}
RECIPE_NAMES = ("v2", "v3", "v4", "v5")  # presets.RECIPES' keys (named here so that validating imports no torch)


@dataclass
class BuildConfig:
    """What ``rclip-bench encoders build`` does (every field is a CLI option of the same name).

    Attributes:
        stage: "clip", "alpha", "robotic" or "all" (later stages read the earlier ones' outputs from ``out``).
        out: folder of the output checkpoints; None = the package's ``rclip_policy/weights`` (the shipped
            defaults), or ``<work>/smoke-weights`` for a smoke build (a smoke build never overwrites the shipped
            weights unless ``out`` names them).
        work: folder of the resumable training states and the gate results (default ``cache/build``; a smoke build
            uses ``<work>/smoke``).
        data_root: folder of the rendered pretraining data (content-keyed cache; rendered when missing).
        smoke: train every stage for a few steps on the small "smoke" data (tests, CI).
        seed: model-initialisation, batch-sampling and caption seed (every stage's ``seed``).
        device: torch device of the training.
        threads: torch CPU threads (None: leave the current setting).
        render_workers: processes rendering the pretraining data (2: the four datasets on both cores).
        camera_jitter: camera jitter scale of the training renders (``SceneRecipe.camera_jitter``). 0 (the shipped
            build) = the benchmark's fixed camera: under jitter 1 the light switch and the stove knob were never
            learnt (results/encoders.md, Gate 1).
        texture: largest surface-recolouring magnitude of the training renders (``SceneRecipe.texture``: material
            swaps and colour blends of the kitchen's surfaces, the ``texture`` shift's change); None = the
            recipe's (``presets.RECIPE_TEXTURE``: 0.3 for v5, 0 for the builds before). At most
            ``shift_ranges.LIMITS.texture``: ``texture=0.5`` stays held out.
        scene: the scene version the pretraining data is drawn in and the invariance gate renders in
            (``envs.scenes``): the default ``v1`` (every build so far), ``light-arm`` (the Panda's visual meshes
            decimated: a rendered step costs ~0.6x on an idle machine, issue 28) or ``fast`` (light-arm with coarser
            built-in round shapes: ~0.4x). Another scene's data has its own
            cache folders.
        exclude: task slugs whose training clips stage 3 leaves out (zero-shot check; the held-out clips keep
            them). Such a build defaults ``out`` to ``<work>/exclude-<slugs>/weights`` (never the shipped
            weights) and reuses the shipped clip-mini / alpha-mini there (stages 1-2 do not see clips).
        substitution: how Robotic-CLIP's adapter output enters the prompt (``AdapterConfig.substitution``, stage
            3's ``substitution``): "replace" (the paper, shipped) or "add" (an experiment, results/encoders.md).
        gates: measure the quality gates after the build.
        results: folder of ``encoders_gates.json`` and the similarity plot (default: ``results`` for a build into the
            shipped weights, else ``work``).
        restart: start the stages that need training from scratch, overwriting their saved training states
            (without it, a state saved with other settings or inputs is refused, naming what changed).
        recipe: which build's per-stage settings (``presets.RECIPES``): "v4" (the shipped build of 2026-12-21: v3's
            stages 1-2 and a text-consistency term for the Robotic-CLIP adapter; experiments/robotic-text-drift),
            "v3" (the build of 2026-12-20, which continues v2 and distils from it, so it needs v2's files) or "v2"
            (the build of 2026-12-16, from random initialisation).
        stage_configs: per-stage settings (default: the ``recipe``'s, or ``SMOKE_STAGE_CONFIGS`` for a smoke
            build); ``seed`` and ``substitution`` above override theirs.
    """

    stage: str = "all"
    out: Path | None = None
    work: Path = Path("cache/build")
    data_root: Path = Path("cache/pretrain")
    smoke: bool = False
    seed: int = 0
    device: str = "cpu"
    threads: int | None = 2
    render_workers: int = 2
    camera_jitter: float = 0.0
    texture: float | None = None
    scene: str = DEFAULT_SCENE
    exclude: tuple[str, ...] = ()
    substitution: str = "replace"
    gates: bool = True
    results: Path | None = None
    restart: bool = False
    recipe: str = "v4"
    stage_configs: dict[str, Any] | None = field(default=None, repr=False)

    def validate(self) -> None:
        """A ValueError naming the bad option and its valid values."""
        from rclip_policy.encoders.configs import SUBSTITUTIONS

        if self.stage not in STAGES:
            raise ValueError(f"unknown stage {self.stage!r}; valid stages: {', '.join(STAGES)}")
        if self.substitution not in SUBSTITUTIONS:
            raise ValueError(f"unknown substitution {self.substitution!r}; valid: {', '.join(SUBSTITUTIONS)}")
        if self.recipe not in RECIPE_NAMES:
            raise ValueError(f"unknown recipe {self.recipe!r}; valid recipes: {', '.join(RECIPE_NAMES)}")
        if self.render_workers < 1:
            raise ValueError(f"render_workers must be >= 1, got {self.render_workers}")
        check_scene(self.scene)  # UnknownNameError listing the scenes; ValueError: the decimation library is missing

    def resolved(self) -> "BuildConfig":
        """The config with every default filled in: folders, results folder and per-stage settings (a ValueError
        for a bad option; :func:`.shift_ranges.check_build` checks what the resolved config randomises)."""
        from rclip_policy.encoders.weights import WEIGHTS_DIR
        from rclip_policy.pretrain.presets import RECIPE_TEXTURE, RECIPES, SMOKE_STAGE_CONFIGS

        self.validate()
        work = Path(self.work) / "smoke" if self.smoke else Path(self.work)
        if self.out is not None:
            out = Path(self.out)
        elif self.exclude:
            out = work / f"exclude-{'-'.join(sorted(self.exclude))}" / "weights"
        else:
            out = work / "smoke-weights" if self.smoke else WEIGHTS_DIR
        configs = dict(SMOKE_STAGE_CONFIGS if self.smoke else RECIPES[self.recipe])
        configs.update(self.stage_configs or {})
        configs = {k: replace(v, seed=self.seed) for k, v in configs.items()}
        configs["robotic"] = replace(configs["robotic"], substitution=self.substitution)
        if self.results is not None:
            results = Path(self.results)
        else:  # the shipped build reports into results/; any other build into its work folder
            results = Path("results") if out.resolve() == WEIGHTS_DIR.resolve() else work
        texture = self.texture if self.texture is not None else (0.0 if self.smoke else RECIPE_TEXTURE.get(self.recipe, 0.0))
        return replace(self, out=out, work=work, data_root=Path(self.data_root), stage_configs=configs,
                       results=results, texture=float(texture))
