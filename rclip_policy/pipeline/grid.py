"""Sweep grids: lists of values per ``KitchenRunConfig`` field (from a TOML file or command-line text), expanded
into one config per unit (one encoder, one task or multi-task group, one seed).

A grid maps setting names to lists of values. The names are ``KitchenRunConfig``'s fields, except that ``task``
replaces ``tasks`` / ``multitask`` as on ``rclip-bench kitchen``: a task slug, ``each`` (every task, one policy
per task) or ``all`` (one multi-task policy over every task). A setting given one value is fixed; a list sweeps
over it. A TOML grid file::

    encoder = ["proprio", "clip", "robotic"]
    task = "each"                  # or ["open_microwave", "slide_cabinet"], or "all"
    seeds = "0-2"                  # or [0, 1, 2]
    mount_shift = [0.04, 0.1]      # a list: one unit per value
    demos = 25                     # one value: fixed
    bc_hidden = [[256, 256], [1024, 1024]]   # fields whose value is a list take a list of lists

On the command line the same names are options (``--mount-shift 0.04,0.1``: comma-separated values); options
override the file. ``seeds`` and ``bc_hidden`` take one value on the command line (``0-2``, ``256,256``);
``augment``'s and ``demo_shift``'s values are separated by ';' (``--augment 'none;drq'``,
``--demo-shift 'none;camera=0.005'``; in a file: ``augment = ["none", "drq"]``).

Nothing here imports torch: a bad name or value is refused before any heavy import (``expand_grid`` runs
``check_settings`` on every unit; the sweep then resolves each point once, ``identity.resolve_run``).
"""

from __future__ import annotations

import itertools
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser as a package (pyproject.toml installs it there)
    import tomli as tomllib

from rclip_policy.common.errors import UnknownNameError
from rclip_policy.envs.tasks import get_task, task_names
from rclip_policy.pipeline.config import KitchenRunConfig, check_settings, settings

__all__ = ["TASK_KEY", "SEMICOLON_AXES", "EACH", "ALL", "GridPoint", "grid_keys", "read_grid", "axes_from_toml",
           "axes_from_text", "merge_axes", "task_groups", "expand_grid"]

TASK_KEY = "task"
EACH, ALL = "each", "all"
_DERIVED = ("tasks", "multitask")  # set through `task`
_UNIT_AXES = ("encoder", TASK_KEY, "seeds")  # what a unit is; the other varied settings make its grid point
SEMICOLON_AXES = ("augment", "demo_shift")  # command-line values separated by ';' (each value is comma-separated key=value pairs)


def grid_keys() -> list[str]:
    """The names a grid accepts: ``task`` and every ``KitchenRunConfig`` field but ``tasks`` / ``multitask``."""
    return [TASK_KEY] + [name for name in settings(KitchenRunConfig) if name not in _DERIVED]


def _kind(name: str) -> type:
    """The plain type of field ``name``'s values (Optional stripped): str, int, float, bool, Path or tuple."""
    hint = typing.get_type_hints(KitchenRunConfig)[name]
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return str if str in args else args[0]
    return typing.get_origin(hint) or hint


def _value(name: str, raw: Any, where: str) -> Any:
    """One value of field ``name`` from TOML (native types) or command-line text; ValueError saying what is wrong."""
    kind, parse = _kind(name), settings(KitchenRunConfig)[name][1].parse
    try:
        if isinstance(raw, str) and (parse is not None or kind is not str):
            return parse(raw) if parse is not None else _from_text(kind, raw)
        if kind is tuple and isinstance(raw, list) and all(type(x) is int for x in raw):
            return tuple(raw)
        if kind is float and type(raw) in (int, float):
            return float(raw)
        if kind is Path and isinstance(raw, str):
            return Path(raw)
        if type(raw) is kind:
            return raw
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    expect = {tuple: "a list of integers", bool: "true or false", int: "an integer", float: "a number",
              str: "a string", Path: "a folder path"}[kind]
    raise ValueError(f"{where} must be {expect}, got {raw!r}")


def _from_text(kind: type, text: str) -> Any:
    if kind is bool:
        if text.lower() not in ("true", "false"):
            raise ValueError(f"give true or false, not {text!r}")
        return text.lower() == "true"
    if kind is Path:
        return Path(text)
    try:
        return kind(text.strip())
    except ValueError:
        raise ValueError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None


def _check_keys(keys: Sequence[str], where: str) -> None:
    valid = grid_keys()
    for key in keys:
        if key not in valid:
            hint = " (use 'task')" if key in _DERIVED else ""
            raise UnknownNameError(f"{where}: unknown setting {key!r}{hint}; valid settings: {', '.join(valid)}")


def _task_values(raw: Any, where: str) -> list[str]:
    values = raw if isinstance(raw, list) else [raw]
    for v in values:
        if not isinstance(v, str):
            raise ValueError(f"{where} must be a task slug, 'each' or 'all', got {v!r}")
        if v not in (EACH, ALL):
            try:
                get_task(v)
            except UnknownNameError as err:
                raise UnknownNameError(f"{where}: {err}; or 'each' / 'all'") from None
    return [v if v in (EACH, ALL) else get_task(v).slug for v in values]


def _axis(name: str, raw: Any, where: str) -> list[Any]:
    """The list of values ``raw`` gives field ``name`` (a scalar is a one-value list)."""
    if name == TASK_KEY:
        return _task_values(raw, where)
    if name == "seeds":  # every seed is a unit anyway: one list of seeds
        seeds = list(_value(name, raw if not isinstance(raw, int) else [raw], where))
        if not seeds:
            raise ValueError(f"{where}: an empty list of values")
        return seeds
    if _kind(name) is tuple:  # a list of ints is one value; a list of lists sweeps
        items = raw if isinstance(raw, list) and raw and all(isinstance(x, list) for x in raw) else [raw]
    else:
        items = raw if isinstance(raw, list) else [raw]
    if not items:
        raise ValueError(f"{where}: an empty list of values")
    return [_value(name, v, where) for v in items]


def axes_from_toml(table: Mapping[str, Any], where: str = "grid") -> dict[str, list[Any]]:
    """Setting -> list of values, from a parsed TOML table; unknown names and mistyped values raise."""
    _check_keys(list(table), where)
    return {k: _axis(k, v, f"{where}: {k}") for k, v in table.items()}


def read_grid(path: str | Path) -> dict[str, list[Any]]:
    """The axes of a TOML grid file (format: the module docstring)."""
    path = Path(path)
    try:
        table = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"grid file {path} does not exist") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"grid file {path} is not valid TOML: {err}") from None
    return axes_from_toml(table, where=str(path))


def axes_from_text(values: Mapping[str, str | bool | None]) -> dict[str, list[Any]]:
    """Setting -> list of values, from command-line option text (None: not given). Comma-separated text sweeps,
    except for ``seeds`` and ``bc_hidden`` (one value each, parsed as on ``kitchen``) and ``augment`` /
    ``demo_shift`` (their values are separated by ';': ``--augment 'none;drq;shift=2,views=8'``)."""
    _check_keys(list(values), "command line")
    out = {}
    for name, text in values.items():
        if text is None:
            continue
        where = f"--{name.replace('_', '-')}"
        if isinstance(text, bool) or name == "seeds" or (name != TASK_KEY and _kind(name) is tuple):
            out[name] = _axis(name, text, where)
        elif name in SEMICOLON_AXES:  # values that hold commas themselves: ';' separates them
            out[name] = _axis(name, [v.strip() for v in text.split(";") if v.strip()], where)
        else:
            out[name] = _axis(name, [v.strip() for v in text.split(",") if v.strip()], where)
    return out


def merge_axes(*layers: Mapping[str, list[Any]]) -> dict[str, list[Any]]:
    """Later layers override earlier ones (the command line overrides the grid file)."""
    out: dict[str, list[Any]] = {}
    for layer in layers:
        out |= dict(layer)
    return out


def task_groups(values: Sequence[str]) -> list[tuple[tuple[str, ...], bool]]:
    """Task specs -> (tasks, multitask) per unit: a slug -> itself; ``each`` -> every task; ``all`` -> one group."""
    groups: list[tuple[tuple[str, ...], bool]] = []
    for v in values:
        new = [(tuple(task_names()), True)] if v == ALL else [((t,), False) for t in (task_names() if v == EACH
                                                                                       else [v])]
        groups += [g for g in new if g not in groups]
    return groups


@dataclass(frozen=True)
class GridPoint:
    """One unit of a grid: ``config`` (one encoder, one task group, one seed) and ``point``, the values of the
    other swept settings (``{}`` when only encoders, tasks and seeds vary)."""

    config: KitchenRunConfig
    point: tuple[tuple[str, Any], ...]

    def label(self) -> str:
        """e.g. ``mount_shift=0.1 demos=10`` (empty when nothing but encoders, tasks and seeds vary)."""
        return " ".join(f"{k}={_show(k, v)}" for k, v in self.point)


def _show(name: str, value: Any) -> str:
    show = settings(KitchenRunConfig).get(name, (None, None))[1]
    return show.show(value) if show is not None and show.show is not None else str(value)


def expand_grid(axes: Mapping[str, list[Any]], base: KitchenRunConfig | None = None) -> list[GridPoint]:
    """One ``GridPoint`` per unit, seeds outermost, then the other settings, encoders, and tasks innermost (so
    units running side by side tend to need different demos). Each config passes ``check_settings``."""
    base = base or KitchenRunConfig()
    seeds = axes.get("seeds", list(base.seeds))
    encoders = axes.get("encoder", [base.encoder])
    groups = task_groups(axes.get(TASK_KEY, [ALL] if base.multitask else list(base.tasks)))
    multitask_varies = len({m for _, m in groups}) > 1
    others = {k: v for k, v in axes.items() if k not in _UNIT_AXES}
    varied = [k for k, v in others.items() if len(v) > 1]
    out = []
    for seed, combo, encoder, (tasks, multi) in itertools.product(
            seeds, itertools.product(*others.values()), encoders, groups):
        fixed = dict(zip(others, combo))
        cfg = replace(base, encoder=encoder, tasks=tasks, multitask=multi, seeds=(seed,), **fixed)
        check_settings(cfg)
        point = tuple((k, fixed[k]) for k in varied) + ((("multitask", multi),) if multitask_varies else ())
        out.append(GridPoint(cfg, point))
    return out
