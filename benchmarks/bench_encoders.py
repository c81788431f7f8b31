"""Throughput of the frozen encoders on CPU (2 threads), and the cost of the observation wrapper.

Prints, for every encoder kind (clip, alpha, robotic) on the backbones RCLIP-Tiny, RCLIP-Mini, RCLIP-Mini-RN (build v5's
ResNet), ViT-B-32 and ViT-B-16 (random weights: the cost does not depend on them), image-encoding frames/s at batch 1 and batch 64
from 128x128 uint8 frames (the kitchen's default render size; resizing is included), plus Robotic-CLIP's per-step
text cost. Then the wrapper overhead per env step over the bare env, on the real kitchen env when it can be built
and on a fake env with the same observation space.

    python benchmarks/bench_encoders.py            # ~2-3 minutes
    python benchmarks/bench_encoders.py --quick    # RCLIP backbones only
"""

from __future__ import annotations

import argparse
import time
from typing import Callable

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from rclip_policy.encoders import build_encoder
from rclip_policy.envs.features import EncoderObservation, EncoderVectorObservation

FRAME = 128
KINDS = ("clip", "alpha", "robotic")


def rate(fn: Callable[[], object], items: int, budget_s: float, max_iters: int = 50) -> float:
    """items/s of ``fn`` after one warm-up call, over at most ``budget_s`` seconds (at least one timed call)."""
    fn()
    n, t0 = 0, time.perf_counter()
    while n < max_iters and (n == 0 or time.perf_counter() - t0 < budget_s):
        fn()
        n += 1
    return n * items / (time.perf_counter() - t0)


def frames(b: int, size: int = FRAME, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    mask = np.zeros((b, size, size), np.uint8)
    mask[:, size // 4: size // 2, size // 3: 2 * size // 3] = 1
    return rng.integers(0, 256, (b, size, size, 3), dtype=np.uint8), mask


def bench_encoders(backbones: list[str]) -> None:
    print(f"\n== image encoding, {FRAME}x{FRAME} uint8 frames -> features (frames/s, torch threads = "
          f"{torch.get_num_threads()}) ==")
    print(f"{'backbone':<15}{'encoder':<10}{'input':>6}{'batch 1':>10}{'batch 64':>10}{'robotic text/s @64':>20}")
    for backbone in backbones:
        heavy = backbone.startswith("ViT-B")
        budget = 1.0 if heavy else 1.5
        for kind in KINDS:
            enc = build_encoder(kind, weights=f"random:{backbone}")
            rgb1, m1 = frames(1)
            rgb64, m64 = frames(64)
            b1 = rate(lambda: enc.encode_image(rgb1, m1), 1, budget)
            b64 = rate(lambda: enc.encode_image(rgb64, m64), 64, budget, max_iters=1 if heavy else 20)
            text = ""
            if kind == "robotic":
                texts = ["open microwave"] * 64
                t = rate(lambda: enc.encode_text_with_frames(texts, rgb64, m64, rgb64, m64), 64, budget,
                         max_iters=1 if heavy else 20)
                text = f"{t:.0f}"
            print(f"{backbone:<15}{kind:<10}{enc.image_size:>6}{b1:>10.1f}{b64:>10.1f}{text:>20}", flush=True)
            del enc


class FakeKitchenEnv(gym.Env):
    """Same observation space as the kitchen env, near-zero step cost."""

    def __init__(self, size: int = FRAME) -> None:
        self.observation_space = spaces.Dict({
            "pixels": spaces.Box(0, 255, (size, size, 3), np.uint8),
            "mask": spaces.Box(0, 1, (size, size), np.uint8),
            "proprio": spaces.Box(-np.inf, np.inf, (9,), np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (9,), np.float32)
        self.instruction = "open microwave"
        self._obs = {"pixels": frames(1, size)[0][0], "mask": frames(1, size)[1][0], "proprio": np.zeros(9, np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._obs, {}

    def step(self, action):
        return self._obs, 0.0, False, False, {}


def step_ms(env: gym.Env, steps: int) -> float:
    """Median wall time of one ``env.step`` in ms (the median resists the shared machine's noise)."""
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, np.float32)
    env.step(action)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        env.step(action)
        times.append(time.perf_counter() - t0)
    return 1000 * float(np.median(times))


def bench_wrapper(backbone: str) -> None:
    print(f"\n== observation wrapper overhead per env step ({backbone}, random weights, frames {FRAME}x{FRAME}) ==")
    encoders = {k: build_encoder(k, weights=f"random:{backbone}") for k in KINDS}
    envs: dict[str, Callable[[], gym.Env]] = {"fake": FakeKitchenEnv}
    try:
        from rclip_policy.envs import make_kitchen_env

        make_kitchen_env("open_microwave", image_size=FRAME).close()
        envs["kitchen open_microwave"] = lambda: make_kitchen_env("open_microwave", image_size=FRAME)
    except Exception as e:  # noqa: BLE001 - the benchmark still runs on the fake env
        print(f"(real kitchen env unavailable: {type(e).__name__}: {e})")
    for label, make in envs.items():
        steps = 20 if label != "fake" else 200
        bare = step_ms(make(), steps)
        row = [f"bare {bare:.2f} ms"]
        for kind, enc in encoders.items():
            wrapped = step_ms(EncoderObservation(make(), enc), steps)
            row.append(f"{kind} +{wrapped - bare:.2f} ms")
        print(f"{label:<24}" + "   ".join(row), flush=True)
    n = 8
    for kind, enc in encoders.items():
        venv = gym.vector.SyncVectorEnv([FakeKitchenEnv for _ in range(n)])
        bare = step_ms(venv, 50)
        wrapped_env = EncoderVectorObservation(gym.vector.SyncVectorEnv([FakeKitchenEnv for _ in range(n)]), enc)
        wrapped = step_ms(wrapped_env, 50)
        print(f"fake vector x{n:<14}{kind:<8} +{(wrapped - bare) / n:.2f} ms per env-step "
              f"({n * 1000 / max(wrapped, 1e-9):.0f} env-steps/s wrapped)", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="RCLIP backbones only")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    backbones = ["RCLIP-Tiny", "RCLIP-Mini", "RCLIP-Mini-RN"] + ([] if args.quick else ["ViT-B-32", "ViT-B-16"])
    t0 = time.perf_counter()
    bench_encoders(backbones)
    bench_wrapper("RCLIP-Mini")
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
