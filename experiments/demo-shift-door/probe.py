"""Why does --demo-shift (camera=0.006,light=0.2,texture=0.2,views=2) take alpha's open_left_door to 0/60?

Offline probe on the cached features (no simulator): per task, how far a render's frozen features sit from its
clean frame's (same state), against how far the clean features move over the episode; and the saved policies'
action error on the clean demo frames (plain vs ablation, same seed).
usage: python probe.py RUNS_DIR  (the folder holding cache/, data/demos/ and the sweeps' folders OUT/records/)"""
from __future__ import annotations

import glob
import json
import sys
from pathlib import Path

import numpy as np
import torch

from rclip_policy.pipeline.saved import load_run_policy
from rclip_policy.pipeline.training import bc_dataset
from rclip_policy.rollouts.feature_cache import EpisodeFeatures

SPEC = "camera0p006_light0p2_texture0p2_views2"  # the ablation row's renders (their dataset / cache slug)


def episodes(path: str) -> list[dict[str, np.ndarray]]:
    with np.load(path, allow_pickle=False) as z:
        lengths, rows = z["lengths"], z["text_rows"]
        img = np.split(z["image"], np.cumsum(lengths + 1)[:-1])
        txt = np.split(z["text"], np.cumsum(rows)[:-1])
        pro = np.split(z["proprio"], np.cumsum(lengths + 1)[:-1])
        act = np.split(z["actions"], np.cumsum(lengths)[:-1])
    return [dict(image=i, text=t, proprio=p, actions=a) for i, t, p, a in zip(img, txt, pro, act)]


def cos_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return 1 - (a * b).sum(-1)


def drift(task: str, cache: Path) -> None:
    clean_f = [f for f in glob.glob(str(cache / f"alpha-{task}-*")) if "dshift" not in f][0]
    view_f = [f for f in glob.glob(str(cache / f"alpha-{task}-*")) if f"dshift-{SPEC}" in f][0]
    clean, views = episodes(clean_f), episodes(view_f)
    n = len(clean)
    d_view, d_prog, d_step = [], [], []
    for k, v in enumerate(views):
        c = clean[k % n]
        assert np.allclose(c["proprio"], v["proprio"]) and len(c["image"]) == len(v["image"])
        d_view.append(cos_dist(c["image"], v["image"]).mean())
    for c in clean:
        d_prog.append(cos_dist(c["image"][:1], c["image"][-1:]).item())
        d_step.append(cos_dist(c["image"][:-10], c["image"][10:]).mean())
    print(f"{task:16s} render-vs-clean {np.mean(d_view):.4f}  first-vs-last {np.mean(d_prog):.4f}  "
          f"10 steps apart {np.mean(d_step):.4f}  ratio render/progress {np.mean(d_view) / np.mean(d_prog):.2f}")


def drift_by_family(task: str, runs: Path) -> None:
    """Least-squares split of a render's feature distance from its clean frames into the three drawn magnitudes
    (render dataset's rclip.json), so the family that moves this task's features most shows."""
    cache, data = runs / "cache", runs / "data" / "demos" / "rclip"
    clean = episodes([f for f in glob.glob(str(cache / f"alpha-{task}-*")) if "dshift" not in f][0])
    views = episodes([f for f in glob.glob(str(cache / f"alpha-{task}-*")) if f"dshift-{SPEC}" in f][0])
    meta = json.load(open(glob.glob(str(data / f"{task}-*dshift-{SPEC}*") + "/rclip.json")[0]))
    mags = np.array([[m["camera"] / 0.006, m["light"] / 0.2, m["texture"] / 0.2] for m in meta["magnitudes"]])
    d = np.array([cos_dist(clean[k % len(clean)]["image"], v["image"]).mean() for k, v in enumerate(views)])
    coef, *_ = np.linalg.lstsq(np.c_[mags, np.ones(len(d))], d, rcond=None)
    top = np.argsort(d)[-3:]
    print(f"{task:16s} distance per full-range family: camera {coef[0]:.4f} light {coef[1]:.4f} "
          f"texture {coef[2]:.4f} (+{coef[3]:.4f}); farthest renders {d[top].round(3)} at {mags[top].round(2).tolist()}")


@torch.no_grad()
def action_error(run_dir: Path, clean: list[dict[str, np.ndarray]]) -> str:
    """The saved policy's mean squared action error on the clean demo frames (per episode, then averaged), its
    inputs made by the pipeline's own ``bc_dataset`` (the head applied as at test time)."""
    saved = load_run_policy(run_dir)
    head = saved.head("cpu")
    data = [bc_dataset([EpisodeFeatures("", "", 0, e["image"], e["text"], e["proprio"], e["actions"])], head,
                       torch.device("cpu")) for e in clean]
    out = []
    for which in ("best", "final"):
        pol = saved.policy(which, "cpu")
        errs = [((pol.act(d.inputs()) - np.clip(d.actions, -1, 1)) ** 2).mean() for d in data]
        out.append(f"{which} {np.mean(errs):.4f}")
    return ", ".join(out)


@torch.no_grad()
def head_progress(run_dir: Path, clean: list[dict[str, np.ndarray]]) -> float:
    """Mean cosine distance between an episode's first and last clean frame after the run's LIV head (how far
    the head spreads the task's progress; BC reads the head's output)."""
    head = load_run_policy(run_dir).head("cpu")
    return float(np.mean([cos_dist(*(head.image(torch.as_tensor(e["image"][[0, -1]])).numpy()[:, None])).item()
                          for e in clean]))


def variant(r: dict) -> str:
    c = r["config"]
    parts = [f"demo-shift {c['demo_shift']}" if c.get("demo_shift") else "plain"]
    parts += [f"augment {c['augment']}"] if c.get("augment") else []
    steps = c.get("steps") or (c.get("bc") or {}).get("steps")
    return " ".join(parts + ([f"steps {steps}"] if steps and steps != 20000 else []))


def main(runs: Path, task: str = "open_left_door") -> None:
    cache = runs / "cache"
    tasks = sorted({Path(f).name.split("-")[1] for f in glob.glob(str(cache / f"alpha-*dshift-{SPEC}*"))})
    for t in tasks:
        drift(t, cache)
        drift_by_family(t, runs)
    clean = episodes([f for f in glob.glob(str(cache / f"alpha-{task}-*")) if "dshift" not in f][0])
    for rec in sorted(glob.glob(str(runs / "*" / "records" / f"alpha__{task}__*" / "record.json"))):
        rec = str(Path(rec).parent)  # a run still training has no record yet
        r = json.load(open(Path(rec) / "record.json"))
        d = r["config"]["details"]
        print(f"s{r['seed']} {variant(r):62s} best {sum(r['outcomes']):2d}/20 (step {d['best_step']}) final "
              f"{sum(d['final_outcomes']):2d}/20 | clean-demo action MSE {action_error(Path(rec), clean)} | "
              f"head first-last {head_progress(Path(rec), clean):.3f}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
