"""Quality gates of the shipped encoders, measured on held-out renders (canonical kitchen scenes, unseen clips).

* :func:`zero_shot_state_gate` (CLIP-mini, gate >= 90% per object): for every held-out scene and object, pick the
  true one of ``state_caption(k, True)`` / ``state_caption(k, False)`` ("the microwave is open" / "... closed")
  by cosine similarity with the image feature.
* :func:`alpha_naming_gate` (Alpha-CLIP-mini, gate >= 90% and clearly above whole-image masks): given one object's
  mask, name it among all kitchen objects ("a photo of the {name}"); the same items with whole-image masks are
  the reference. Objects whose mask is nearly empty in a scene (``min_mask_pixels``) are not asked about.
* :func:`robotic_gates` (Robotic-CLIP-mini, gates >= 80% / >= 90%): on held-out clips, each used forward (frames
  in order, forward instruction) and time-reversed (frames reversed, reverse instruction):

  - ``choice``: pick the clip's instruction among all 12 (``all_instructions()``) from its (first, last) frames.
    Robotic-CLIP scores cos(v_last, p_k) with p_k the text of candidate k conditioned on (first, last); the
    frame-independent encoders score cos(f, t_k) with f = v_last (``image_mode="last"``) or
    normalise(v_last - v_first) (``"delta"``). Exact ties (candidates with identical features) get split
    credit 1/#tied (the expected accuracy of a random tie-break); ``ties`` counts the items with a tie.
  - ``later_closer``: cos(v_last, p) > cos(v_first, p) for the clip's own instruction p.
  - ``spearman``: Spearman rho between frame index and text-frame similarity along the clip
    (Robotic-CLIP: cos(v_t, p(first, t)), the deployment-time query; others cos(v_t, t)); mean over clips.
  - ``text_span_ratio`` (Robotic-CLIP only, gate >= ``SPAN_GATE``): the median over items of
    ||p(first, last) - p(first, first)|| / ||v_last - v_first||, how far the clip's frames move the instruction's
    feature relative to how far they move the image's. It catches an adapter that has collapsed to a constant
    (its text no longer follows the episode), which the choice gate cannot see when every prompt ties with its
    twin under the "replace" substitution.

:func:`plot_similarity` draws the similarity-along-clip curves (the paper's similarity analysis).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from rclip_policy.encoders.base import FrozenEncoder
from rclip_policy.pretrain.clips import ACTIONS, all_instructions
from rclip_policy.pretrain.objects import OBJECTS
from rclip_policy.pretrain.scenes import state_caption
from rclip_policy.pretrain.datasets import ClipSet, SceneSet, min_mask_pixels, object_masks

__all__ = [
    "NAMING_PROMPT",
    "encode_images",
    "zero_shot_state_gate",
    "alpha_naming_gate",
    "robotic_gates",
    "spearman_rho",
    "plot_similarity",
    "gates_markdown",
]

NAMING_PROMPT = "a photo of the {}"
TIE_TOL = 1e-6
# The text-span check's threshold: the instruction's feature must move at least this fraction of the image
# feature's distance along a clip. Set between the collapsed adapter (v3 + consistency 5: 0.07) and the working
# ones (v2 0.87, v3 0.47, v3 + consistency 0.2 0.35) on the held-out clips (results/encoders.md, "Gate 3").
SPAN_GATE = 0.25


def encode_images(encoder: FrozenEncoder, rgb: np.ndarray, mask: np.ndarray | None = None, batch: int = 128) -> torch.Tensor:
    """Batched ``encode_image`` (masks ignored by encoders that do not use them)."""
    out = []
    for i in range(0, len(rgb), batch):
        out.append(encoder.encode_image(rgb[i:i + batch], None if mask is None else mask[i:i + batch]))
    return torch.cat(out) if out else torch.zeros(0, encoder.embed_dim)


def _summary(per_object: dict[str, float], gate: float) -> dict[str, Any]:
    vals = [v for v in per_object.values() if v == v]
    return {"per_object": per_object, "mean": float(np.mean(vals)) if vals else float("nan"),
            "min": float(np.min(vals)) if vals else float("nan"), "gate": gate,
            "failing": [k for k, v in per_object.items() if not v >= gate]}


def zero_shot_state_gate(encoder: FrozenEncoder, scenes: SceneSet, *, object_masks_in: bool = False,
                         gate: float = 0.9) -> dict[str, Any]:
    """Per-object accuracy of choosing the true state caption (whole image; with ``object_masks_in`` an
    Alpha-CLIP encoder gets each object's own mask instead)."""
    k_obj = len(OBJECTS)
    texts = [state_caption(k, on) for k in range(k_obj) for on in (True, False)]
    t = encoder.encode_text(texts).view(k_obj, 2, -1)
    per_object: dict[str, float] = {}
    if not object_masks_in:
        v = encode_images(encoder, scenes.rgb)
        sim = torch.einsum("nd,kcd->nkc", v, t)
        pred = (sim[..., 0] > sim[..., 1]).numpy()
        for k, obj in enumerate(OBJECTS):
            per_object[obj.name] = float((pred[:, k] == scenes.states[:, k]).mean())
    else:
        for k, obj in enumerate(OBJECTS):
            v = encode_images(encoder, scenes.rgb, object_masks(scenes.bits, k))
            sim = v @ t[k].T
            per_object[obj.name] = float(((sim[:, 0] > sim[:, 1]).numpy() == scenes.states[:, k]).mean())
    return {**_summary(per_object, gate), "n_scenes": len(scenes), "prompts": "state_caption(k, True|False)",
            "masks": "object" if object_masks_in else "none (whole image)"}


def alpha_naming_gate(encoder: FrozenEncoder, scenes: SceneSet, *, prompt: str = NAMING_PROMPT,
                      min_pixels_at_128: int = 8, gate: float = 0.9) -> dict[str, Any]:
    """Accuracy of naming the masked object among all kitchen objects, with its mask and with whole-image masks."""
    t = encoder.encode_text([prompt.format(o.name) for o in OBJECTS])
    min_px = min_mask_pixels(scenes.rgb.shape[1], min_pixels_at_128)
    whole = encode_images(encoder, scenes.rgb, np.ones(scenes.bits.shape, np.uint8))
    whole_pred = (whole @ t.T).argmax(1).numpy()
    masked_ok: dict[str, list[bool]] = {}
    whole_ok: dict[str, list[bool]] = {}
    confusion = np.zeros((len(OBJECTS), len(OBJECTS)), int)
    for k, obj in enumerate(OBJECTS):
        m = object_masks(scenes.bits, k)
        keep = np.flatnonzero(m.reshape(len(m), -1).sum(1) >= min_px)
        if not len(keep):
            continue
        v = encode_images(encoder, scenes.rgb[keep], m[keep])
        pred = (v @ t.T).argmax(1).numpy()
        np.add.at(confusion, (k, pred), 1)
        masked_ok[obj.name] = list(pred == k)
        whole_ok[obj.name] = list(whole_pred[keep] == k)
    flat = lambda d: [x for v in d.values() for x in v]  # noqa: E731
    per_masked = {k: float(np.mean(v)) for k, v in masked_ok.items()}
    per_whole = {k: float(np.mean(v)) for k, v in whole_ok.items()}
    return {"masked": float(np.mean(flat(masked_ok))) if masked_ok else float("nan"),
            "whole": float(np.mean(flat(whole_ok))) if whole_ok else float("nan"),
            "per_object_masked": per_masked, "per_object_whole": per_whole,
            "n_items": len(flat(masked_ok)), "items_per_object": {k: len(v) for k, v in masked_ok.items()},
            "confusion": confusion.tolist(), "prompt": prompt, "min_pixels": min_px, "gate": gate}


def spearman_rho(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rho (average ranks for ties); NaN when either side is constant."""
    from scipy.stats import spearmanr

    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    return float(spearmanr(x, y).statistic)


def _split_credit(scores: torch.Tensor, target: int) -> tuple[float, bool]:
    best = scores.max()
    tied = (scores >= best - TIE_TOL).nonzero().flatten().tolist()
    return (1.0 / len(tied) if target in tied else 0.0), len(tied) > 1


def _scores(encoder: FrozenEncoder, cands: list[str], target: int, v: torch.Tensor, s: torch.Tensor | None,
            t_plain: torch.Tensor | None, order: list[int],
            image_mode: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, float]:
    """One clip in one direction: (candidate scores, the target text p, similarities along the clip, text span).

    The text span is ||p(first, last) - p(first, first)||, how far the clip's frames move the instruction's
    feature (NaN for a frame-independent text).

    ``v``: (T, D) image features of the clip; ``s``: its (T, E) frame embeddings (Robotic-CLIP) or None, when
    ``t_plain`` holds the frame-independent candidate texts."""
    first, last = order[0], order[-1]
    if s is not None:
        k, t_len = len(cands), len(order)
        p_all = encoder.encode_text_with_frame_embeddings(cands, s[first].expand(k, -1), s[last].expand(k, -1))
        # along the clip: the text of the deployment-time query (first frame, frame t)
        p_t = encoder.encode_text_with_frame_embeddings([cands[target]] * t_len, s[first].expand(t_len, -1),
                                                         s[order])
        span = float((p_t[-1] - p_t[0]).norm())
        return p_all @ v[last], p_all[target], (p_t * v[order]).sum(-1), span
    f = v[last] if image_mode == "last" else torch.nn.functional.normalize(v[last] - v[first], dim=-1)
    return t_plain @ f, t_plain[target], v[order] @ t_plain[target], float("nan")


def robotic_gates(encoder: FrozenEncoder, clips: ClipSet, *, image_mode: str = "last", choice_gate: float = 0.8,
                  order_gate: float = 0.9, span_gate: float = SPAN_GATE) -> dict[str, Any]:
    """The instruction-choice, later-frame-closer and similarity-along-clip measurements (module docstring)."""
    if image_mode not in ("last", "delta"):
        raise ValueError(f"image_mode must be 'last' or 'delta', got {image_mode!r}")
    cands = all_instructions()
    n, t_len = clips.rgb.shape[:2]
    flat_rgb = clips.rgb.reshape(n * t_len, *clips.rgb.shape[2:])
    flat_mask = clips.mask.reshape(n * t_len, *clips.mask.shape[2:])
    v = encode_images(encoder, flat_rgb, flat_mask).view(n, t_len, -1)
    robotic = bool(encoder.text_depends_on_frames)
    s = torch.cat([encoder.encode_frame_embedding(flat_rgb[i:i + 128], flat_mask[i:i + 128])
                   for i in range(0, len(flat_rgb), 128)]).view(n, t_len, -1) if robotic else None
    t_plain = None if robotic else encoder.encode_text(cands)
    rows: dict[str, list] = {"choice": [], "object": [], "ties": [], "later": [], "rho": [], "text_span": [],
                             "image_span": []}
    by_dir: dict[str, dict[str, list]] = {d: {"choice": [], "later": [], "rho": []} for d in ("forward", "reverse")}
    curves: dict[str, list[np.ndarray]] = {"forward": [], "reverse": []}
    for c in range(n):
        a = int(clips.action[c])
        for direction in ("forward", "reverse"):
            order = list(range(t_len)) if direction == "forward" else list(range(t_len))[::-1]
            instr = ACTIONS[a].forward if direction == "forward" else ACTIONS[a].reverse
            target = cands.index(instr)
            scores, p, sims, text_span = _scores(encoder, cands, target, v[c], None if s is None else s[c],
                                                 t_plain, order, image_mode)
            credit, tie = _split_credit(scores, target)
            later = bool(float(v[c, order[-1]] @ p) > float(v[c, order[0]] @ p))
            rho = spearman_rho(np.arange(t_len), sims.numpy())
            rows["choice"].append(credit)
            rows["ties"].append(tie)
            rows["object"].append(cands[int(scores.argmax())].split()[-1] == instr.split()[-1])
            rows["later"].append(later)
            rows["rho"].append(rho)
            rows["text_span"].append(text_span)
            rows["image_span"].append(float((v[c, order[-1]] - v[c, order[0]]).norm()))
            for key, value in (("choice", credit), ("later", later), ("rho", rho)):
                by_dir[direction][key].append(value)
            curves[direction].append(sims.numpy())
    out = _gate_summary(rows, by_dir, curves, choice_gate, order_gate, n, len(cands), robotic, image_mode)
    out["text_span_gate"] = span_gate
    out["text_span_ok"] = bool(out["text_span_ratio"] >= span_gate) if robotic else None
    return out


def _gate_summary(rows: dict[str, list], by_dir: dict[str, dict[str, list]], curves: dict[str, list[np.ndarray]],
                  choice_gate: float, order_gate: float, n_clips: int, n_cands: int, robotic: bool,
                  image_mode: str) -> dict[str, Any]:
    """``robotic_gates``' result from its per-item rows."""
    mean = lambda x: float(np.nanmean(np.asarray(x, float))) if len(x) else float("nan")  # noqa: E731
    text_span, image_span = np.asarray(rows["text_span"], float), np.asarray(rows["image_span"], float)
    ratio = float(np.median(text_span / np.maximum(image_span, 1e-12))) if robotic and len(text_span) else float("nan")
    return {
        "choice": mean(rows["choice"]), "choice_gate": choice_gate,
        "object_choice": mean(rows["object"]), "ties": int(np.sum(rows["ties"])),
        "later_closer": mean(rows["later"]), "later_gate": order_gate,
        "spearman": mean(rows["rho"]), "spearman_undefined": int(np.isnan(np.asarray(rows["rho"], float)).sum()),
        "by_direction": {d: {k: mean(x) for k, x in r.items()} for d, r in by_dir.items()},
        "curves": {d: np.stack(x).mean(0).tolist() if x else [] for d, x in curves.items()},
        "curves_rise": {d: (np.stack(x) - np.stack(x)[:, :1]).mean(0).tolist() if x else [] for d, x in curves.items()},
        "text_span": float(np.median(text_span)) if robotic and len(text_span) else float("nan"),
        "image_span": float(np.median(image_span)) if len(image_span) else float("nan"),
        "text_span_ratio": ratio,
        "n_items": len(rows["choice"]), "n_clips": n_clips, "candidates": n_cands,
        "image_features": "v_last with p(first, last)" if robotic else
        ("v_last" if image_mode == "last" else "normalise(v_last - v_first)"),
    }


def plot_similarity(results: dict[str, dict[str, Any]], path: str | Path) -> Path:
    """Mean rise of text-frame similarity along held-out clips (sim_t - sim_0), per encoder and direction."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for ax, direction in zip(axes, ("forward", "reverse")):
        for name, r in results.items():
            y = r["curves_rise"][direction]
            rho = r["by_direction"][direction]["rho"]
            ax.plot(range(len(y)), y, marker="o", label=f"{name} (rho {rho:+.2f})")
        ax.axhline(0, color="grey", lw=0.5)
        ax.set_title(f"held-out clips, {direction}" + (" (frames reversed, reverse instruction)"
                                                        if direction == "reverse" else " (forward instruction)"),
                     fontsize=9)
        ax.set_xlabel("frame (of 8, in the clip's time order)")
        ax.legend(fontsize=7)
    axes[0].set_ylabel("cos(frame, text) - at first frame")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _pct(x: float) -> str:
    return "n/a" if x != x else f"{100 * x:.1f}%"


def _span(r: dict[str, Any]) -> str:
    ratio = r.get("text_span_ratio", float("nan"))
    if ratio != ratio:
        return "n/a"
    return f"{ratio:.2f} ({'ok' if r['text_span_ok'] else 'collapsed'}; gate {r['text_span_gate']:.2f})"


def gates_markdown(gates: dict[str, Any]) -> str:
    """Markdown tables of the gate figures produced by :func:`rclip_policy.pretrain.build.run_gates`."""
    lines = []
    if "clip_zero_shot" in gates:
        z = gates["clip_zero_shot"]
        names = list(z["per_object"])
        lines += ["| zero-shot state (CLIP-mini) | " + " | ".join(names) + " | mean |",
                  "|---|" + "---|" * (len(names) + 1),
                  "| accuracy | " + " | ".join(_pct(z["per_object"][k]) for k in names) + f" | {_pct(z['mean'])} |", ""]
    if "alpha_naming" in gates:
        a = gates["alpha_naming"]
        names = list(a["per_object_masked"])
        lines += ["| naming the masked object | " + " | ".join(names) + " | all |",
                  "|---|" + "---|" * (len(names) + 1)]
        for label, key, tot in (("Alpha-CLIP-mini, object mask", "per_object_masked", "masked"),
                                ("Alpha-CLIP-mini, whole-image mask", "per_object_whole", "whole")):
            lines.append(f"| {label} | " + " | ".join(_pct(a[key][k]) for k in names) + f" | {_pct(a[tot])} |")
        if "clip_naming" in gates:
            c = gates["clip_naming"]
            lines.append("| CLIP-mini (no mask channel) | " + " | ".join(_pct(c["per_object_masked"].get(k, float('nan')))
                                                                   for k in names) + f" | {_pct(c['masked'])} |")
        lines.append("")
    if "robotic" in gates:
        lines += ["| encoder | image features | 12-way choice | (ties) | object only | later frame closer | "
                  "Spearman rho (fwd / rev) | text span / image span |", "|---|---|---|---|---|---|---|---|"]
        for name, r in gates["robotic"].items():
            d = r["by_direction"]
            lines.append(f"| {name} | {r['image_features']} | {_pct(r['choice'])} | {r['ties']}/{r['n_items']} | "
                         f"{_pct(r['object_choice'])} | {_pct(r['later_closer'])} | {r['spearman']:+.3f} "
                         f"({d['forward']['rho']:+.3f} / {d['reverse']['rho']:+.3f}) | {_span(r)} |")
        lines.append("")
    return "\n".join(lines)
