"""The special rows of the tables, named once: the ceilings and floors that are not an encoder.

A row is the ``encoder`` field of its records. ``kitchen`` has two baselines, ``expert`` (the scripted expert
itself on the test seeds: the ceiling) and ``proprio`` (BC on proprioception alone: the floor); ``plan`` has
``oracle`` (MPPI on the simulator's true distance to the goal: the ceiling) and ``warm-start`` (the warm start
executed alone: the floor). Everything else is an encoder row. No torch, no MuJoCo: the tables read this.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["CEILING", "FLOOR", "PLAN_CEILING", "PLAN_FLOOR", "KITCHEN_BASELINES", "SPECIAL_ROWS", "row_role",
           "row_label", "policy_row"]

CEILING = "expert"  # the scripted expert's records (kitchen's ceiling row)
FLOOR = "proprio"  # proprioception-only BC records (kitchen's floor row)
PLAN_CEILING = "oracle"  # planning records with the oracle reward (plan's ceiling)
PLAN_FLOOR = "warm-start"  # planning records that execute the warm start alone (plan's floor)

KITCHEN_BASELINES = (CEILING, FLOOR)  # what `kitchen --encoder` takes besides encoder names
SPECIAL_ROWS = (CEILING, PLAN_CEILING, FLOOR, PLAN_FLOOR)  # the tables put them after the encoder rows, in this order

_ROLES = {CEILING: "ceiling", PLAN_CEILING: "ceiling", FLOOR: "floor", PLAN_FLOOR: "floor"}
_LABELS = {CEILING: "expert (ceiling)", FLOOR: "proprio (floor)", PLAN_CEILING: "oracle reward (ceiling)",
           PLAN_FLOOR: "warm start only (floor)"}


def row_role(row: str) -> str:
    """``ceiling``, ``floor`` or ``encoder`` (the ``role`` column of the CSV tables)."""
    return _ROLES.get(row, "encoder")


def row_label(row: str) -> str:
    """How a table shows the row: ``expert (ceiling)``, ``proprio (floor)``, ...; an encoder row as it is."""
    return _LABELS.get(row, row)


def policy_row(encoder: str, config: Mapping[str, Any]) -> str:
    """The table row of a record: its encoder, then each policy-side training option the record's run config
    sets away from its default (``alpha +demo-shift camera=0.006,light=0.2,texture=0.2,views=2``).

    Those options (``--augment``, ``--demo-shift``, ``--bc-noise``, ``--bc-norm``) train another policy from the
    same frozen encoder, so an ablation is a row of its own beside the encoder's plain row (paired against it on
    the shared test episodes) instead of a collision in the plain row's cells. The run config holds an option
    only when it is not the default (``pipeline.identity.run_config``), so every earlier record keeps its row.
    """
    parts = [encoder]
    if config.get("augment"):
        parts.append(f"+augment {config['augment']}")
    if config.get("demo_shift"):
        parts.append(f"+demo-shift {config['demo_shift']}")
    bc = config.get("bc") or {}
    if bc.get("input_noise"):
        parts.append(f"+bc-noise {bc['input_noise']:g}")
    if bc.get("normalise", "dim") != "dim":
        parts.append(f"+bc-norm {bc['normalise']}")
    return " ".join(parts)
