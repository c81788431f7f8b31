"""The kitchen objects the pretraining captions talk about, with the joint values of their two states."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["KitchenObject", "OBJECTS", "object_index"]


@dataclass(frozen=True)
class KitchenObject:
    """An object with a binary state that a caption can name.

    Attributes:
        name: the noun phrase used in captions ("microwave", "left door", ...).
        bodies: root bodies of its mask (see ``rclip_policy.envs.render.object_geom_ids``).
        qpos: qpos indices its state sets (first one is the main joint).
        states: the two state words, first = the "active" state (open / on / right).
        active: range of the main joint in the active state; ``inactive`` likewise.
        coupled: (index, factor) pairs: qpos[index] = factor * main joint value (e.g. the light block).
    """

    name: str
    bodies: tuple[str, ...]
    qpos: tuple[int, ...]
    states: tuple[str, str]
    active: tuple[float, float]
    inactive: tuple[float, float]
    coupled: tuple[tuple[int, float], ...] = ()


OBJECTS: tuple[KitchenObject, ...] = (
    KitchenObject("microwave", ("microwave",), (22,), ("open", "closed"), (-1.6, -0.6), (-0.05, 0.0)),
    KitchenObject("left door", ("hingeleftdoor",), (20,), ("open", "closed"), (-1.5, -0.8), (-0.05, 0.0)),
    KitchenObject("right door", ("hingerightdoor",), (21,), ("open", "closed"), (0.8, 1.5), (0.0, 0.05)),
    KitchenObject("cabinet", ("slidecabinet",), (19,), ("open", "closed"), (0.25, 0.44), (0.0, 0.03)),
    KitchenObject("light", ("lightswitchbaseroot",), (17, 18), ("on", "off"), (-0.7, -0.45), (-0.05, 0.0), ((18, 0.0714),)),
    KitchenObject("stove", ("knob 4",), (15, 16), ("on", "off"), (-1.5, -0.7), (-0.05, 0.0), ((16, 0.0),)),
    # The kettle's "state" is where it stands: on the left (its reset place) or the right back burner.
    KitchenObject("kettle", ("kettle",), (23,), ("on the right", "on the left"), (0.15, 0.19), (-0.29, -0.25)),
)


def object_index(name: str) -> int:
    for i, obj in enumerate(OBJECTS):
        if obj.name == name:
            return i
    raise KeyError(f"unknown object {name!r}; objects: {', '.join(o.name for o in OBJECTS)}")
