"""Errors raised by the encoder family (kept in one module so that every other module can import them)."""

from __future__ import annotations

from rclip_policy.envs.tasks import UnknownNameError

__all__ = ["UnknownNameError", "MissingWeightsError", "WeightsUnavailableError", "CheckpointError"]


class MissingWeightsError(FileNotFoundError):
    """A ``shipped:`` (or ``file:``) checkpoint that is not on disk."""


class WeightsUnavailableError(RuntimeError):
    """Weights that would have to be downloaded while offline (``openclip:`` tags)."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded as asked: wrong kind, corrupt, incomplete or mismatched keys."""
