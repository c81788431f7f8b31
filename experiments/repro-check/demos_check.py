"""Regenerate a demo dataset's episodes 0-1 with the (old) code on PYTHONPATH and compare actions and frames bit for
bit. Usage: python demos_check.py DATASET_DIR (open_microwave, mount shift 0.1)"""
import sys
from rclip_policy.data.demos import load_demos, rollout_expert
from rclip_policy.envs.kitchen import make_kitchen_env, ResetRandomization
ds = sys.argv[1]
eps = load_demos(ds)[:2]
env = make_kitchen_env("open_microwave", 128, randomization=ResetRandomization.with_mount_shift(0.1))
for ep in eps:
    old = rollout_expert(env, int(ep.seed), 0.1, "v1")  # the datasets it checks were made with the original expert
    same = old.actions.shape == ep.actions.shape and bool((old.actions == ep.actions).all())
    print("seed", ep.seed, "len old/new", len(old.actions), len(ep.actions), "actions identical", same,
          "rgb identical", old.rgb.shape == ep.rgb.shape and bool((old.rgb == ep.rgb).all()))
