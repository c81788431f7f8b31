"""Scripted experts over privileged simulator state (IK on the end-effector site) and their scoring."""

from rclip_policy.experts.evaluate import ExpertScore, score_expert
from rclip_policy.experts.scripted import ScriptedExpert, make_expert

__all__ = ["ExpertScore", "ScriptedExpert", "make_expert", "score_expert"]
