"""Randomised renders of the demonstrations for the policy: ``rclip-bench kitchen --demo-shift SPEC``.

The other half of policy-side robustness beside ``--augment`` (issue 30): instead of 2-D image augmentations of the
canonical frames, each demonstration is rendered again, K times, under a small random camera move, light change and
surface recolouring (the evaluation shifts' own classes, ``envs.shifts``, at magnitudes drawn inside a TRAINING
range). The scripted expert is state-based and seeded by the reset seed, and these shifts change no physics, so a
render is the same states and actions with other pixels (``data.demo_renders`` checks it for every render).

* :class:`DemoShift`: the spec, a typed dataclass; ``DemoShift.parse("camera=0.005,light=0.2,views=2")`` reads
  the text form; ``label`` is its canonical text (``none``: the default, no renders).
* :data:`DEMO_SHIFT_LIMITS`: the largest magnitude each allowed family may be randomised to. They stay well inside
  the evaluation's held-out shifts (``pretrain.shift_ranges.heldout_views``: camera=0.05, light=0.6, texture=0.5;
  the robustness table's light=0.5), so a policy is never trained on the part it is tested on as held out.
* :func:`view_shift`: the shift set of one (task, demo seed, view): each family's magnitude drawn uniformly in
  [0, max], its draws (direction, colours) from generators of its own (:class:`SeededShiftSet`), never the
  evaluation shifts' ``[reset seed, key]`` streams.

Nothing here imports MuJoCo or torch (the CLI parses the spec before any heavy import).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from rclip_policy.common.errors import UnknownNameError
from rclip_policy.envs.shifts import SHIFTS, ShiftScene, ShiftSet

__all__ = ["DemoShift", "DEMO_SHIFT_LIMITS", "NO_DEMO_SHIFT", "demo_shift_label", "SeededShiftSet", "view_shift",
           "view_magnitudes"]

NO_DEMO_SHIFT = "none"
_RENDERS_FORMAT = 1  # bump when the same spec would render other views (part of the views dataset's identity)
_STREAM = 0x64656D6F  # 'demo': separates these draws from every other generator seeded with a task and a seed

# The training range: the largest magnitude of each family a demo render may get (the families' units:
# envs.shifts). The evaluation's shifts are camera=0.003 / 0.05, light=0.1 / 0.5, texture=0.15 / 0.5; the held-out
# ones (0.05, 0.5-0.6, 0.5) lie 5x, 1.7x and 2.5x beyond these limits, the mild ones inside.
DEMO_SHIFT_LIMITS: dict[str, float] = {
    "camera": 0.01,  # 1 cm and 1 degree of pan / tilt (held out: 5 cm and 5 degrees)
    "light": 0.3,  # intensity x [0.7, 1.3], colour +-15%, direction +-18 degrees (held out: 0.5 / 0.6)
    "texture": 0.2,  # colour blend 0.2, 20% of the surfaces another material (held out: 0.5)
}
# distractor: held out wholly (no pretraining or training scene holds them); kettle: changes the state
_REFUSED = {"distractor": "held out for evaluation: no scene the encoders or policies train on holds distractors",
            "kettle": "it moves the kettle, a change of the state: the expert's actions would not be the demo's"}


def _limits_text() -> str:
    return ", ".join(f"{k} <= {v:g}" for k, v in DEMO_SHIFT_LIMITS.items())


def _num(x: float) -> str:
    return np.format_float_positional(float(x), trim="-")  # no exponent: labels and dataset names stay plain


@dataclass(frozen=True)
class DemoShift:
    """How the demonstrations are rendered again for the policy (all maxima 0: none, the default).

    Attributes:
        camera / light / texture: the largest magnitude of each family (``envs.shifts`` units); a render's
            magnitude is drawn uniformly in [0, max] per (task, demo, view). At most ``DEMO_SHIFT_LIMITS``.
        views: K, the randomised renders of every demo (each rendered, checked and encoded once, then cached).
        seed: seeds the draws with the task, the demo's reset seed and the view index.
    """

    camera: float = 0.0
    light: float = 0.0
    texture: float = 0.0
    views: int = 2
    seed: int = 0

    def __post_init__(self) -> None:
        for name, limit in DEMO_SHIFT_LIMITS.items():
            value = getattr(self, name)
            if not 0 <= value <= limit:  # also refuses NaN
                raise ValueError(f"--demo-shift {name}={value:g} is outside the training range [0, {limit:g}] "
                                 f"(limits: {_limits_text()}; beyond them lie the evaluation's held-out shifts, "
                                 "docs/demo-randomisation.md)")
        if self.views < 1 or self.seed < 0:
            raise ValueError(f"--demo-shift views must be >= 1 and seed >= 0, got views={self.views}, seed={self.seed}")
        if not self.active and (self.views, self.seed) != (2, 0):
            raise ValueError(f"--demo-shift views={self.views},seed={self.seed} randomises nothing: give a family "
                             f"({_limits_text()}), or '{NO_DEMO_SHIFT}'")

    @property
    def families(self) -> dict[str, float]:
        """Family -> max, for the families this spec randomises (registry order)."""
        return {n: getattr(self, n) for n in DEMO_SHIFT_LIMITS if getattr(self, n) > 0}

    @property
    def active(self) -> bool:
        """Whether any demo is rendered again (False: the default, today's training on the canonical demos)."""
        return bool(self.families)

    @property
    def label(self) -> str:
        """The canonical text: the families' maxima in registry order, then ``views`` (always), then ``seed`` (when
        not 0): ``camera=0.005,light=0.2,views=2``; ``none`` for the default."""
        if not self.active:
            return NO_DEMO_SHIFT
        parts = [f"{n}={_num(v)}" for n, v in self.families.items()] + [f"views={self.views}"]
        return ",".join(parts + ([f"seed={self.seed}"] if self.seed else []))

    @property
    def slug(self) -> str:
        """The label for a dataset name (letters, digits, '_' and '-' only): ``camera0p005_light0p2_views2``."""
        return self.label.replace("=", "").replace(".", "p").replace(",", "_")

    def identity(self) -> dict[str, Any]:
        """What the renders depend on (the views dataset's metadata, so the feature cache's key)."""
        return {"renders_format": _RENDERS_FORMAT} | {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def parse(cls, text: str | DemoShift) -> DemoShift:
        """``"camera=0.005,light=0.2,views=2"`` -> a spec: comma-separated ``key=value`` pairs (``none`` starts
        over). ``UnknownNameError`` for an unknown or refused family or key (listing the valid ones and their
        limits), ``ValueError`` for a bad value or one beyond the training range."""
        if isinstance(text, DemoShift):
            return text
        kw: dict[str, Any] = {}
        for item in (p.strip() for p in str(text).split(",")):
            if item in ("", NO_DEMO_SHIFT):
                kw = {} if item else kw
                continue
            key, sep, value = (s.strip() for s in item.partition("="))
            if key in _REFUSED or key not in _KEYS or not sep:
                why = (f"{key!r} is refused ({_REFUSED[key]})" if key in _REFUSED else
                       f"{key!r} needs a value ({key}=...)" if key in _KEYS else f"unknown key {key!r}")
                raise UnknownNameError(f"--demo-shift: {why}; valid: family=max with {_limits_text()}, views=K "
                                       f"(default 2), seed=S (default 0), e.g. 'camera=0.005,light=0.2,views=2', "
                                       f"or '{NO_DEMO_SHIFT}'")
            try:
                kw[key] = int(value) if key in ("views", "seed") else float(value)
            except ValueError:
                raise ValueError(f"--demo-shift {key}={value!r}: {key} must be "
                                 f"{'an integer' if key in ('views', 'seed') else 'a number'}") from None
        return cls(**kw)


_KEYS = tuple(f.name for f in fields(DemoShift))


def demo_shift_label(text: str | DemoShift) -> str:
    """The canonical label of a ``--demo-shift`` spec (``KitchenRunConfig.demo_shift`` holds it)."""
    return DemoShift.parse(text).label


# ------------------------------------------------------------------------------------------------ the draws
def _entropy(spec: DemoShift, task: str, seed: int, view: int) -> tuple[int, ...]:
    # the task, the demo's reset seed and the view: independent of the demos' order and of the worker count
    return (_STREAM, spec.seed, zlib.crc32(task.encode()), int(seed), int(view))


def view_magnitudes(spec: DemoShift, task: str, seed: int, view: int) -> dict[str, float]:
    """Family -> this render's magnitude, uniform in [0, max] (one generator per (spec seed, task, demo, view))."""
    rng = np.random.default_rng(_entropy(spec, task, seed, view))
    return {name: float(rng.uniform(0.0, top)) for name, top in spec.families.items()}


@dataclass(frozen=True)
class SeededShiftSet(ShiftSet):
    """A ``ShiftSet`` whose draws come from its own ``entropy`` instead of the env's reset seed: the renders of
    one demo (one reset seed) get independent camera directions, light turns and colours per view."""

    entropy: tuple[int, ...] = field(default=())

    def apply(self, scene: ShiftScene, seed: int) -> None:  # noqa: ARG002 - the reset seed is not used: see above
        for s in self.shifts:
            s.apply(scene, np.random.default_rng([*self.entropy, s.key]))


def view_shift(spec: DemoShift, task: str, seed: int, view: int) -> SeededShiftSet:
    """The shift set of render ``view`` of the demo of reset seed ``seed`` (the env applies it at that reset)."""
    mags = view_magnitudes(spec, task, seed, view)
    return SeededShiftSet(tuple(SHIFTS[n](m) for n, m in mags.items()), entropy=_entropy(spec, task, seed, view))
