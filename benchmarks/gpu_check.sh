#!/usr/bin/env bash
# GPU check of rclip-bench, run as is on a CUDA machine from the repository root (under 5 minutes):
#   1. the machine: GPU, driver, torch's CUDA;
#   2. encoder throughput: CLIP ViT-B/16 image tower (random weights) at batch 64, float32 and bfloat16;
#   3. one kitchen evaluation with 8 envs in lock-step on CUDA (a tiny run: 2 demos, 200 BC steps, 8 test
#      episodes) and the re-evaluation of its saved policy on the same seeds (`rclip-bench evaluate`'s code).
# It prints figures; it asserts nothing about speed. MuJoCo renders through EGL on the GPU torch uses: the first
# of CUDA_VISIBLE_DEVICES unless MUJOCO_EGL_DEVICE_ID is set (the "renderer:" line says what EGL gave).
#   bash benchmarks/gpu_check.sh            # PYTHON=... to pick the interpreter
set -euo pipefail

cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python}"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"  # this checkout's rclip_policy, installed or not
export MUJOCO_GL="${MUJOCO_GL:-egl}"
if [[ -z "${MUJOCO_EGL_DEVICE_ID:-}" ]]; then
    first="${CUDA_VISIBLE_DEVICES:-0}"
    first="${first%%,*}"
    [[ "$first" =~ ^[0-9]+$ ]] || first=0  # a GPU UUID: EGL counts devices, take the first
    export MUJOCO_EGL_DEVICE_ID="$first"
fi

echo "== machine =="
if command -v nvidia-smi >/dev/null; then
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
fi
"$PYTHON" -c 'import torch; print("torch", torch.__version__, "cuda", torch.version.cuda, "available", torch.cuda.is_available(), torch.cuda.get_device_name(0) if torch.cuda.is_available() else "")'

start=$SECONDS
timeout 100 "$PYTHON" benchmarks/gpu_check.py throughput --device cuda --backbone ViT-B-16 --batch 64 --seconds 5
echo "(throughput: $((SECONDS - start)) s)"

start=$SECONDS
timeout 180 "$PYTHON" benchmarks/gpu_check.py kitchen --device cuda --eval-envs 8 --episodes 8 --task slide_cabinet
echo "(kitchen: $((SECONDS - start)) s)"
