"""Augmented views of demonstration frames for the policy: ``rclip-bench kitchen --augment SPEC``.

The policy half of robustness (issue 30): a policy trained on the canonical frames only has never seen a frame that
differs from them. With ``--augment``, every demonstration frame gets K augmented views (a random shift of a few
pixels with the border pixels repeated, as DrQ's replicate-padded random shift; colour jitter; optionally a small
zoom, roll or blur), made by the batched augmentation of the encoder build (``rclip_policy.encoders.augment``)
BEFORE the frozen encoder. The views are encoded once and cached beside the demo features (the feature cache's key
holds the spec: ``DemoAugment.feature_identity``), and BC (and, by default, the LIV head) trains on them.

* :class:`DemoAugment`: the spec, a typed dataclass; ``DemoAugment.parse("drq,views=8")`` reads the text form
  (preset names and ``key=value`` pairs, comma-separated, applied left to right; unknown keys or presets fail
  with the valid ones); ``label`` is the canonical text (``none`` for the default, no augmentation).
* :data:`AUGMENT_PRESETS`: the named specs (``none``, ``drq``, ``color``); they compose: ``drq,color``.
* :class:`DemoViews`: the K views of a list of episodes as a lazy sequence of episodes (view-major), what the
  feature cache encodes on a miss; :func:`augment_episode` makes one view.

Nothing here imports torch at module level (the spec is parsed by the CLI before any heavy import).
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from rclip_policy.common.errors import UnknownNameError

if TYPE_CHECKING:
    from rclip_policy.data.episodes import Episode
    from rclip_policy.encoders.augment import AugmentConfig

__all__ = ["DemoAugment", "AUGMENT_PRESETS", "NO_AUGMENT", "augment_label", "DemoViews", "augment_episode"]

NO_AUGMENT = "none"
PER_CHOICES = ("frame", "episode")
_CHUNK = 64  # frames augmented per torch call (bounds the float copies of a long episode)
_VIEWS_FORMAT = 1  # bump when the same spec would make other views (part of the feature-cache key)


@dataclass(frozen=True)
class DemoAugment:
    """How the demonstration frames are augmented for the policy (all ranges 0: none, the default).

    Each range is drawn uniformly per frame (``per=frame``) or once per episode view (``per=episode``).

    Attributes:
        shift: largest translation in pixels of the rendered frame, per axis (DrQ: 4); sub-pixel, border pixels
            repeated (replicate padding).
        scale: largest zoom, relative (0.03 = 3% in or out).
        rotate: largest in-plane rotation, degrees.
        brightness / contrast / saturation: multiplicative factors in [1 - x, 1 + x] (colour jitter).
        gain: per-channel colour gains in [1 - x, 1 + x] (a colour cast).
        blur: probability of a Gaussian blur; blur_sigma: its largest sigma, in pixels.
        views: K, the augmented views made of every demo frame (encoded once and cached).
        per: ``frame`` (every frame its own draw, as DrQ) or ``episode`` (one draw per view of an episode, held for
            all its frames: a fixed small camera move / light change, as the evaluation shifts are).
        seed: seeds the draws (with the task, the demo's reset seed and the view index): the same spec gives the
            same views on any machine and batch size.
        clean: BC also trains on the unaugmented frames (one more view per frame); 0: on the K views only.
        liv: the LIV head trains on the same frames as BC (1) or on the unaugmented ones only (0).
    """

    shift: float = 0.0
    scale: float = 0.0
    rotate: float = 0.0
    brightness: float = 0.0
    contrast: float = 0.0
    saturation: float = 0.0
    gain: float = 0.0
    blur: float = 0.0
    blur_sigma: float = 1.0
    views: int = 4
    per: str = "frame"
    seed: int = 0
    clean: bool = True
    liv: bool = True

    def __post_init__(self) -> None:
        for f in _RANGES + ("blur_sigma",):
            if not getattr(self, f) >= 0:  # `not >=` also refuses NaN
                raise ValueError(f"--augment {f} must be >= 0, got {getattr(self, f)}")
        if self.blur > 1:
            raise ValueError(f"--augment blur is a probability in [0, 1], got {self.blur}")
        if self.views < 1 or self.seed < 0:
            raise ValueError(f"--augment views must be >= 1 and seed >= 0, got views={self.views}, seed={self.seed}")
        if self.per not in PER_CHOICES:
            raise ValueError(f"--augment per must be one of {', '.join(PER_CHOICES)}, got {self.per!r}")
        if not self.active and self._pairs(_CHOICES):  # e.g. views=8 alone
            raise ValueError(f"--augment {self._pairs()!r} augments nothing: give a range ({', '.join(_RANGES)}) "
                             f"or a preset ({', '.join(AUGMENT_PRESETS)}), or '{NO_AUGMENT}' (`clean` / `liv` "
                             "alone choose what trains on --demo-shift's renders)")

    @property
    def active(self) -> bool:
        """Whether any frame is changed (False: the default, today's training on the canonical frames only)."""
        return any(getattr(self, f) for f in _RANGES)

    @property
    def choices_only(self) -> bool:
        """Nothing augmented, but ``clean`` / ``liv`` away from 1: a choice among ``--demo-shift``'s renders
        (``liv=0``: the LIV head trains on the clean demos only; ``clean=0``: BC on the renders only)."""
        return not self.active and bool(self._pairs())

    def _pairs(self, skip: tuple[str, ...] = ()) -> str:
        out = []
        for f in fields(self):
            value = getattr(self, f.name)
            if value != f.default and f.name not in skip:
                out.append(f"{f.name}={_show(value)}")
        return ",".join(out)

    @property
    def label(self) -> str:
        """The canonical text: the settings away from their defaults (``shift=4,views=4``, ``liv=0``), or
        ``none``."""
        return self._pairs() or NO_AUGMENT  # an active spec always has pairs

    def feature_identity(self) -> dict[str, Any] | None:
        """What the views' features depend on (the feature cache's key; ``clean`` and ``liv`` only choose what is
        trained on); None when nothing is augmented."""
        if not self.active:
            return None
        return {"views_format": _VIEWS_FORMAT} | {f.name: getattr(self, f.name) for f in fields(self)
                                                   if f.name not in ("clean", "liv")}

    def augment_config(self, side: int) -> AugmentConfig:
        """The build's ``AugmentConfig`` of these ranges for frames ``side`` pixels wide (shift: pixels -> fraction)."""
        from rclip_policy.encoders.augment import AugmentConfig  # noqa: PLC0415 - torch

        return AugmentConfig(shift=self.shift / side, scale=self.scale, rotate_deg=self.rotate,
                             brightness=self.brightness, contrast=self.contrast, saturation=self.saturation,
                             channel_gain=self.gain, blur_p=self.blur, blur_sigma=self.blur_sigma)

    @classmethod
    def parse(cls, text: str | DemoAugment) -> DemoAugment:
        """``"drq"``, ``"shift=4,brightness=0.3,views=4"``, ``"drq,color,views=8"`` -> a spec: comma-separated
        preset names and ``key=value`` pairs, applied left to right. ``UnknownNameError`` for an unknown key or
        preset (listing the valid ones), ``ValueError`` for a bad value."""
        if isinstance(text, DemoAugment):
            return text
        kw: dict[str, Any] = {}
        for item in (p.strip() for p in str(text).split(",")):
            if not item:
                continue
            key, sep, value = (s.strip() for s in item.partition("="))
            if not sep:
                if key not in AUGMENT_PRESETS:
                    raise UnknownNameError(f"--augment: unknown preset {key!r}; presets: "
                                           f"{', '.join(AUGMENT_PRESETS)}; or key=value with keys: {', '.join(_KEYS)}")
                kw = {} if key == NO_AUGMENT else kw | AUGMENT_PRESETS[key]
                continue
            if key not in _KEYS:
                raise UnknownNameError(f"--augment: unknown key {key!r}; valid keys: {', '.join(_KEYS)} "
                                       f"(or a preset: {', '.join(AUGMENT_PRESETS)})")
            kw[key] = _convert(key, value)
        return cls(**kw)


_RANGES = ("shift", "scale", "rotate", "brightness", "contrast", "saturation", "gain", "blur")
_CHOICES = ("clean", "liv")  # what is trained on, not how a frame is changed
_KEYS = tuple(f.name for f in fields(DemoAugment))
_TYPES = {f.name: type(f.default) for f in fields(DemoAugment)}

# Named specs (their values, not their names, enter run ids and cache keys: `drq` and `shift=4` are one run).
AUGMENT_PRESETS: dict[str, dict[str, Any]] = {
    NO_AUGMENT: {},
    # DrQ's random shift: +-4 px (of 84 there, of 128 here), 4 views per frame
    "drq": {"shift": 4.0, "views": 4},
    # colour jitter around the evaluation's light shifts (light=0.1 .. 0.5 scale the lights by 10-50%)
    "color": {"brightness": 0.3, "contrast": 0.2, "saturation": 0.2, "gain": 0.1, "views": 4},
}


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return str(int(value))
    return f"{value:g}" if isinstance(value, float) else str(value)


def _convert(key: str, text: str) -> Any:
    kind = _TYPES[key]
    try:
        if kind is bool:
            if text.lower() not in ("0", "1", "true", "false"):
                raise ValueError
            return text.lower() in ("1", "true")
        if kind is int:
            return int(text)
        return kind(text)
    except ValueError:
        what = {bool: "0 or 1", int: "an integer", float: "a number", str: "text"}[kind]
        raise ValueError(f"--augment {key}={text!r}: {key} must be {what}") from None


def augment_label(text: str | DemoAugment) -> str:
    """The canonical label of an ``--augment`` spec (``KitchenRunConfig.augment`` holds it): ``none`` or the
    settings away from their defaults, presets expanded."""
    return DemoAugment.parse(text).label


# ------------------------------------------------------------------------------------------------- the views
def _rng(spec: DemoAugment, ep: Episode, view: int) -> np.random.Generator:
    # the task, the demo's reset seed and the view: independent of the episodes' order and of the batch size
    return np.random.default_rng([spec.seed, zlib.crc32(ep.task.encode()), int(ep.seed), view])


def augment_episode(ep: Episode, spec: DemoAugment, view: int) -> Episode:
    """View ``view`` of ``ep``: its frames (and the task object's masks, moved alike) augmented by ``spec``."""
    from rclip_policy.encoders.augment import augment_uint8, draw_params, tile_params  # noqa: PLC0415 - torch

    n, cfg = len(ep.rgb), spec.augment_config(int(ep.rgb.shape[2]))
    rng = _rng(spec, ep, view)
    params = tile_params(draw_params(rng, 1, cfg), n) if spec.per == "episode" else draw_params(rng, n, cfg)
    rgb, mask = [], []
    for lo in range(0, n, _CHUNK):
        p = type(params)(*(getattr(params, f.name)[lo:lo + _CHUNK] for f in dataclasses.fields(params)))
        r, m = augment_uint8(ep.rgb[lo:lo + _CHUNK], ep.mask[lo:lo + _CHUNK], p)
        rgb.append(r)
        mask.append(m)
    return replace(ep, rgb=np.concatenate(rgb), mask=np.concatenate(mask))


class DemoViews(Sequence):
    """The ``spec.views`` augmented views of ``episodes``, view-major (item ``k * len(episodes) + i`` is view k of
    episode i), made on access: a cache miss encodes them one at a time, never holding all the frames."""

    def __init__(self, episodes: Sequence[Episode], spec: DemoAugment) -> None:
        if not spec.active:
            raise ValueError("DemoViews needs an active --augment spec (this one augments nothing)")
        self.episodes, self.spec = episodes, spec

    def __len__(self) -> int:
        return self.spec.views * len(self.episodes)

    def __getitem__(self, i: int) -> Episode:  # type: ignore[override] - ints only: the feature cache iterates
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        view, e = divmod(i % len(self), len(self.episodes))
        return augment_episode(self.episodes[e], self.spec, view)
