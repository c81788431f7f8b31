"""The encoder family's errors: re-exported from :mod:`rclip_policy.common.errors` (the one errors module)."""

from rclip_policy.common.errors import (
    CheckpointError,
    EncoderContractError,
    MissingWeightsError,
    UnknownNameError,
    WeightsUnavailableError,
)

__all__ = ["UnknownNameError", "MissingWeightsError", "WeightsUnavailableError", "CheckpointError",
           "EncoderContractError"]
