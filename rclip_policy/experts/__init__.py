"""Scripted experts over privileged simulator state (IK on the end-effector site), their versions and scoring.

``versions`` (the ``--expert`` table) imports no MuJoCo, so configs read it cheaply; the scripts and the scoring
are imported on first use of their names here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rclip_policy.common.lazy import lazy_exports
from rclip_policy.experts.versions import DEFAULT_EXPERT, EXPERTS, ORIGINAL_EXPERT, ExpertVersion, get_expert

_EXPORTS = {"ExpertScore": "evaluate", "score_expert": "evaluate", "ScriptedExpert": "scripted",
            "make_expert": "scripted"}
__all__ = [*_EXPORTS, "ExpertVersion", "EXPERTS", "DEFAULT_EXPERT", "ORIGINAL_EXPERT", "get_expert"]

if TYPE_CHECKING:
    from rclip_policy.experts.evaluate import ExpertScore, score_expert
    from rclip_policy.experts.scripted import ScriptedExpert, make_expert

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
