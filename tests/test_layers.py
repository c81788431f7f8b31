"""The package's layers: no import cycle anywhere in ``rclip_policy``, and the reporting side (``eval/``) runs
without torch and MuJoCo (docs/layout.md)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "rclip_policy"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def _imports(tree: ast.AST, package: str, level_base: str) -> set[str]:
    """Every module named by an import anywhere in ``tree`` (functions included, ``if TYPE_CHECKING:`` not)."""
    out: set[str] = set()
    stack = [tree]
    while stack:
        node = stack.pop()
        if _is_type_checking(node):
            continue
        stack.extend(ast.iter_child_nodes(node))
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = level_base.split(".")
                base = ".".join(parts[:len(parts) - node.level + 1] + ([node.module] if node.module else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (lazy imports in functions count: they are edges too)."""
    files = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        base = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        graph[name] = {m for m in _imports(ast.parse(path.read_text()), name, base) if m in files and m != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert len(graph) > 120 and "rclip_policy.pipeline.run" in graph
    assert cycles(graph) == []


def test_the_reporting_side_needs_neither_torch_nor_mujoco(tmp_path):
    """Every module of eval/ imports, and a committed table rebuilds, with torch and MuJoCo never imported."""
    bundle = PACKAGE.parent / "results" / "kitchen-planning" / "records.jsonl"
    code = f"""
import importlib, pkgutil, sys
import rclip_policy.eval as E
for m in pkgutil.iter_modules(E.__path__):
    importlib.import_module("rclip_policy.eval." + m.name)
from rclip_policy.eval.records import load_records
from rclip_policy.eval.tables import build_tables
build_tables(load_records([{str(bundle)!r}]), {str(tmp_path)!r})
bad = [m for m in ("torch", "mujoco", "rclip_policy.envs.kitchen", "rclip_policy.rollouts") if m in sys.modules]
print(bad)
sys.exit(1 if bad else 0)
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert (tmp_path / "main.md").is_file()


def test_the_table_command_needs_neither_torch_nor_mujoco(tmp_path):
    """`rclip-bench table` through the CLI (which loads every command module) rebuilds a committed table with torch
    and MuJoCo never imported: run settings and the shift specs read without them (envs.tasks, envs.shifts)."""
    bundle = PACKAGE.parent / "results" / "kitchen-planning" / "records.jsonl"
    code = f"""
import sys
from rclip_policy.cli import app
code = app(["table", {str(bundle)!r}, "--out", {str(tmp_path)!r}], standalone_mode=False)
bad = [m for m in ("torch", "mujoco", "rclip_policy.envs.kitchen", "rclip_policy.envs.render") if m in sys.modules]
print(code, bad)
sys.exit(1 if bad or code else 0)
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         cwd=PACKAGE.parent)
    assert res.returncode == 0, res.stdout + res.stderr
    assert (tmp_path / "main.md").is_file()
