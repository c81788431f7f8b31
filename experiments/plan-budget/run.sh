#!/usr/bin/env bash
# How the oracle-reward planner's outcome changes with the number of samples and the perturbation size
# (open_microwave, one test episode each, 50 steps, horizon 12). Records under runs/plan-budget (git-ignored).
set -euo pipefail
cd "$(dirname "$0")/../.."
for noise in 1.0 0.3; do
  for samples in 16 32; do
    python -m rclip_policy.cli plan --reward oracle --task open_microwave --episodes 1 --samples "$samples" \
      --noise-std "$noise" --out "runs/plan-budget/noise$noise"
  done
done
python - <<'PY'
from rclip_policy.eval.records import load_records
for r in load_records(["runs/plan-budget"]):
    d = r.config["details"]
    print(f"samples {r.config['mppi']['samples']:3d} noise {r.config['mppi']['noise_std']:.1f}: success {r.outcomes} "
          f"final joint distance {d['final_distances'][0]:.3f} ({d['episode_seconds'][0]:.0f} s)")
PY
