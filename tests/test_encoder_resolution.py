"""A run's encoder names are resolved once (``identity.resolve_run`` -> ``ResolvedRun.source``), and its label, its
run id's encoder part, its saved policy's identity and its build all read that one resolution: checked for an
alias, a versioned shipped name, a plug-in, a timm name with another encoder's text tower, and the baselines.

No rendering and no real encoder: the build is replaced by a recorder that returns a fake encoder.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import rclip_policy.encoders as encoders
from rclip_policy.encoders import names
from rclip_policy.encoders.plugins import register_encoder, unregister_encoder
from rclip_policy.encoders.registry import ENCODERS
from rclip_policy.pipeline import Session, resolve_run
from rclip_policy.pipeline.encoder_source import encoder_identity

from fakes import FakeEncoder
from fakes import tiny_run_config as _tiny


@pytest.fixture
def lookups(monkeypatch) -> list[str]:
    """Every name looked up in the registries (``names.resolve_any``), in order."""
    seen: list[str] = []
    real = names.resolve_any
    monkeypatch.setattr(names, "resolve_any", lambda name: seen.append(name) or real(name))
    return seen


@pytest.fixture
def builds(monkeypatch) -> list[object]:
    """The targets the runs build from (``encoders.build_target``), each giving a fake encoder."""
    seen: list[object] = []
    monkeypatch.setattr(encoders, "build_target",
                        lambda target, **kw: seen.append(target) or FakeEncoder(frame_text=True))
    return seen


@pytest.fixture
def plugin():
    register_encoder("resolved-once-enc")(lambda **kw: FakeEncoder(frame_text=True))
    yield "resolved-once-enc"
    unregister_encoder("resolved-once-enc")


@pytest.mark.parametrize("kw, label, targets", [
    ({"encoder": "alpha-clip"}, "alpha", [ENCODERS["alpha"]]),
    ({"encoder": "clip", "weights": "shipped:clip-mini@v3"}, "clip", [ENCODERS["clip"]]),
    ({"encoder": "timm:test_vit", "text_encoder": "robotic-clip"}, "timm:test_vit+text:robotic",
     ["test_vit", ENCODERS["robotic"]]),
    ({"encoder": "Robotic-CLIP", "text": "onehot"}, "robotic+text:onehot", [ENCODERS["robotic"]]),
])
def test_label_identity_and_build_read_one_resolution(tmp_path: Path, lookups, builds, kw, label, targets) -> None:
    run = resolve_run(_tiny(tmp_path, **kw))
    names_given = [kw["encoder"]] + ([kw["text_encoder"]] if "text_encoder" in kw else [])
    assert lookups == names_given  # each name looked up once: label, run id and (below) the build read the result
    assert run.encoder == run.source.label == label and all(u.run_ids for u in run.units)
    identity = encoder_identity(run.source)
    assert {k: run.settings[run.tasks[0]][k] for k in identity} == identity  # the run id hashes the one resolution's identity
    session = Session(run, progress=False)
    try:
        session.build_encoder()
    finally:
        session.close()
    assert builds == targets and lookups == names_given  # the build read the resolved targets: no second look-up


def test_a_versioned_name_resolves_to_the_weights_given(tmp_path: Path, lookups) -> None:
    """``shipped:clip-mini@v3`` is built as given and identified as the default it is (so committed run ids stay found after a rebuild)."""
    versioned = resolve_run(_tiny(tmp_path, encoder="clip", weights="shipped:clip-mini@v3"))
    default = resolve_run(_tiny(tmp_path, encoder="clip"))
    assert versioned.source.image.weights == "shipped:clip-mini@v3"
    assert default.source.image.weights == ENCODERS["clip"].weights
    assert versioned.run_ids() == default.run_ids()


def test_a_plugin_is_resolved_once_and_built_from_its_spec(tmp_path: Path, lookups, builds, plugin) -> None:
    run = resolve_run(_tiny(tmp_path, encoder=plugin.upper()))
    assert lookups == [plugin.upper()] and run.encoder == plugin
    session = Session(run, progress=False)
    try:
        session.build_encoder()
    finally:
        session.close()
    assert [getattr(t, "name", None) for t in builds] == [plugin] and lookups == [plugin.upper()]


@pytest.mark.parametrize("baseline", ["proprio", "expert"])
def test_baselines_need_no_look_up_and_no_build(tmp_path: Path, lookups, builds, baseline) -> None:
    run = resolve_run(_tiny(tmp_path, encoder=baseline.upper()))
    assert run.encoder == run.source.label == baseline and run.source.image.target is None
    session = Session(run, progress=False)
    try:
        session.build_encoder()
    finally:
        session.close()
    assert lookups == [] and builds == [] and session.encoder is None


# ------------------------------------------------------------------------------------------------- planning
@pytest.fixture
def plan_checks(monkeypatch) -> list[object]:
    """Every ``check_plan_config`` call, wherever it is made (the CLI and the resolver)."""
    from rclip_policy.planning import config as plan_config
    from rclip_policy.planning import identity as plan_identity

    seen: list[object] = []
    real = plan_config.check_plan_config
    counted = lambda cfg: seen.append(cfg) or real(cfg)  # noqa: E731
    monkeypatch.setattr(plan_config, "check_plan_config", counted)
    monkeypatch.setattr(plan_identity, "check_plan_config", counted)
    return seen


@pytest.mark.render  # one planned step of four samples per row: a few seconds of rendering
def test_a_plan_command_resolves_each_row_once(tmp_path: Path, lookups, plan_checks, plugin) -> None:
    """``rclip-bench plan`` with two rows: each row's values checked once and its encoder name looked up once,
    though the row's label, its run ids, the build and the records all read it (``planning.identity``)."""
    from typer.testing import CliRunner

    from rclip_policy.cli import app
    from rclip_policy.eval.records import load_records

    args = ["plan", "--encoder", plugin, "--head", "identity", "--task", "open_microwave", "--seeds", "0-1",
            "--episodes", "1", "--samples", "4", "--horizon", "1", "--episode-length", "1", "--no-progress",
            "--out", str(tmp_path / "runs")]
    res = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert len(load_records([tmp_path / "runs"])) == 2  # two seeds of one row, planned
    assert lookups == [plugin] and len(plan_checks) == 1


def test_plan_units_carry_the_resolved_row_to_the_worker(tmp_path: Path, lookups, plan_checks, plugin,
                                                         monkeypatch) -> None:
    """``plan --workers N``: the driver resolves each row once; a unit's Ray task gets the row resolved (it
    pickles, as Ray's cloudpickle sends it) and its body resolves nothing again."""
    import cloudpickle

    from rclip_policy.planning import parallel, run as plan_run
    from rclip_policy.planning.config import PlanConfig
    from rclip_policy.planning.identity import ResolvedPlan

    cfgs = [PlanConfig(encoder=plugin, head=h, tasks=("open_microwave", "slide_cabinet"), seeds=(0, 1),
                       out=tmp_path / "runs") for h in ("identity", "liv")]
    units = parallel.plan_units(cfgs)
    assert len(units) == 8 and lookups == [plugin, plugin] and len(plan_checks) == 2  # once per row
    bodies: list[ResolvedPlan] = []
    monkeypatch.setattr(plan_run, "run_pending", lambda keys, files, work, **kw: bodies.append(keys) or {
        files(k)[0]: k for k in keys})
    for u in units:
        sent = cloudpickle.loads(cloudpickle.dumps(u.config))  # what a worker receives
        assert isinstance(sent, ResolvedPlan) and sent.ids == u.config.ids and sent.specs == u.config.specs
        parallel._plan_unit(sent)
    assert bodies == [list(u.config.ids) for u in units]  # each body ran its one (task, seed)
    assert lookups == [plugin, plugin] and len(plan_checks) == 2  # and no worker resolved anything again


# ---------------------------------------------------------------------------------------------------- sweep
def test_sweep_units_carry_the_resolved_run_to_the_worker(tmp_path: Path, lookups, monkeypatch) -> None:
    """``rclip-bench sweep``: each grid point is checked and its encoder looked up once, in the driver; a unit's
    Ray task gets its run resolved (it pickles, as Ray's cloudpickle sends it) and its body resolves nothing
    again; a config's ``eval_workers`` 0 becomes the unit's CPUs (set in the driver)."""
    import cloudpickle

    from rclip_policy.pipeline import config, run as run_mod, sweep
    from rclip_policy.pipeline.grid import axes_from_toml, expand_grid
    from rclip_policy.pipeline.identity import ResolvedRun

    checks: list[object] = []
    real = config.check_settings
    monkeypatch.setattr(config, "check_settings", lambda cfg: checks.append(cfg) or real(cfg))
    points = expand_grid(axes_from_toml({"encoder": ["alpha-clip", "proprio"], "task": "slide_cabinet",
                                         "seeds": "0-1", "out": str(tmp_path / "runs")}))
    units = sweep.plan_sweep(points)
    assert len(units) == len(points) == 4 and len(checks) == 4 and lookups == ["alpha-clip", "alpha-clip"]
    assert [u.label() for u in units[:2]] == ["alpha-clip slide_cabinet s0", "proprio slide_cabinet s0"]
    bodies: list[tuple[tuple, int]] = []

    def fake_pending(pending, files, work, **kw):
        bodies.append((tuple(pending), work.__self__.run.specs.evaluation.eval_workers))
        return {path: None for unit in pending for path in files(unit)}

    def ray_units(units_, body, options, on_done, desc):  # run_units without Ray: each body on what Ray sends
        for u in units_:
            sent = cloudpickle.loads(cloudpickle.dumps(u.config))
            assert isinstance(sent, ResolvedRun) and sent.run_ids() == list(u.run_ids)
            body(sent)

    monkeypatch.setattr(run_mod, "run_pending", fake_pending)
    monkeypatch.setattr(sweep, "run_units", ray_units)
    sweep.run_sweep(units, sweep.SweepOptions(workers=2, cpus_per_run=2, progress=False))
    assert bodies == [(u.config.units, 2) for u in units]  # each body ran its one unit, on the unit's 2 CPUs
    assert len(checks) == 4 and lookups == ["alpha-clip", "alpha-clip"]  # and no worker resolved anything again
