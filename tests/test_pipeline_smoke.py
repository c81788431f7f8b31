"""End-to-end smoke test of ``run_kitchen``: real demos, the ``random`` encoder, LIV head, BC, rendered rollouts.

Budget (2 shared CPU cores): ~90 rendered demo steps + 4 evaluations of one 120-step episode (2 validation, best
and final checkpoint) at 0.07-0.16 s a rendered step: 40-90 s in all, depending on the machine's load.
"""

from __future__ import annotations

import time


from rclip_policy.eval.records import load_records
from rclip_policy.pipeline import KitchenRunConfig, print_summary, run_kitchen




def test_run_kitchen_smoke(tmp_path) -> None:
    cfg = KitchenRunConfig(
        encoder="random", tasks=("switch_on_light",), demos=2, episodes=1, val_episodes=1, steps=20,
        eval_every=10, liv_steps=5, image_size=64, out=tmp_path / "runs", data_dir=tmp_path / "demos",
        cache_dir=tmp_path / "cache",
    )
    t0 = time.perf_counter()
    records = run_kitchen(cfg, progress=False)
    elapsed = time.perf_counter() - t0
    print(f"run_kitchen smoke: {elapsed:.1f} s")

    assert len(records) == 1
    rec = records[0]
    assert (rec.encoder, rec.task, rec.seed) == ("random", "switch_on_light", 0)
    assert len(rec.outcomes) == 1 and len(rec.config["details"]["final_outcomes"]) == 1
    assert [s for s, _ in rec.eval_curve] == [10, 20]
    assert {"demos", "encode", "liv", "bc", "val_eval", "test_eval"} <= set(rec.timings)
    on_disk = load_records([cfg.out / "records"])
    assert [r.run_id for r in on_disk] == [rec.run_id] and on_disk[0].outcomes == rec.outcomes
    assert "switch_on_light" in print_summary(records, echo=False, n_resamples=200)
