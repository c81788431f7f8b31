"""Lazy re-exports for package ``__init__`` modules (PEP 562): a name is imported from its submodule on first
use, so importing one light submodule (say ``pipeline.config`` for the CLI's argument checks) does not import the
heavy ones (torch, scipy) that the package re-exports."""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` whose ``exports`` map a public name to its submodule's name.

    Use: ``__getattr__, __dir__ = lazy_exports(__name__, {"KitchenRunConfig": "config", ...})``.
    """

    def __getattr__(name: str) -> Any:  # noqa: N807 - the module hook's name
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(f"{package}.{module}"), name)
        setattr(sys.modules[package], name, value)  # later lookups skip this function
        return value

    def __dir__() -> list[str]:  # noqa: N807
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__
