"""The fourth quality gate, invariance: does a visual shift move an encoder's features less than the task does?

On expert states of the tasks (:mod:`.expert_views`: the same simulator state, canonical vs shifted render), per
encoder and per view, in two feature spaces:

* ``img``: the image features (unit norm, what the feature cache stores);
* ``bc``: what the BC policy's first layer sees: image + instruction features (frame-dependent for Robotic-CLIP,
  so a shift moves them too; ``encoders.featurize.encode_episode``), standardised per dimension by
  ``BCPolicy.set_normalisation`` fitted on the task's canonical kept frames (a proxy for the demos; the LIV head
  the pipeline puts before BC, a residual MLP that starts at the identity, is left out).

Per episode: ``ratio``, the mean L2 displacement of a state's features over the distance between the episode's
first and last canonical frame (the path the policy reads progress from); ``nn``, the fraction of shifted frames
whose nearest canonical frame of the same episode is the right one within +-1 kept frame; ``cos``, the cosine
distance of the image features. Over episodes: the median of ratios (a few episodes' features hardly move, so
their denominators are tiny), the mean of the rest.

``steps``: the same displacement in task steps, over the mean distance between each kept canonical frame and the
frame one env step from it (``expert_views.NEXT``; only when the views have it). The episode's path is tens of
steps long, so a displacement at the gate's threshold can still be several task steps: the unit a BC policy,
which must tell consecutive states apart, is sensitive in (``experiments/shift-smoothing/``). Reported, not gated.

The reference row ``other seed`` puts another canonical episode of the same task (its frame at the same kept
index) in place of the shifted one: the variation between episodes that the policy is trained across. The gate
is met for a view when, in both spaces, ``ratio <= the reference ratio`` and ``nn >= nn_gate`` (0.6);
:data:`GATE_VIEWS` are the gate's views, the held-out part (:mod:`.shift_ranges`) is reported beside them.
"""

from __future__ import annotations

from itertools import permutations
from typing import Any, Sequence

import numpy as np

from rclip_policy.envs.tasks import get_task
from rclip_policy.pretrain.expert_views import CANON, NEXT, Views, ViewsConfig, roll_label, scene_label

__all__ = ["GATE_SHIFTS", "GATE_ROLL", "OTHER", "NN_GATE", "SPACES", "cosine_distance", "bc_normalisation", "ratio",
           "task_steps",
           "rms_spread", "nn_hits", "nn_chance", "episode_metrics", "per_episode_metrics", "aggregate",
           "episode_features", "gate_views_config", "invariance_gate", "measure_invariance", "gate_build", "invariance_markdown"]

GATE_SHIFTS = ("camera=0.003", "camera=0.01", "light=0.3", "texture=0.15")
GATE_ROLL = 2  # pixels: the 2-pixel roll of the gate
OTHER = "other seed"  # the reference row: another canonical episode in place of the shifted one
NN_GATE = 0.6
SPACES = ("img", "bc")


# ---- statistics (pure) -----------------------------------------------------------------------------------
def cosine_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K,) 1 - cos of matching rows of (K, D) ``a`` and ``b``."""
    num = (a * b).sum(axis=1)
    return 1.0 - num / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)


def bc_normalisation(inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) per dimension as ``BCPolicy.set_normalisation`` stores them (near-constant dims: std 1)."""
    from rclip_policy.baselines.bc import BCConfig, BCPolicy  # noqa: PLC0415

    policy = BCPolicy(inputs.shape[1], 0, proprio_dim=0)
    policy.set_normalisation(inputs, BCConfig.min_std)
    return policy.in_mean.numpy().astype(np.float64), policy.in_std.numpy().astype(np.float64)


def _displacement(canon: np.ndarray, other: np.ndarray, unit: float) -> float:
    """Mean L2 distance of matching rows of ``canon`` and ``other``, in units of ``unit``."""
    return float(np.linalg.norm(other - canon, axis=1).mean() / max(unit, 1e-12))


def ratio(canon: np.ndarray, other: np.ndarray) -> float:
    """Mean L2 distance of matching rows over the distance between the first and last canonical row."""
    return _displacement(canon, other, float(np.linalg.norm(canon[-1] - canon[0])))


def task_steps(canon: np.ndarray, other: np.ndarray, neighbour: np.ndarray) -> float:
    """Mean L2 distance of matching rows of ``other`` and ``canon`` over that of ``neighbour`` (each canonical
    row's state one env step away) and ``canon``: the displacement in task steps."""
    return _displacement(canon, other, float(np.linalg.norm(neighbour - canon, axis=1).mean()))


def rms_spread(canon: np.ndarray) -> float:
    """RMS distance of the rows to their mean (the episode's feature spread)."""
    return float(np.sqrt(((canon - canon.mean(axis=0)) ** 2).sum(axis=1).mean()))


def nn_hits(canon: np.ndarray, other: np.ndarray, tol: int = 1) -> float:
    """Fraction of rows i of ``other`` whose nearest row of ``canon`` (L2) is within ``tol`` of i."""
    d = np.linalg.norm(other[:, None, :] - canon[None, :, :], axis=2)
    return float(np.mean(np.abs(d.argmin(axis=1) - np.arange(len(other))) <= tol))


def nn_chance(k: int, tol: int = 1) -> float:
    """``nn_hits`` of a uniformly random nearest row among ``k``."""
    i = np.arange(k)
    return float(np.mean([(np.abs(np.arange(k) - j) <= tol).mean() for j in i]))


def episode_metrics(img_c: np.ndarray, img_o: np.ndarray, bc_c: np.ndarray, bc_o: np.ndarray,
                    next_step: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, float]:
    """One episode's figures: canonical (``_c``) vs other (``_o``) rows of the image and the BC-input space;
    with ``next_step`` (the (image, BC input) rows one env step from the canonical ones) also in task steps."""
    out = {"cos": float(cosine_distance(img_c, img_o).mean()), "ratio_img": ratio(img_c, img_o),
           "ratio_bc": ratio(bc_c, bc_o),
           "ratio_bc_rms": _displacement(bc_c, bc_o, rms_spread(bc_c)),
           "nn_img": nn_hits(img_c, img_o), "nn_bc": nn_hits(bc_c, bc_o), "nn_chance": nn_chance(len(img_c))}
    if next_step is not None:
        out |= {"steps_img": task_steps(img_c, img_o, next_step[0]), "steps_bc": task_steps(bc_c, bc_o, next_step[1])}
    return out


def per_episode_metrics(feats: Sequence[tuple[Views, dict]], views: Sequence[str]
                        ) -> dict[tuple[str, str], list[dict[str, float]]]:
    """(task, view or ``OTHER``) -> per-episode figures. ``feats``: (episode, view key -> (image (K, D),
    image + text (K, D + D'))); the BC space is standardised per task on its canonical frames. With the ``NEXT``
    key (``ViewsConfig.step_reference``) the figures include the task-step ones."""
    by_task: dict[str, list[dict]] = {}
    for v, f in feats:
        by_task.setdefault(v.task, []).append(f)
    per: dict[tuple[str, str], list[dict[str, float]]] = {}
    for task, eps in by_task.items():
        mean, std = bc_normalisation(np.concatenate([f[CANON][1] for f in eps]))
        z = [{k: (img, (full - mean) / std) for k, (img, full) in f.items()} for f in eps]
        for e in z:
            for view in views:
                per.setdefault((task, view), []).append(episode_metrics(e[CANON][0], e[view][0], e[CANON][1],
                                                                        e[view][1], e.get(NEXT)))
        for a, b in permutations(range(len(z)), 2):
            (ia, ba), (ib, bb) = z[a][CANON], z[b][CANON]
            if len(ia) == len(ib):  # the same kept indices = the same progress through the episode
                per.setdefault((task, OTHER), []).append(episode_metrics(ia, ib, ba, bb, z[a].get(NEXT)))
    return per


def aggregate(per_episode: list[dict[str, float]]) -> dict[str, float]:
    """Over episodes: the median of the ratios (an episode whose features hardly move during the task has a
    tiny denominator: clip on slide_cabinet gives ratios of 15-30), the mean of everything else."""
    return {k: float((np.median if k.startswith(("ratio", "steps")) else np.mean)([m[k] for m in per_episode]))
            for k in per_episode[0]}


# ---- encoding --------------------------------------------------------------------------------------------
def episode_features(encoder: Any, views: Views) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """view key -> (image (K, D), image + text (K, D + D')) of one episode, by the pipeline's featurize rule."""
    from rclip_policy.encoders.featurize import encode_episode  # noqa: PLC0415
    from rclip_policy.encoders.contract import declared  # noqa: PLC0415

    out = {}
    instruction = get_task(views.task).instruction
    for key, rgb in views.rgb.items():
        mask = views.mask[key] if declared(encoder).needs_mask else None
        image, text = encode_episode(encoder, instruction, rgb, mask)
        text = np.repeat(text, len(image), axis=0) if len(text) == 1 else text
        image = np.asarray(image, np.float64)
        out[key] = (image, np.concatenate([image, np.asarray(text, np.float64)], axis=1))
    return out


# ---- the gate --------------------------------------------------------------------------------------------
def gate_views_config(heldout: bool = True, **kw: Any) -> ViewsConfig:
    """The gate's :class:`ViewsConfig`: :data:`GATE_SHIFTS` (+ the held-out part), the 2-pixel roll."""
    from rclip_policy.pretrain.shift_ranges import heldout_views  # noqa: PLC0415

    shifts = kw.pop("shifts", GATE_SHIFTS + (heldout_views() if heldout else ()))
    return ViewsConfig(shifts=tuple(shifts), roll=kw.pop("roll", GATE_ROLL), **kw)


def _figures(row: dict[str, float], space: str) -> dict[str, float]:
    """One space's ratio and nn, and its task steps when measured (reported, not gated)."""
    steps = {"steps": row[f"steps_{space}"]} if f"steps_{space}" in row else {}
    return {"ratio": row[f"ratio_{space}"], "nn": row[f"nn_{space}"], **steps}


def _space(row: dict[str, float], ref: dict[str, float], space: str, nn_gate: float) -> dict[str, Any]:
    """One space's cell: its figures, met when the ratio is within the reference's and nn >= ``nn_gate``."""
    cell = _figures(row, space)
    return {**cell, "met": bool(cell["ratio"] <= ref[f"ratio_{space}"] and cell["nn"] >= nn_gate)}


def invariance_gate(feats: Sequence[tuple[Views, dict]], cfg: ViewsConfig, *, nn_gate: float = NN_GATE,
                    heldout: Sequence[str] = ()) -> dict[str, Any]:
    """One encoder's gate from its episode features (:func:`episode_features` of each episode of ``cfg``).

    ``heldout``: the view labels that are the held-out part (reported, with their own verdict ``heldout_met``);
    the scene views (``cfg.scenes``) are reported with part ``scene`` and no verdict of their own; every other
    view of ``cfg.views`` is a gate view (verdict ``met``)."""
    scenes = set(map(scene_label, cfg.scenes))
    per = per_episode_metrics(feats, cfg.views)
    pooled = {view: aggregate([m for (_, v), ms in per.items() if v == view for m in ms])
              for view in (*cfg.views, OTHER) if any(v == view for _, v in per)}
    if OTHER not in pooled:
        raise ValueError("the gate needs the between-episode reference: give at least 2 seeds per task with "
                         "episodes of the same number of kept frames")
    ref = pooled[OTHER]
    rows: dict[str, Any] = {}
    for view in cfg.views:
        row = pooled[view]
        cells = {s: _space(row, ref, s, nn_gate) for s in SPACES}
        part = "scene" if view in scenes else "held-out" if view in heldout else "gate"
        rows[view] = {"part": part, "cos": row["cos"], **cells,
                      "met": all(c["met"] for c in cells.values()), "n": len(feats)}
    verdict = lambda part: all(r["met"] for r in rows.values() if r["part"] == part)  # noqa: E731
    return {"views": rows, "reference": {"cos": ref["cos"], **{s: _figures(ref, s) for s in SPACES}},
            "met": verdict("gate"), "heldout_met": verdict("held-out") if heldout else None,
            "nn_gate": nn_gate, "nn_chance": ref["nn_chance"], "episodes": len(feats),
            "config": {"tasks": list(cfg.tasks), "seeds": list(cfg.seeds), "frames": cfg.frames,
                       "image_size": cfg.image_size, "mount_shift": cfg.mount_shift, "noise": cfg.noise,
                       "roll": roll_label(cfg.roll) if cfg.roll else None, "scene": cfg.scene,
                       "scenes": list(cfg.scenes)}}


def measure_invariance(encoders: dict[str, Any], cfg: ViewsConfig, *, heldout: Sequence[str] = (),
                       nn_gate: float = NN_GATE, log: Any = None) -> dict[str, dict[str, Any]]:
    """Render ``cfg``'s views once, then gate every encoder of ``encoders`` (label -> encoder object) on them."""
    import time  # noqa: PLC0415

    import torch  # noqa: PLC0415

    from rclip_policy.pretrain.expert_views import collect_views  # noqa: PLC0415

    t0 = time.perf_counter()
    views = collect_views(cfg)
    if log:
        log(f"rendered {len(views)} episodes x {len(cfg.views) + 1} views in {time.perf_counter() - t0:.0f} s")
    out = {}
    with torch.no_grad():
        for label, encoder in encoders.items():
            t = time.perf_counter()
            out[label] = invariance_gate([(v, episode_features(encoder, v)) for v in views], cfg, nn_gate=nn_gate,
                                         heldout=heldout)
            out[label]["seconds"] = round(time.perf_counter() - t, 1)
            if log:
                log(f"{label}: encoded in {out[label]['seconds']:.0f} s")
    return out


def gate_build(out: Any, names: Sequence[str], *, device: str = "cpu", cfg: ViewsConfig | None = None,
               log: Any = None) -> dict[str, dict[str, Any]]:
    """The gate (with the held-out part) of a build's checkpoints in folder ``out``: encoder names (``clip``, ...)
    -> their ``SHIPPED_NAMES`` files there. Keys: ``clip@v2`` for a known build (``encoders.versions``), else
    ``clip@<weights fingerprint>``, so an old and a new build sit side by side in one gates JSON."""
    from pathlib import Path  # noqa: PLC0415

    from rclip_policy.encoders.versions import build_in  # noqa: PLC0415
    from rclip_policy.encoders.weights import weights_fingerprint  # noqa: PLC0415
    from rclip_policy.pipeline.config import KitchenRunConfig  # noqa: PLC0415
    from rclip_policy.pipeline.encoder_source import build_run_encoder  # noqa: PLC0415
    from rclip_policy.pretrain.config import SHIPPED_NAMES  # noqa: PLC0415
    from rclip_policy.pretrain.shift_ranges import heldout_views  # noqa: PLC0415

    encoders, ident = {}, {}
    for name in names:
        spec = f"file:{Path(out) / SHIPPED_NAMES[name]}.safetensors"
        fingerprint = weights_fingerprint(spec)
        key = f"{name}@{build_in(SHIPPED_NAMES[name], Path(out)) or fingerprint}"
        encoders[key] = build_run_encoder(KitchenRunConfig(encoder=name, weights=spec, device=device))
        ident[key] = {"encoder": name, "weights": spec, "weights_fingerprint": fingerprint}
    results = measure_invariance(encoders, cfg or gate_views_config(), heldout=heldout_views(), log=log)
    return {k: r | ident[k] for k, r in results.items()}


def _cell(c: dict[str, Any]) -> str:
    return f"{c['ratio']:.2f} / {c['nn']:.2f}" + ("" if c.get("met", True) else " ✗")


def _steps(img: dict[str, Any], bc: dict[str, Any]) -> str:
    return f"{img['steps']:.1f} / {bc['steps']:.1f}" if "steps" in img else "-"


def invariance_markdown(results: dict[str, dict[str, Any]]) -> str:
    """One table: per encoder, the reference row, then each view's ``ratio / nn`` in both spaces, the task steps
    (image / BC input) and the verdict."""
    lines = ["| encoder | view | part | img ratio / nn | bc ratio / nn | task steps img / bc | met |",
             "|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        ref = r["reference"]
        lines.append(f"| {name} | {OTHER} (reference) | | {_cell(ref['img'])} | {_cell(ref['bc'])} | "
                     f"{_steps(ref['img'], ref['bc'])} | |")
        for view, v in r["views"].items():
            lines.append(f"| {name} | {view} | {v['part']} | {_cell(v['img'])} | {_cell(v['bc'])} | "
                         f"{_steps(v['img'], v['bc'])} | {'yes' if v['met'] else 'no'} |")
        held = "" if r["heldout_met"] is None else f"; held-out part: {'met' if r['heldout_met'] else 'not met'}"
        lines.append(f"| {name} | **gate** | | | | | **{'MET' if r['met'] else 'NOT MET'}**{held} |")
    return "\n".join(lines)
