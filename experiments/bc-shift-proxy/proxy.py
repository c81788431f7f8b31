"""An offline proxy for a BC policy's robustness to the evaluation shifts: the same expert states rendered
canonical and shifted, the policy's actions on both, no closed-loop rollouts.

    python experiments/bc-shift-proxy/proxy.py collect --out OUT            # paired held-out expert episodes
    python experiments/bc-shift-proxy/proxy.py score --out OUT RUN_DIR...   # saved policies on them
    python experiments/bc-shift-proxy/proxy.py variants --out OUT --run RUN_DIR --demos DIR --cache DIR

Per policy and shift it prints, over all steps of the held-out episodes:
  err_c   mean squared error of the policy's action to the expert's on the canonical render,
  err_s   the same on the shifted render (same state, same expert action),
  move    mean squared change of the action between the two renders,
  z_img   RMS change of the standardised image input (what the first layer sees) between the two renders,
  z_ref   RMS standardised image-input distance between two consecutive canonical frames (a step of the task).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from rclip_policy.baselines.bc import BCConfig, BCDataset, BCPolicy, train_bc
from rclip_policy.data.demos import DemoConfig, rollout_expert
from rclip_policy.encoders import build_encoder
from rclip_policy.encoders.featurize import encode_episode
from rclip_policy.pipeline.saved import load_run_policy
from rclip_policy.rollouts.feature_cache import cached_dataset_features

SHIFTS = ("camera=0.003", "light=0.1", "texture=0.15", "camera=0.01")
FIRST_SEED = 500_000  # far from the demos' (0...) and the test episodes' (1_000_000...) seeds


def collect(out: Path, task: str, n: int, mount: float, expert: str) -> None:
    """Held-out expert episodes, canonical and under each shift, from the same reset seeds (same states)."""
    cfg = DemoConfig(task=task, mount_shift=mount, expert=expert)
    for label in ("canonical", *SHIFTS):
        path = out / f"{label}.npz"
        if path.exists():
            continue
        env = cfg.env(shift=None if label == "canonical" else label)
        eps = [rollout_expert(env, FIRST_SEED + i, cfg.noise, expert) for i in range(n)]
        env.close()
        np.savez_compressed(path, rgb=np.concatenate([e.rgb[:-1] for e in eps]),
                            mask=np.concatenate([e.mask[:-1] for e in eps]),
                            first=np.stack([e.rgb[0] for e in eps]), first_mask=np.stack([e.mask[0] for e in eps]),
                            proprio=np.concatenate([e.proprio[:-1] for e in eps]),
                            actions=np.concatenate([e.actions for e in eps]),
                            lengths=np.array([e.length for e in eps]), instruction=env.instruction)
        print(f"{label}: {sum(e.length for e in eps)} steps, {sum(e.succeeded for e in eps)}/{n} succeeded",
              flush=True)


def load_condition(out: Path, label: str) -> dict[str, np.ndarray]:
    return dict(np.load(out / f"{label}.npz"))


def features(encoder, cond: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(image, text) raw features per step, each episode started from its own first frame."""
    imgs, txts, lo = [], [], 0
    for i, n in enumerate(cond["lengths"]):
        rgb = np.concatenate([cond["first"][i:i + 1], cond["rgb"][lo + 1:lo + n]])
        mask = np.concatenate([cond["first_mask"][i:i + 1], cond["mask"][lo + 1:lo + n]])
        img, txt = encode_episode(encoder, str(cond["instruction"]), rgb, mask)
        imgs.append(img), txts.append(np.broadcast_to(txt, (n, txt.shape[1])) if len(txt) == 1 else txt[:n])
        lo += n
    return np.concatenate(imgs), np.concatenate(txts)


def cached_features(out: Path, encoder, weights: str, label: str) -> tuple[np.ndarray, np.ndarray]:
    key = f"{encoder.name}-{hashlib.sha1(weights.encode()).hexdigest()[:8]}"
    path = out / f"feat-{key}-{label}.npz"
    if path.exists():
        d = np.load(path)
        return d["image"], d["text"]
    img, txt = features(encoder, load_condition(out, label))
    np.savez(path, image=img, text=txt)
    return img, txt


@torch.no_grad()
def policy_inputs(head, img: np.ndarray, txt: np.ndarray, proprio: np.ndarray) -> np.ndarray:
    hi = head.image(torch.as_tensor(img)).numpy() if head is not None else img
    ht = head.text(torch.as_tensor(txt)).numpy() if head is not None else txt
    return np.concatenate([hi, ht, proprio], axis=1).astype(np.float32)


@torch.no_grad()
def metrics(policy: BCPolicy, x_c: np.ndarray, x_s: np.ndarray, actions: np.ndarray) -> dict[str, float]:
    a_c, a_s = policy.act(x_c), policy.act(x_s)
    di = policy.image_dim
    z = lambda x: ((torch.as_tensor(x) - policy.in_mean) / policy.in_std).numpy()[:, :di]
    zc, zs = z(x_c), z(x_s)
    return {"err_c": float(np.mean((a_c - actions) ** 2)), "err_s": float(np.mean((a_s - actions) ** 2)),
            "move": float(np.mean((a_s - a_c) ** 2)),
            "z_img": float(np.sqrt(np.mean(np.sum((zs - zc) ** 2, 1)))),
            "z_ref": float(np.sqrt(np.mean(np.sum((zc[1:] - zc[:-1]) ** 2, 1))))}


def score_policy(out: Path, policy: BCPolicy, head, encoder, weights: str, tag: str) -> list[dict]:
    canon = load_condition(out, "canonical")
    img_c, txt_c = cached_features(out, encoder, weights, "canonical")
    x_c = policy_inputs(head, img_c, txt_c, canon["proprio"])
    rows = []
    for label in SHIFTS:
        cond = load_condition(out, label)
        assert np.allclose(cond["proprio"], canon["proprio"]), f"{label}: the states differ from the canonical ones"
        img_s, txt_s = cached_features(out, encoder, weights, label)
        m = metrics(policy, x_c, policy_inputs(head, img_s, txt_s, cond["proprio"]), canon["actions"])
        rows.append({"policy": tag, "shift": label, **m})
        print(f"{tag:40s} {label:14s} " + " ".join(f"{k} {v:7.4f}" for k, v in m.items()), flush=True)
    return rows


def run_encoder(meta: dict):
    weights = meta["config"]["weights"]
    # the feature files are keyed by the weights' fingerprint (None: the build shipped when the run was made)
    return build_encoder(meta["encoder"], weights=weights), meta["encoder_identity"]["weights_fingerprint"]


def score(out: Path, runs: list[Path], which: str) -> None:
    rows = []
    for run in runs:
        saved = load_run_policy(run)
        encoder, weights = run_encoder(saved.meta)
        rows += score_policy(out, saved.policy(which), saved.head(), encoder, weights, f"{run.name}:{which}")
    (out / "scores.jsonl").open("a").write("".join(json.dumps(r) + "\n" for r in rows))


def block_normalise(policy: BCPolicy, inputs: np.ndarray) -> None:
    """One scale per feature block (image, text) instead of one per dimension; proprio keeps its own."""
    di, dt = policy.image_dim, policy.text_dim
    for lo, hi in ((0, di), (di, di + dt)):
        if hi > lo:
            block = inputs[:, lo:hi] - inputs[:, lo:hi].mean(0)
            scale = float(np.sqrt(np.mean(np.sum(block ** 2, 1)) / (hi - lo))) or 1.0
            policy.in_std[lo:hi] = scale


def variants(out: Path, run: Path, demos: Path, cache: Path, steps: int, noise: tuple[float, ...]) -> None:
    """BC variants trained offline on the run's own demo features and LIV head, scored on the held-out pairs."""
    saved = load_run_policy(run)
    encoder, weights = run_encoder(saved.meta)
    head = saved.head()
    feats = cached_dataset_features(encoder, demos, cache).features
    rows = [(policy_inputs(head, f.image, np.broadcast_to(f.text, (len(f.image), f.text.shape[1])), f.proprio),
             f.actions) for f in feats]
    x = np.concatenate([r[0][:-1] for r in rows])
    y = np.concatenate([r[1] for r in rows])
    di, dt = head_dims(saved.meta)
    ds = BCDataset(x[:, :di], x[:, di:di + dt], x[:, di + dt:], y)
    cfg = BCConfig(steps=steps, seed=int(saved.meta["seed"]), eval_every=steps)
    out_rows = []
    for norm in ("dim", "block"):
        for sigma in noise:
            policy = train_variant(ds, cfg, norm, sigma)
            out_rows += score_policy(out, policy, head, encoder, weights,
                                     f"{run.name}:norm={norm},noise={sigma},steps={steps}")
    (out / "scores.jsonl").open("a").write("".join(json.dumps(r) + "\n" for r in out_rows))


def head_dims(meta: dict) -> tuple[int, int]:
    return int(meta["policy"]["image_dim"]), int(meta["policy"]["text_dim"])


def train_variant(ds: BCDataset, cfg: BCConfig, norm: str, sigma: float) -> BCPolicy:
    """``train_bc`` with block normalisation and / or Gaussian input noise (std ``sigma`` in standardised units,
    image block only) - written here, outside the package, until one of them earns its place."""
    torch.manual_seed(cfg.seed)
    di, dt, dp = ds.dims
    policy = BCPolicy(di, dt, dp, ds.actions.shape[1], cfg.hidden)
    inputs = ds.inputs()
    policy.set_normalisation(inputs, cfg.min_std)
    if norm == "block":
        block_normalise(policy, inputs)
    x, y = torch.as_tensor(inputs), torch.as_tensor(ds.actions)
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    policy.train()
    for _ in range(cfg.steps):
        idx = torch.randint(0, len(x), (cfg.batch_size,), generator=gen)
        xb = x[idx]
        if sigma > 0:  # noise in standardised units: x + sigma * std * eps
            eps = torch.randn(xb.shape[0], di, generator=gen) * sigma * policy.in_std[:di]
            xb = torch.cat([xb[:, :di] + eps, xb[:, di:]], 1)
        loss = torch.mean((policy(xb) - y[idx]) ** 2)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return policy.eval()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("phase", choices=("collect", "score", "variants"))
    p.add_argument("runs", nargs="*", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--task", default="open_microwave")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--mount", type=float, default=0.1)
    p.add_argument("--expert", default="v1")
    p.add_argument("--which", default="best")
    p.add_argument("--run", type=Path)
    p.add_argument("--demos", type=Path)
    p.add_argument("--cache", type=Path)
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--noise", default="0")
    a = p.parse_intermixed_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    if a.phase == "collect":
        collect(a.out, a.task, a.episodes, a.mount, a.expert)
    elif a.phase == "score":
        score(a.out, a.runs, a.which)
    else:
        variants(a.out, a.run, a.demos, a.cache, a.steps, tuple(float(s) for s in a.noise.split(",")))


if __name__ == "__main__":
    sys.exit(main())
