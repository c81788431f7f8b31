"""LIV head + BC (2000 steps, alpha, open_microwave, seed 0) on cached demo features; saves the final BC weights.

Usage: python train_check.py THREADS [OUT.npy]. Run it with the current package and, with PYTHONPATH pointing at an
old checkout (imports adjusted: see README), with the old one; compare the two .npy files bit for bit.
"""
import sys, torch, numpy as np
from rclip_policy.encoders.factory import build_encoder
from rclip_policy.rollouts.feature_cache import cached_dataset_features
from rclip_policy.pipeline.config import KitchenRunConfig
from rclip_policy.pipeline.training import train_policy
torch.set_num_threads(int(sys.argv[1]))
enc = build_encoder("alpha")
D = "/work/runs/data/demos/rclip/open_microwave-default-128px-noise010-seed0-n50-mount100mm-v0"
feats = cached_dataset_features(enc, D, "/work/runs/cache").features
cfg = KitchenRunConfig(encoder="alpha", steps=2000, eval_every=2000)
tp = train_policy(feats, cfg.specs().training, 0)
sd = tp.result.final_state
np.save(sys.argv[2] if len(sys.argv) > 2 else f"bc_threads{sys.argv[1]}.npy", np.concatenate([v.detach().cpu().numpy().ravel().astype(np.float64) for v in sd.values()]))
print("saved", tp.timings)
