"""Scripted experts over privileged simulator state (IK on the end-effector site), their versions and scoring.

``versions`` (the ``--expert`` table) imports no MuJoCo, so configs read it cheaply; the scripts and the scoring
are imported on first use of their names here.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from rclip_policy.experts.versions import DEFAULT_EXPERT, EXPERTS, ORIGINAL_EXPERT, ExpertVersion, get_expert

__all__ = ["ExpertScore", "ScriptedExpert", "make_expert", "score_expert", "ExpertVersion", "EXPERTS",
           "DEFAULT_EXPERT", "ORIGINAL_EXPERT", "get_expert"]

_LAZY = {"ExpertScore": "evaluate", "score_expert": "evaluate", "ScriptedExpert": "scripted",
         "make_expert": "scripted"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(f"rclip_policy.experts.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'rclip_policy.experts' has no attribute {name!r}")
