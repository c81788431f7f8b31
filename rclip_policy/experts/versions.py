"""The scripted experts' versions: one table from a version name (``--expert v2``) to what it changes.

A version is a set of script options per task (``ExpertVersion.options``), on top of the task's own
``expert_options`` (``envs.tasks``); a task it does not name runs the original script. A demonstration, a ceiling
row and everything trained on them depend on the expert, so the version keys the demo datasets
(``data.demos.DemoConfig.name``) and the run ids (``pipeline.identity.run_config``) -- but only where it changes
the task (``demo_expert``): every record, table and dataset made before versions existed was made with ``v1`` and
keeps its name and run id under ``--expert v1``, and under ``v2`` too for the tasks ``v2`` leaves as they were (the
same episodes, bit for bit). ``docs/experts-and-demos.md`` says which version made which table.

- ``v1``: the original scripts (every committed table up to the issue-30 fix).
- ``v2`` (the default): reaches what ``v1`` could not at the +-10 cm mount shift (``experiments/expert-ceiling/``).
  The stove knob is pinched with the approach axis along the knob's axis (``v1`` kept the reset orientation,
  tilted by the reset's joint noise, and drove the wrist into its limit on near and far mounts). The microwave's
  handle bar is grasped 10 cm above its site (nearer the shoulder), with the gripper yawed 30% of the way towards
  the handle and approaching along its own axis (``v1``'s grasp pose lay up to 7 cm beyond the arm's reach when
  the mount moved away from the microwave). The left door, the slide cabinet and the light switch are ``v1``'s.

This module imports nothing heavy (no MuJoCo), so configs and the CLI read it anywhere.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from rclip_policy.common.errors import UnknownNameError
from rclip_policy.envs.tasks import get_task

__all__ = ["ExpertVersion", "EXPERTS", "ORIGINAL_EXPERT", "DEFAULT_EXPERT", "get_expert", "expert_names",
           "demo_expert", "has_versions"]


@dataclass(frozen=True)
class ExpertVersion:
    """One version of the scripted experts.

    Attributes:
        name: the version's name (``v1``, ``v2``).
        options: per task slug, keyword options of its script (``experts.scripted.SCRIPTS``) that this version
            sets; the tasks it does not name run the original script.
    """

    name: str
    options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict, hash=False)

    def script_options(self, task: str) -> dict[str, Any]:
        return dict(self.options.get(task, {}))


EXPERTS: dict[str, ExpertVersion] = {
    v.name: v
    for v in (
        ExpertVersion("v1"),
        ExpertVersion("v2", {
            "turn_on_stove": {"along_axis": True},
            "open_microwave": {"grasp_height": 0.1, "yaw": 0.3, "pre_along_approach": True},
        }),
    )
}
ORIGINAL_EXPERT = "v1"  # what every record made before versions existed used: left out of names and run ids
DEFAULT_EXPERT = "v2"  # what new demos, ceilings and runs use


def expert_names() -> list[str]:
    return list(EXPERTS)


def get_expert(name: str | ExpertVersion) -> ExpertVersion:
    """The version called ``name`` (an ``ExpertVersion`` is returned as it is); unknown names list the valid ones."""
    if isinstance(name, ExpertVersion):
        return name
    try:
        return EXPERTS[name]
    except KeyError:
        raise UnknownNameError(f"unknown expert version {name!r}; valid versions: {', '.join(EXPERTS)}") from None


def demo_expert(version: str, tasks: Iterable[str]) -> str:
    """The version that the demonstrations and ceilings of ``tasks`` depend on: ``version`` when it changes any
    of them, else ``ORIGINAL_EXPERT`` (the same episodes, so the same dataset names and run ids)."""
    v = get_expert(version)
    return v.name if any(v.script_options(get_task(t).slug) for t in tasks) else ORIGINAL_EXPERT


def has_versions(task: str) -> bool:
    """Whether some version changes ``task``'s script (False for a slug not in the registry: a record of a
    plug-in task that is not loaded)."""
    return any(v.script_options(task) for v in EXPERTS.values())
