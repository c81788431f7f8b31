"""Old-code features of a demo dataset's episode 0 against a new feature-cache file (run with the OLD checkout on
PYTHONPATH). Usage: python features_check.py ENCODER DATASET_DIR CACHE.npz"""
import sys, numpy as np, torch
torch.set_num_threads(1)
from rclip_policy.data.demos import load_demos
from rclip_policy.encoders.registry import build_encoder
from rclip_policy.rollouts.feature_cache import encode_episodes
enc_name, ds, npz = sys.argv[1:4]
eps = load_demos(ds)[:2]
enc = build_encoder(enc_name)
f = encode_episodes(enc, eps)
z = np.load(npz)
n0 = len(f[0].image)
new = z['image'][:n0]
old = np.asarray(f[0].image)
print("episode 0 frames", n0, "lengths in cache", z['lengths'][:2])
print("image max |old-new|", float(np.abs(old - new).max()), "identical", bool((old == new).all()))
print("text max |old-new|", float(np.abs(np.asarray(f[0].text) - z['text'][:len(f[0].text)]).max()) if len(np.asarray(f[0].text).shape) else None)
print("proprio identical", bool((np.asarray(f[0].proprio) == z['proprio'][:n0]).all()), "actions identical", bool((np.asarray(f[0].actions) == z['actions'][:n0-1]).all()))
