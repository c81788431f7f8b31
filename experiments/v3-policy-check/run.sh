#!/usr/bin/env bash
# Issue 29's first policy check of a build: the microwave ±10 cm BC policies (3 seeds) of each encoder of the build
# in WEIGHTS, canonical and re-tested under camera=0.003, light=0.1 and texture=0.15 (10 test episodes, best
# checkpoint), with the protocol of results/kitchen-per-task-mount10-sweep and results/kitchen-shifts (expert v1,
# 50 demos, 20 test episodes), so each cell compares with the v2 build's committed one.
# Usage: experiments/v3-policy-check/run.sh WEIGHTS OUT [ENCODER ...]   (default encoders: alpha robotic clip)
set -euo pipefail
weights=${1:?weights folder of the build (e.g. cache/build-v3/weights)}
out=${2:?output folder (records, videos)}
shift 2
encoders=("${@:-alpha robotic clip}")
declare -A file=([clip]=clip-mini [alpha]=alpha-mini [robotic]=robotic-mini [robotic-notriplet]=robotic-mini-notriplet)
for enc in ${encoders[@]}; do
  python -m rclip_policy.cli sweep --encoder "$enc" --weights "file:$weights/${file[$enc]}.safetensors" \
    --task open_microwave --seeds 0-2 --mount-shift 0.1 --demos 50 --episodes 20 --val-episodes 2 \
    --eval-every 10000 --workers 2 --expert v1 \
    --eval-shift "camera=0.003;light=0.1;texture=0.15" --eval-shift-episodes 10 --eval-shift-checkpoint best \
    --out "$out" --data-dir runs/data/demos --cache-dir runs/cache --no-progress
done
