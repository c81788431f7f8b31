"""The Python half of ``benchmarks/gpu_check.sh``: encoder throughput and a small kitchen run + re-evaluation.

    python benchmarks/gpu_check.py throughput --device cuda            # ViT-B/16 (random weights), batch 64
    python benchmarks/gpu_check.py kitchen --device cuda --eval-envs 8  # train a tiny policy, test it, re-test it

``throughput`` prints image-encoding frames/s of a CLIP image tower (``random:<backbone>`` weights: the cost does
not depend on them) from 128x128 uint8 frames, in float32 and in bfloat16 (what the pipeline uses on CUDA), with the
first call (compilation, cuDNN autotuning) excluded. ``kitchen`` runs ``run_kitchen`` on one task with a tiny
budget (2 demos, 200 BC steps, no validation) and ``--eval-envs`` envs stepped in lock-step, then
``evaluate_runs`` on the same test seeds (the reproduction check: how many outcomes agree), and prints the
record's phase timings and the re-evaluation's rate in env steps/s. On a CPU-only machine both run with
``--device cpu`` and small sizes (``throughput --device cpu --backbone RCLIP-Tiny --batch 2``; ``tests/
test_saved_policies.py`` runs that). Not run on a GPU yet; on CPU by hand, ``kitchen --device cpu --eval-envs 2
--episodes 2 --horizon 5`` took 27 s (2 of 2 outcomes reproduced by the re-evaluation).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

FRAME = 128


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def throughput(device: str, backbone: str, batch: int, seconds: float) -> None:
    from rclip_policy.encoders import build_encoder  # noqa: PLC0415

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (batch, FRAME, FRAME, 3), dtype=np.uint8)
    print(f"== image encoding: clip image tower, random:{backbone}, batch {batch}, {FRAME}px frames, on {device} ==")
    for dtype in (torch.float32, torch.bfloat16):
        enc = build_encoder("clip", weights=f"random:{backbone}", device=device, dtype=dtype)
        t0 = time.perf_counter()
        enc.encode_image(rgb)  # warm-up: kernels, autotuning
        _sync(device)
        first = time.perf_counter() - t0
        n, t0 = 0, time.perf_counter()
        while n == 0 or time.perf_counter() - t0 < seconds:
            enc.encode_image(rgb)
            n += 1
        _sync(device)
        secs = time.perf_counter() - t0
        print(f"{str(dtype).removeprefix('torch.'):<9} {n * batch / secs:10.1f} frames/s  ({n} batches in {secs:.2f} s; "
              f"first call {first:.2f} s)")
        del enc
        if device.startswith("cuda"):
            print(f"          peak GPU memory {torch.cuda.max_memory_allocated() / 2**30:.2f} GiB")
            torch.cuda.reset_peak_memory_stats()


def gl_renderer() -> str:
    """The OpenGL renderer MuJoCo's offscreen context gets (a GPU's name, or llvmpipe: software)."""
    import rclip_policy.gl  # noqa: F401, PLC0415 - chooses MUJOCO_GL before mujoco is imported
    import mujoco  # noqa: PLC0415

    ctx = mujoco.GLContext(16, 16)
    ctx.make_current()
    try:
        from OpenGL import GL  # noqa: PLC0415

        return GL.glGetString(GL.GL_RENDERER).decode()
    except ImportError as err:
        return f"unknown ({err})"
    finally:
        ctx.free()


def kitchen(device: str, eval_envs: int, encoder: str, task: str, episodes: int, horizon: int | None,
            out: Path) -> None:
    from rclip_policy.pipeline import KitchenRunConfig, evaluate_runs, run_kitchen  # noqa: PLC0415

    print(f"== kitchen: {encoder} on {task}, device {device}, {eval_envs} envs in lock-step ==")
    print(f"MUJOCO_GL={os.environ.get('MUJOCO_GL')} MUJOCO_EGL_DEVICE_ID={os.environ.get('MUJOCO_EGL_DEVICE_ID')} "
          f"renderer: {gl_renderer()}")
    cfg = KitchenRunConfig(encoder=encoder, tasks=(task,), demos=2, episodes=episodes, val_episodes=0, steps=200,
                           eval_every=200, liv_steps=50, horizon=horizon, device=device, eval_envs=eval_envs,
                           out=out / "runs", data_dir=out / "demos", cache_dir=out / "cache")
    t0 = time.perf_counter()
    (rec,) = run_kitchen(cfg, progress=False)
    print(f"run {rec.run_id}: {time.perf_counter() - t0:.1f} s, test success {100 * rec.success:.1f}% "
          f"on {len(rec.outcomes)} episodes, device {rec.config['device']}")
    print("  phases (s): " + ", ".join(f"{k} {v:.1f}" for k, v in rec.timings.items()))
    steps = sum(rec.config["details"]["episode_lengths"])
    print(f"  test: {steps} env steps in {rec.timings['test_eval']:.1f} s = {steps / rec.timings['test_eval']:.1f} "
          f"env steps/s ({eval_envs} envs, one batched encoder call per lock-step; building the envs included)")
    t0 = time.perf_counter()
    (ev,) = evaluate_runs([out / "runs" / "records" / rec.run_id], episodes=episodes, checkpoint="best",
                          out=out / "runs", progress=False)
    secs = time.perf_counter() - t0
    steps = sum(ev.record.config["details"]["episode_lengths"])
    print(f"re-evaluation of the saved policy on the same seeds: {secs:.1f} s ({steps / ev.record.timings['test_eval']:.1f}"
          f" env steps/s), {ev.agree}/{ev.overlap} outcomes as in the run")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    t = sub.add_parser("throughput", help="image-encoding frames/s, float32 and bfloat16")
    t.add_argument("--device", default="cuda")
    t.add_argument("--backbone", default="ViT-B-16", help="open_clip config of the random weights")
    t.add_argument("--batch", type=int, default=64)
    t.add_argument("--seconds", type=float, default=5.0, help="timing budget per dtype")
    k = sub.add_parser("kitchen", help="a tiny run + its re-evaluation with lock-step envs")
    k.add_argument("--device", default="cuda")
    k.add_argument("--eval-envs", type=int, default=8)
    k.add_argument("--encoder", default="clip")
    k.add_argument("--task", default="slide_cabinet")
    k.add_argument("--episodes", type=int, default=8)
    k.add_argument("--horizon", type=int, default=None, help="episode length (default: the task's)")
    k.add_argument("--out", type=Path, default=None, help="work folder (default: a temporary one)")
    a = p.parse_args()
    torch.set_num_threads(1)
    if a.what == "throughput":
        throughput(a.device, a.backbone, a.batch, a.seconds)
        return
    with tempfile.TemporaryDirectory() as tmp:
        kitchen(a.device, a.eval_envs, a.encoder, a.task, a.episodes, a.horizon, a.out or Path(tmp))


if __name__ == "__main__":
    main()
