"""Can the mount offset be read off the frozen features, and how far does a small camera move shift that reading?

Session 25's hypothesis for the door's collapse under `--demo-shift camera=...`: a +-10 cm mount shift has to be read
off the image to reach the small handle, and a camera move in the renders blurs that reading (the same state and
action shown as several different-looking views). This probe measures it on the cached features (no training):

1. each demo's mount offset (x, y) from its reset seed (a state-only env reset: cheap, no rendering); checked
   against the demo's first proprio row, so a seed that does not reproduce its demo fails loudly;
2. a ridge regression from a frame's frozen features to its episode's offset, fitted on clean frames of 4/5 of
   the demos and scored on the other 1/5 (5 folds by episode): how well the clean features carry the offset;
3. the same fold's ridge applied to the renders of the held-out demos: the error on the renders, and how far
   a render's decoded offset lies from its clean frame's (same state), against the render's drawn camera move.

usage: python mount_probe.py RUNS_DIR [ENCODER ...]  (RUNS_DIR holds cache/ and data/demos/; default alpha clip)
"""
from __future__ import annotations

import glob
import json
import sys
from pathlib import Path

import numpy as np

from probe import episodes  # the same folder's reader of a feature-cache file
from rclip_policy.envs.kitchen import ResetRandomization, make_kitchen_env

TASKS = ("open_microwave", "open_left_door", "slide_cabinet", "switch_on_light", "turn_on_stove")
SPECS = ("camera0p006_light0p2_texture0p2_views2", "camera0p006_views2")  # render sets probed, where cached
FOLDS = 5
ALPHAS = (1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)  # ridge strength per frame on z-scored features


def load(path: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per-episode image features and proprio of one feature-cache file (``probe.episodes``' reader)."""
    eps = episodes(path)
    return [e["image"] for e in eps], [e["proprio"] for e in eps]


def offsets(task: str, seeds: list[int], first_proprio: list[np.ndarray]) -> np.ndarray:
    """(n, 2) mount offsets (m) of the demos' resets (state-only env; mount shift +-0.1 m, scene fast)."""
    env = make_kitchen_env(task, randomization=ResetRandomization.with_mount_shift(0.1), scene="fast",
                           render_observations=False)
    out = []
    for s, p0 in zip(seeds, first_proprio):
        obs, _ = env.reset(seed=int(s))
        assert np.allclose(obs["proprio"], p0, atol=1e-5), f"{task} seed {s}: reset does not reproduce its demo"
        out.append(env.mount_offset)
    env.close()
    return np.array(out)


def ridge_fit(x: np.ndarray, y: np.ndarray, alpha: float) -> tuple[np.ndarray, ...]:
    """Ridge on z-scored features (the frozen features' dimensions differ in scale by orders of magnitude)."""
    mu, sd = x.mean(0), x.std(0) + 1e-8
    xc = (x - mu) / sd
    w = np.linalg.solve(xc.T @ xc + alpha * len(x) * np.eye(x.shape[1]), xc.T @ (y - y.mean(0)))
    return mu, sd, w, y.mean(0)


def predict(model: tuple[np.ndarray, ...], x: np.ndarray) -> np.ndarray:
    mu, sd, w, b = model
    return (x - mu) / sd @ w + b


def norm(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _folds(frames: list[np.ndarray], off: np.ndarray, fold: np.ndarray, alpha: float,
           renders: list[np.ndarray] | None, train_on_renders: bool) -> tuple[float, float, float]:
    """5-fold by episode; the probe fits clean frames (and, with ``train_on_renders``, the training episodes'
    renders too, as BC on demos + renders does). Returns the held-out episodes' mean decoding error (m) on their
    clean frames, on their renders (nan without renders), and how far a render's reading lies from its clean
    frame's (same state)."""
    n, e_clean, e_render, moved = len(frames), [], [], []
    views = [] if renders is None else [(j % n, r) for j, r in enumerate(renders)]
    for k in range(FOLDS):
        tr = [i for i in range(n) if fold[i] != k]
        xs = [frames[i] for i in tr] + ([r for i, r in views if fold[i] != k] if train_on_renders else [])
        ys = [off[i] for i in tr] + ([off[i] for i, _ in views if fold[i] != k] if train_on_renders else [])
        model = ridge_fit(np.concatenate(xs), np.concatenate([np.repeat(y[None], len(x), 0) for x, y in zip(xs, ys)]),
                          alpha)
        for i in (i for i in range(n) if fold[i] == k):
            e_clean.append(np.linalg.norm(predict(model, frames[i]) - off[i], axis=1).mean())
        for i, r in views:
            if fold[i] == k:
                pr = predict(model, r)
                e_render.append(np.linalg.norm(pr - off[i], axis=1).mean())
                moved.append(np.linalg.norm(pr - predict(model, frames[i]), axis=1).mean())
    return float(np.mean(e_clean)), float(np.mean(e_render)) if e_render else np.nan, \
        float(np.mean(moved)) if moved else np.nan


def _best(frames, off, fold, renders, train_on_renders: bool) -> tuple[float, tuple[float, float, float]]:
    """The ridge strength with the least held-out error on what the probe trains on, and its scores."""
    res = {a: _folds(frames, off, fold, a, renders, train_on_renders) for a in ALPHAS}
    score = (lambda r: r[0]) if not train_on_renders else (lambda r: (r[0] + 2 * r[1]) / 3)
    a = min(res, key=lambda a: score(res[a]))
    return a, res[a]


def probe(encoder: str, task: str, runs: Path) -> None:
    cache, data = runs / "cache", runs / "data" / "demos" / "rclip"
    clean_f = [f for f in glob.glob(str(cache / f"{encoder}-{task}-*")) if "dshift" not in f]
    if not clean_f:
        return
    img, pro = load(clean_f[0])
    meta = json.load(open([d for d in glob.glob(str(data / f"{task}-*-v0")) if "dshift" not in d][0] + "/rclip.json"))
    off = offsets(task, meta["seeds"], [p[0] for p in pro])
    frames, fold = [norm(e) for e in img], np.arange(len(img)) % FOLDS
    spread = np.linalg.norm(off - off.mean(0), axis=1).mean()
    a, (clean, _, _) = _best(frames, off, fold, None, False)
    print(f"{encoder:8s} {task:16s} offset spread {100 * spread:4.1f} cm; clean-trained probe (ridge {a:g}): "
          f"held-out clean {100 * clean:4.1f} cm", flush=True)
    for spec in SPECS:
        f = glob.glob(str(cache / f"{encoder}-{task}-*dshift-{spec}-*"))
        if not f:
            continue
        renders = [norm(e) for e in load(f[0])[0]]
        a, (c0, r0, m0) = _best(frames, off, fold, renders, False)
        b, (c1, r1, m1) = _best(frames, off, fold, renders, True)
        print(f"{'':25s} {spec}: clean-trained probe: renders {100 * r0:5.1f} cm (reading moved {100 * m0:5.1f}); "
              f"trained on clean + renders (ridge {b:g}): clean {100 * c1:4.1f}, renders {100 * r1:4.1f} cm "
              f"(reading moved {100 * m1:4.1f})", flush=True)


def main(runs: Path, encoders: list[str]) -> None:
    for enc in encoders:
        for task in TASKS:
            probe(enc, task, runs)


if __name__ == "__main__":
    # robotic's image features are alpha's (its frozen Alpha-CLIP; only its text side differs): not probed twice
    main(Path(sys.argv[1]), sys.argv[2:] or ["alpha", "clip"])
