"""Scene versions compared (``envs.scenes``): what a lighter scene saves per rendered step and how much it changes
the pixels. Prints figures; not a test.

Timing: one env per scene in ONE process, the scenes alternated in blocks of ``--block`` steps for ``--rounds``
rounds (a loaded machine slows both alike; quote the ratios), ms per RGB pass, mask pass and whole ``env.step``
(RGB + mask). Set ``LP_NUM_THREADS`` before Python starts (llvmpipe reads it when the GL context is made).
Pixels: ``--steps`` steps of a noisy expert episode per task, both scenes stepped with the same actions (their
physics is the same bit for bit): the fraction of RGB pixels whose largest channel difference is > 8/255, and the
IoU of the arm's mask (every geom of the robot's subtree) and of the task object's mask between the scenes.
``--png`` saves one side-by-side frame (scene A | scene B | |A - B| x 4).

    LP_NUM_THREADS=1 python benchmarks/bench_scenes.py [--scenes v1,light-arm] [--tasks open_microwave,slide_cabinet]
        [--steps 20] [--rounds 6] [--block 5] [--size 128] [--png /tmp/scenes.png]
"""

from __future__ import annotations

import argparse
import os
import time

import imageio.v3 as iio
import numpy as np

from rclip_policy.envs.kitchen import KitchenPixelEnv
from rclip_policy.envs.render import object_geom_ids
from rclip_policy.experts.scripted import make_expert

ARM_ROOT = "panda0_link0"


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def compare_pixels(task: str, scenes: list[str], size: int, steps: int, seed: int = 7,
                   png: str | None = None) -> dict[str, float]:
    """Means over the reset and ``steps`` expert steps: changed-pixel fraction, arm-mask IoU, object-mask IoU."""
    envs = [KitchenPixelEnv(task, image_size=size, horizon=10**6, scene=s) for s in scenes]
    obs = [env.reset(seed=seed)[0] for env in envs]
    arm = object_geom_ids(envs[0].model, (ARM_ROOT,))
    expert = make_expert(envs[0], noise=0.1, seed=seed)
    changed, arm_iou, obj_iou = [], [], []
    for i in range(steps + 1):
        a, b = (o["pixels"].astype(np.int16) for o in obs)
        changed.append(float((np.abs(a - b).max(axis=2) > 8).mean()))
        masks = [env.renderer.mask(env.data, arm) for env in envs]
        arm_iou.append(_iou(*masks))
        obj_iou.append(_iou(obs[0]["mask"], obs[1]["mask"]))
        if png is not None and i == steps // 2:
            diff = np.clip(np.abs(a - b) * 4, 0, 255).astype(np.uint8)
            iio.imwrite(png, np.concatenate([obs[0]["pixels"], obs[1]["pixels"], diff], axis=1))
        if i < steps:
            action = expert.act()
            obs = [env.step(action)[0] for env in envs]
    for env in envs:
        env.close()
    return {"changed": float(np.mean(changed)), "changed_max": float(np.max(changed)),
            "arm_iou": float(np.mean(arm_iou)), "arm_iou_min": float(np.min(arm_iou)),
            "object_iou": float(np.mean(obj_iou))}


def _time_block(env: KitchenPixelEnv, rng: np.random.Generator, block: int) -> np.ndarray:
    """(block, 3) ms of the RGB pass, the mask pass (each on the current state) and a whole step, per step."""
    out = np.zeros((block, 3))
    r = env.renderer
    for i in range(block):
        t0 = time.perf_counter()
        r.rgb(env.data)
        t1 = time.perf_counter()
        r.mask(env.data, env._geoms)
        t2 = time.perf_counter()
        env.step(rng.uniform(-0.3, 0.3, 9).astype(np.float32))
        out[i] = (t1 - t0, t2 - t1, time.perf_counter() - t2)
    return out * 1e3


def time_scenes(task: str, scenes: list[str], size: int, rounds: int, block: int) -> dict[str, np.ndarray]:
    """Per scene: mean ms of (RGB pass, mask pass, whole step), the scenes alternated block by block."""
    envs = {s: KitchenPixelEnv(task, image_size=size, horizon=10**6, scene=s) for s in scenes}
    rngs = {s: np.random.default_rng(0) for s in scenes}
    for s, env in envs.items():  # contexts made, textures uploaded, caches warm
        env.reset(seed=0)
        _time_block(env, rngs[s], 2)
    times: dict[str, list[np.ndarray]] = {s: [] for s in scenes}
    for k in range(rounds):
        for s in scenes if k % 2 == 0 else scenes[::-1]:
            times[s].append(_time_block(envs[s], rngs[s], block))
    for env in envs.values():
        env.close()
    return {s: np.concatenate(t).mean(axis=0) for s, t in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="v1,light-arm", help="two scene versions: the reference first")
    ap.add_argument("--tasks", default="open_microwave,slide_cabinet")
    ap.add_argument("--steps", type=int, default=20, help="expert steps compared per task")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--block", type=int, default=5, help="steps per scene before switching")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--png", default=None, help="save a side-by-side frame of the first task here")
    args = ap.parse_args()
    scenes, tasks = args.scenes.split(","), args.tasks.split(",")
    print(f"LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', '(unset)')}  load at start "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    t = time_scenes(tasks[0], scenes, args.size, args.rounds, args.block)
    print(f"{tasks[0]} {args.size}px, ms per pass (means over {args.rounds // 2 * args.block} steps a scene):")
    print(f"{'scene':12s} {'RGB':>7s} {'mask':>7s} {'step':>7s}")
    for s in scenes:
        print(f"{s:12s} {t[s][0]:7.1f} {t[s][1]:7.1f} {t[s][2]:7.1f}")
    ratio = t[scenes[1]] / t[scenes[0]]
    print(f"{'ratio':12s} {ratio[0]:7.2f} {ratio[1]:7.2f} {ratio[2]:7.2f}   ({scenes[1]} / {scenes[0]})")
    print(f"load after timing {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for i, task in enumerate(tasks):
        c = compare_pixels(task, scenes, args.size, args.steps, png=args.png if i == 0 else None)
        print(f"{task:16s} pixels changed > 8/255: {c['changed']:.4f} (max {c['changed_max']:.4f}) | arm-mask IoU "
              f"{c['arm_iou']:.3f} (min {c['arm_iou_min']:.3f}) | object-mask IoU {c['object_iou']:.4f}")
    if args.png:
        print(f"side by side ({scenes[0]} | {scenes[1]} | |diff| x 4): {args.png}")


if __name__ == "__main__":
    main()
