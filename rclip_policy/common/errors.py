"""The errors every part of rclip-bench raises for bad input, in one module (no heavy imports).

The CLI maps them to exit codes: ``UnknownNameError`` -> 2 (a typo), the weight and contract errors -> 1.
"""

from __future__ import annotations

__all__ = ["RecordError", "UnknownNameError", "MissingWeightsError", "WeightsUnavailableError", "CheckpointError",
           "EncoderContractError"]


class UnknownNameError(KeyError):
    """An unknown registry name (task, encoder, head, shift, ...); the message lists the valid ones."""

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


class MissingWeightsError(FileNotFoundError):
    """A ``shipped:`` (or ``file:``) checkpoint that is not on disk."""


class WeightsUnavailableError(RuntimeError):
    """Weights that would have to be downloaded while offline (``openclip:`` / ``timm:`` hub weights)."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded as asked: wrong kind, corrupt, incomplete or mismatched keys."""


class EncoderContractError(TypeError):
    """A (plug-in) encoder that breaks the encoder contract: it raised, or returned the wrong shape, dtype,
    size or NaN on the probe batch. The message names the encoder and what was wrong."""


class RecordError(ValueError):
    """A record file that cannot be read: corrupt JSON, missing or mistyped fields. Names the file."""
