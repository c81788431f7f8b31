"""How far a visual shift moves Robotic-CLIP-mini's image and (frame-dependent) text features, against how far the
task moves them: on the held-out expert states of ``experiments/bc-shift-proxy`` (``proxy.py collect``).

    python experiments/robotic-text-drift/drift.py --data /tmp/proxy shipped:robotic-mini@v2 shipped:robotic-mini \
        file:cache/build-v4r/weights/robotic-mini.safetensors

Per weights and shift, for the image and the text features (raw encoder outputs, no LIV head):
  /span  median displacement between the canonical and the shifted render of a state, over the median distance
         between an episode's first and last canonical feature (how far the whole task moves it);
  /step  the same displacement over the mean distance between consecutive canonical frames (one step);
  and, for the text, the median displacement and span themselves (L2 of unit-norm features).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bc-shift-proxy"))
import proxy  # noqa: E402 - the paired episodes and their featurisation

from rclip_policy.encoders import build_encoder  # noqa: E402


def ratios(canon: np.ndarray, shifted: np.ndarray, lengths: np.ndarray) -> tuple[float, float, float, float]:
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    moved = np.median(np.linalg.norm(shifted - canon, axis=1))
    span = np.median([np.linalg.norm(canon[s + n - 1] - canon[s]) for s, n in zip(starts, lengths)])
    step = np.mean(np.concatenate([np.linalg.norm(np.diff(canon[s:s + n], axis=0), axis=1)
                                   for s, n in zip(starts, lengths)]))
    return float(moved / span), float(moved / step), float(moved), float(span)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("weights", nargs="+", help="robotic weight specs (shipped:robotic-mini@v2, file:...)")
    p.add_argument("--data", type=Path, required=True, help="proxy.py collect's folder")
    p.add_argument("--encoder", default="robotic")
    a = p.parse_args(argv)
    canon = proxy.load_condition(a.data, "canonical")
    for weights in a.weights:
        enc = build_encoder(a.encoder, weights=weights)
        img_c, txt_c = proxy.features(enc, canon)
        for label in proxy.SHIFTS:
            img_s, txt_s = proxy.features(enc, proxy.load_condition(a.data, label))
            (ri, si, _, _), (rt, st, mt, sp) = (ratios(img_c, img_s, canon["lengths"]),
                                                ratios(txt_c, txt_s, canon["lengths"]))
            print(f"{weights:55s} {label:13s} image /span {ri:.2f} /step {si:5.1f}   "
                  f"text /span {rt:.2f} /step {st:5.1f} (moved {mt:.4f}, span {sp:.4f})", flush=True)


if __name__ == "__main__":
    main()
