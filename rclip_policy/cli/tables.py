"""`rclip-bench table`, `power`, `compare` and `reward`: what the records say."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from rclip_policy.cli.base import EXIT_FAILED, _fail, _load, app, console, default_out, expand_tasks, warn
from rclip_policy.envs.tasks import UnknownNameError


@app.command("reward")
def reward_cmd(
    encoders: Annotated[str, typer.Option(help="comma-separated encoder names")] = "clip,alpha,robotic,robotic-notriplet",
    task: Annotated[str, typer.Option(help="task slug or 'each' (every task)")] = "each",
    demos: Annotated[int, typer.Option(min=1, help="held-out demonstrations per task")] = 5,
    out: Annotated[Path, typer.Option(help="where reward_quality.md/.json and the plot go (the curated results/ "
                                           "folder only when asked)")] = Path("runs/reward"),
    data_dir: Annotated[Path, typer.Option(help="demonstration datasets")] = Path("data/demos"),
    cache_dir: Annotated[Path, typer.Option(help="encoded-feature cache")] = Path("cache"),
) -> None:
    """Reward quality: Spearman rho of text-frame similarity with time along held-out demos, per encoder and task."""
    from rclip_policy.encoders import (  # noqa: PLC0415
        CheckpointError,
        EncoderContractError,
        MissingWeightsError,
        WeightsUnavailableError,
    )
    from rclip_policy.encoders.names import canonical_name  # noqa: PLC0415
    from rclip_policy.rollouts.reward_report import report_markdown, reward_report  # noqa: PLC0415

    try:
        tasks = expand_tasks(task)
        names = [canonical_name(e) for e in encoders.split(",") if e.strip()]
        report = reward_report(names, tasks, demos, data_dir=data_dir, cache_dir=cache_dir, out=out)
    except UnknownNameError as err:
        _fail(str(err))
    except ValueError as err:  # an encoder without text in its image space: nothing to score
        _fail(str(err))
    except (MissingWeightsError, WeightsUnavailableError, CheckpointError, EncoderContractError) as err:
        _fail(str(err), 1)
    console.print(report_markdown(report))
    console.print(f"written to {out}/reward_quality.md, reward_quality.json, reward_similarity.png")


# -------------------------------------------------------------------------------------------- tables, compare
WHERE = Annotated[Optional[list[str]], typer.Option(  # noqa: UP045 - typer
    help="keep only records with this setting, SETTING=VALUE (a config key, dotted for nested ones: "
         "mount_shift=0.1, demos=50, bc.steps=20000); repeat for several")]


def _selected(records: list, where: Sequence[str] | None) -> list:
    """``records`` filtered by the ``--where`` clauses (``eval.select``); a bad clause exits with its error."""
    if not where:
        return records
    from rclip_policy.eval.select import parse_where, select_records  # noqa: PLC0415

    try:
        return select_records(records, parse_where(where))
    except ValueError as err:
        _fail(str(err))
    return []  # not reached: _fail raises


def _one_settings_group(records: list, what: str) -> None:
    """Refuse (exit 1) records of several settings groups (demo counts, horizons, planning beside BC rows...),
    naming the ``--where`` flags of each group (``eval.groups``)."""
    from rclip_policy.eval.groups import MixedSettingsError, check_one_group  # noqa: PLC0415

    try:
        check_one_group(records, what)
    except MixedSettingsError as err:
        _fail(str(err), EXIT_FAILED)


def table_inputs(run_dirs: Sequence[Path], out: Path | None) -> tuple[list[Path], Path]:
    """The record sources and the output folder of ``rclip-bench table``. Without ``--out`` the tables go to
    ``RUNS/tables`` (one run folder) and that folder's own bundle is not read back as input; with several
    sources or a bundle file ``--out`` is required. Never the curated ``results/`` unless asked."""
    from rclip_policy.eval.records import BUNDLE_NAME, RECORD_NAME  # noqa: PLC0415

    if out is not None:
        return list(run_dirs), out
    out = default_out(run_dirs, "tables")  # never a curated folder unless named
    root = run_dirs[0]
    # the folder's entries minus the tables folder: the same records load_records would find in it
    inputs = [p for p in sorted(root.iterdir()) if p != out and (p.is_dir() or p.name in (RECORD_NAME, BUNDLE_NAME))]
    return inputs, out


@app.command("table")
def table_cmd(
    run_dirs: Annotated[Optional[list[Path]], typer.Argument(help="run folders, record files or records.jsonl bundles (default: runs)")] = None,
    out: Annotated[Optional[Path], typer.Option(help="where the tables go (default: RUNS/tables)")] = None,
    where: WHERE = None,
) -> None:
    """Build the success-rate tables (Markdown, CSV, plots, records.jsonl bundle) from stored run records."""
    from rclip_policy.eval.tables import build_tables  # noqa: PLC0415

    sources = run_dirs or [Path("runs")]
    missing = [p for p in sources if not p.exists()]
    if missing:
        _fail(f"no run records at {', '.join(map(str, missing))}; run `rclip-bench kitchen` first", 1)
    inputs, out = table_inputs(sources, out)
    records = _selected(_load(inputs), where)
    if not records:
        _fail(f"no run records under {', '.join(map(str, sources))}; run `rclip-bench kitchen` first", 1)
    _one_settings_group(records, "one table")
    try:
        paths = build_tables(records, out)
    except ValueError as err:  # two settings in one cell, a record without outcomes
        _fail(str(err), 1)
    for kind, path in paths.items():
        console.print(f"{kind}: {path}", highlight=False)


@app.command("restore")
def restore_cmd(
    bundles: Annotated[list[Path], typer.Argument(help="records.jsonl bundles, e.g. a committed results/ folder's")],
    out: Annotated[Path, typer.Option(help="the run folder to restore into: OUT/records/<run_id>/record.json "
                                           "(the --out of kitchen / sweep)")] = Path("runs"),
) -> None:
    """Put a committed table's records back into a run folder, so a `sweep` or `kitchen` rerun with the same
    settings and --out skips those runs and only adds the missing ones (grow a table in a later session or on
    another machine). Records already in the folder are kept. Saved policies do not travel with a bundle."""
    from rclip_policy.eval.records import RecordError, restore_bundle  # noqa: PLC0415

    for bundle in bundles:
        if not bundle.is_file():
            _fail(f"{bundle}: no such bundle (a table folder's records.jsonl)", 1)
        try:
            restored, kept = restore_bundle(bundle, out / "records")
        except RecordError as err:
            _fail(str(err), 1)
        console.print(f"{bundle}: {len(restored)} record(s) restored into {out / 'records'}, "
                      f"{len(kept)} already there", highlight=False)


@app.command("power")
def power_cmd(
    run_dirs: Annotated[list[Path], typer.Argument(help="run folders, record files or records.jsonl bundles")],
    out: Annotated[Optional[Path], typer.Option(help="where power.md goes (default: print only)")] = None,
    alpha: Annotated[float, typer.Option(min=1e-6, max=0.5, help="family-wise error rate (Bonferroni over the pairs)")] = 0.05,
    power: Annotated[float, typer.Option(min=0.5, max=0.999, help="power to resolve each pair's observed difference")] = 0.8,
    seeds: Annotated[str, typer.Option(help="seed counts per row to plan for, e.g. '5,10,20'")] = "5,10,20",
    where: WHERE = None,
) -> None:
    """How many seeds x test episodes per task each pair of rows needs to resolve its observed difference
    family-wise (from the records' per-episode variances; the model is in rclip_policy.eval.power)."""
    from rclip_policy.eval.power import power_from_records, power_markdown, write_power_tables  # noqa: PLC0415
    from rclip_policy.pipeline.config import parse_seeds  # noqa: PLC0415

    try:
        counts = parse_seeds(seeds)
    except ValueError as err:
        raise typer.BadParameter(str(err), param_hint="--seeds") from None
    records = _selected(_load(run_dirs), where)
    _one_settings_group(records, "one power plan")
    try:
        rows = power_from_records(records, alpha, power, counts)
    except ValueError as err:  # two settings in one cell
        _fail(str(err), EXIT_FAILED)
    if not rows:
        _fail("no two rows share a (task, test seed): nothing to plan (records need details.test_seeds)", 1)
    rows = _estimable(rows)
    if out is not None:
        paths = write_power_tables(records, out, alpha, power, counts, rows=rows)
        typer.echo(paths["power_md"].read_text(encoding="utf-8"))
        return
    typer.echo(power_markdown(rows, alpha, power))


def _estimable(rows: list) -> list:
    """The pairs whose variances the records can estimate: both rows with >= 2 training seeds and >= 2 common
    test episodes (with one seed the between-seed variance is unknown: the plan would be a confident-looking
    "+100.0 pp, SD nan"). The others are named in a note; none left exits 1."""
    import math  # noqa: PLC0415

    def known(r: Any) -> bool:
        comps = (r.components.seed_a, r.components.seed_b, r.components.episode)
        return min(r.seeds) >= 2 and not any(math.isnan(c) for c in comps)

    kept = [r for r in rows if known(r)]
    left = [f"{r.a} vs {r.b} ({r.seeds[0]}/{r.seeds[1]} seeds, {r.seeds[2]} common episodes)"
            for r in rows if not known(r)]
    if not kept:
        _fail("nothing to plan: every pair has a row with one training seed or one common test episode, so its "
              "variances cannot be estimated; power needs >= 2 seeds per row (" + "; ".join(left) + ")", EXIT_FAILED)
    if left:
        warn(f"{len(left)} pair(s) left out, their variances cannot be estimated (one training seed or one common "
             f"test episode): {'; '.join(left)}")
    return kept


@app.command("compare")
def compare_cmd(
    old: Annotated[Path, typer.Argument(help="the old records: run folder, record file or records.jsonl bundle")],
    new: Annotated[Path, typer.Argument(help="the new records (same protocol: same test seeds)")],
    seeds: Annotated[Optional[str], typer.Option(help="seeds to compare, '0,1' or '0-1' (default: those in both)")] = None,
    checkpoint: Annotated[str, typer.Option(help="best (selected on validation, as main.md) or final")] = "best",
) -> None:
    """Compare two sets of run records per encoder (e.g. two encoder builds); prints a Markdown table.

    Per task: success old -> new; then new - old of the aggregate with a 95% bootstrap CI over test episodes."""
    from rclip_policy.eval.compare import common_seeds, compare_record_sets, comparison_markdown  # noqa: PLC0415
    from rclip_policy.eval.tables import final_checkpoint_records, order_tasks  # noqa: PLC0415
    from rclip_policy.pipeline.config import parse_seeds  # noqa: PLC0415

    if checkpoint not in ("best", "final"):
        _fail(f"unknown checkpoint {checkpoint!r}; valid: best, final")
    try:
        chosen = parse_seeds(seeds) if seeds is not None else None
    except ValueError as err:
        raise typer.BadParameter(str(err), param_hint="--seeds") from None
    sets = [_load([p]) for p in (old, new)]
    if checkpoint == "final":
        sets = [final_checkpoint_records(s) for s in sets]
    chosen = list(chosen) if chosen is not None else common_seeds(*sets)
    tasks = order_tasks({r.task for r in sets[1]})
    rows = compare_record_sets(*sets, seeds=chosen, tasks=tasks)
    if not rows:
        _fail(f"no encoder has records on a common task and seed {chosen} in both {old} and {new}", 1)
    typer.echo(comparison_markdown(rows, tasks, checkpoint, chosen))


# ------------------------------------------------------------------------------------------------- evaluate
