"""The nested specs of a run (``pipeline.specs``): ``KitchenRunConfig.specs()`` maps every flat field onto them
(no setting is lost on the way to the pipeline), ``resolve_run`` holds them with the device resolved, and
``rclip-bench plan`` reads the parts it shares with kitchen as the same specs (the same demo datasets)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from rclip_policy.pipeline import KitchenRunConfig, resolve_run, settings
from rclip_policy.pipeline.specs import DemoSpec, EnvSpec, Folders
from rclip_policy.planning.config import PlanConfig

# fields that are not settings of a stage but make the units (``identity.resolve_run``)
UNIT_FIELDS = {"tasks", "multitask", "seeds"}
CHANGED = {"encoder": "clip", "text_encoder": "clip", "text": "onehot", "weights": "random", "device": "cuda",
           "camera": "left", "out": Path("elsewhere"), "data_dir": Path("d2"), "cache_dir": Path("c2"),
           "head": "linear", "video": True, "eval_shift": ("camera=0.05",), "eval_shift_checkpoint": "best",
           "horizon": 7, "bc_hidden": (8,), "mount_shift": 0.1, "noise": 0.3, "expert": "v1", "augment": "drq",
           "bc_noise": 0.5, "demo_shift": "camera=0.005", "scene": "light-arm", "bc_norm": "block"}


def test_every_setting_reaches_one_spec() -> None:
    """Changing any one field of the flat config changes ``specs()``: a new field must be given a spec."""
    base = KitchenRunConfig()
    for name, (default, _) in settings(KitchenRunConfig).items():
        if name in UNIT_FIELDS:
            continue
        value = CHANGED.get(name, default + 1 if isinstance(default, int) else default)
        assert value != default, f"give {name} a changed value in CHANGED"
        assert dataclasses.replace(base, **{name: value}).specs() != base.specs(), f"{name} reaches no spec"


def test_the_resolved_run_holds_the_specs_with_the_device_resolved(tmp_path: Path) -> None:
    cfg = KitchenRunConfig(encoder="proprio", device="auto", demos=3, steps=40, out=tmp_path)
    run = resolve_run(cfg)
    assert run.specs.device == "cpu" and run.specs.encoder.device == "cpu" and cfg.device == "auto"
    assert run.specs.demos.demos == 3 and run.specs.training.steps == 40 and run.records_dir == tmp_path / "records"
    assert run.settings[run.tasks[0]]["device"] == run.specs.device  # the run id reads the specs


def test_plan_shares_kitchens_env_demo_and_folder_specs() -> None:
    kw = {"demos": 3, "noise": 0.2, "image_size": 64, "camera": "left", "mount_shift": 0.1,
          "data_dir": Path("d"), "cache_dir": Path("c"), "out": Path("o")}
    # planning keeps the original expert (its committed table's); kitchen's default is v2: with v1 they share
    plan, kitchen = PlanConfig(**kw).specs(), KitchenRunConfig(**kw, expert="v1").specs()
    assert plan.demos == kitchen.demos == DemoSpec(EnvSpec(64, "left", 0.1), 3, 0.2, "v1")
    assert plan.env == kitchen.env and plan.encoder == kitchen.encoder  # the same encoder choice, as kitchen's
    assert KitchenRunConfig(**kw).specs().demos.expert == "v2"
    assert plan.demos.config("open_microwave").name == kitchen.demos.config("open_microwave").name  # same dataset
    assert plan.folders == kitchen.folders == Folders(Path("o"), Path("d"), Path("c"))
