"""experiments/paired-design: per-seed rates, the pair statistics and the expert's failures on hand-made records."""

from __future__ import annotations

import numpy as np
import pytest

from fakes import experiment_module
from rclip_policy.eval.records import RunRecord

SEEDS = [1000000, 1000001, 1000002, 1000003]


def rec(encoder: str, seed: int, outcomes: list[bool]) -> RunRecord:
    return RunRecord(encoder, "open_microwave", seed, {"details": {"test_seeds": SEEDS}}, "c", {}, outcomes)


def test_rates_pairs_and_expert_failures() -> None:
    with experiment_module("paired-design/paired_design.py", "paired_design") as pd:
        recs = [rec("alpha", 0, [True, True, False, False]), rec("alpha", 1, [True, False, False, False]),
                rec("clip", 0, [True, True, False, False]), rec("clip", 1, [True, False, False, False]),
                rec("proprio", 0, [False, True, True, False]), rec("expert", 0, [True, True, True, False])]
        shared, rates = pd.per_seed_rates(recs, "open_microwave")
        assert shared == SEEDS and rates["alpha"].tolist() == [1.0, 0.5, 0.0, 0.0]
        assert pd.pair_stats(rates["alpha"], rates["clip"]) == pytest.approx((1.0, 0.0))  # the same resets
        # alpha (1, .5, 0, 0) vs proprio (0, 1, 1, 0): squared deviations sum to 0.6875 and 1.0, their cross
        # products to -0.25, and a - b = (1, -.5, -1, 0) to 2.1875; ratio 2.1875 / 1.6875 = 35/27
        assert pd.pair_stats(rates["alpha"], rates["proprio"]) == pytest.approx((-0.25 / np.sqrt(0.6875), 35 / 27))
        text = pd.report(recs)
        assert "Expert fails 1 of 4 test seeds (1000003)" in text and "alpha 0.0%" in text
        assert "| alpha | clip | 1.00 | 0.00 |" in text
