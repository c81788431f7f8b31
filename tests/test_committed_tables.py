"""The committed result tables rebuild byte-identical from their committed records (the project's rule).

Each folder is rebuilt the way its README says: ``rclip-bench table <folder>/records.jsonl --out DIR`` (the
per-task pairwise tables of the sweep with ``--where task=T``), ``rclip-bench shifts --table <folder>`` for the
shift table; every file the rebuild writes that the folder holds must equal it byte for byte. One folder runs in
the fast suite; all of them with ``-m slow`` (before a commit that touches the tables code).
"""

from __future__ import annotations

import filecmp
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rclip_policy.cli import app

RESULTS = Path(__file__).resolve().parents[1] / "results"
PLANNING_FOLDERS = ["kitchen-planning", "kitchen-planning-v4"]  # small: in the default run
TABLE_FOLDERS = ["kitchen-per-task", "kitchen-per-task-mount10",
                 "kitchen-per-task-mount10-jitter0", "kitchen-per-task-mount10-sweep", "kitchen-per-task-mount10-v4"]
SWEEP_TASKS = ["open_microwave", "open_left_door", "slide_cabinet", "switch_on_light", "turn_on_stove"]


def _same_files(built: Path, committed: Path, rename: dict[str, str] | None = None) -> list[str]:
    """Names of the rebuilt files that differ from the committed ones (files the folder lacks are skipped)."""
    rename = rename or {}
    compared, differ = 0, []
    for f in sorted(built.iterdir()):
        target = committed / rename.get(f.name, f.name)
        if f.is_file() and target.is_file():
            compared += 1
            if not filecmp.cmp(f, target, shallow=False):
                differ.append(target.name)
    assert compared, f"nothing of {committed} was rebuilt"
    return differ


def _table(args: list[str]) -> None:
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output


def _check_folder(name: str, tmp_path: Path) -> None:
    folder = RESULTS / name
    _table(["table", str(folder / "records.jsonl"), "--out", str(tmp_path)])
    assert _same_files(tmp_path, folder) == []
    if (folder / "per-task").is_dir():
        for task in SWEEP_TASKS:
            out = tmp_path / task
            _table(["table", str(folder / "records.jsonl"), "--where", f"task={task}", "--out", str(out)])
            assert _same_files(out, folder / "per-task", {"pairwise.md": f"pairwise_{task}.md"}) == []


@pytest.mark.parametrize("name", PLANNING_FOLDERS)
def test_planning_table_rebuilds_byte_identical(name, tmp_path):
    _check_folder(name, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", TABLE_FOLDERS)
def test_committed_tables_rebuild_byte_identical(name, tmp_path):
    _check_folder(name, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["kitchen-shifts", "kitchen-shifts-v4"])
def test_shift_table_rebuilds_byte_identical(name, tmp_path):
    folder = RESULTS / name
    _table(["shifts", "--table", str(folder), "--out", str(tmp_path)])
    assert _same_files(tmp_path, folder) == []
