"""The special rows of the tables, named once: the ceilings and floors that are not an encoder.

A row is the ``encoder`` field of its records. ``kitchen`` has two baselines, ``expert`` (the scripted expert
itself on the test seeds: the ceiling) and ``proprio`` (BC on proprioception alone: the floor); ``plan`` has
``oracle`` (MPPI on the simulator's true distance to the goal: the ceiling) and ``warm-start`` (the warm start
executed alone: the floor). Everything else is an encoder row. No torch, no MuJoCo: the tables read this.
"""

from __future__ import annotations

__all__ = ["CEILING", "FLOOR", "PLAN_CEILING", "PLAN_FLOOR", "KITCHEN_BASELINES", "SPECIAL_ROWS", "row_role",
           "row_label"]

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
