"""Reset-seed ranges: each use of the simulator draws its resets from its own range, so none overlaps another.

============================  ===========  =====================================================
range                         first seed   used by
============================  ===========  =====================================================
demonstrations                0            ``collect_demos`` (attempt i resets with seed i)
test episodes                 1,000,000    the test set of every run (``eval_seeds``)
validation episodes           2,000,000    best-checkpoint selection during BC (``val_seeds``)
encoder-pretraining clips     3,000,000    stage-3 action clips (``pretrain.clips``)
held-out pretraining clips    3,500,000    Gate 3 of the encoder build
held-out demonstrations       5,000,000    ``rclip-bench reward`` (reward quality)
============================  ===========  =====================================================
"""

from __future__ import annotations

__all__ = ["DEMO_SEED_OFFSET", "EVAL_SEED_OFFSET", "VAL_SEED_OFFSET", "CLIP_SEED_OFFSET",
           "HELDOUT_CLIP_SEED_OFFSET", "HELDOUT_DEMO_SEED_OFFSET", "eval_seeds", "val_seeds"]

DEMO_SEED_OFFSET = 0
EVAL_SEED_OFFSET = 1_000_000
VAL_SEED_OFFSET = 2_000_000
CLIP_SEED_OFFSET = 3_000_000
HELDOUT_CLIP_SEED_OFFSET = 3_500_000
HELDOUT_DEMO_SEED_OFFSET = 5_000_000


def eval_seeds(n: int, offset: int = EVAL_SEED_OFFSET) -> list[int]:
    """Reset seeds of the ``n`` test episodes of a task."""
    return [offset + i for i in range(n)]


def val_seeds(n: int) -> list[int]:
    """Reset seeds of the ``n`` validation episodes used for checkpoint selection during training."""
    return [VAL_SEED_OFFSET + i for i in range(n)]
