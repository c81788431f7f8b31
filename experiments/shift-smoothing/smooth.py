"""Does averaging a frozen encoder's image feature over small pixel shifts of the frame shrink a camera move's
feature displacement below a task step? (issue 29 / 30; README.md here.)

Reads the renders of ``experiments/bc-shift-proxy/proxy.py collect`` (the same expert states, canonical and
shifted) and prints, per encoder, shift set and visual shift, the proxy's ``z_img / z_ref``: the RMS change of the
per-dimension standardised image feature between the two renders of a state, over the RMS change between two
consecutive canonical frames (one task step); also episode-relative (``relative``) and without the standardisation
(``unscaled``). With the plain set it adds the canonical frames translated by one pixel (borders repeated).
Translations use the package's augmentation (``encoders.augment.augment_uint8``).
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from rclip_policy.encoders import build_encoder
from rclip_policy.encoders.augment import AugmentParams, augment_uint8

SHIFTS = ("camera=0.003", "light=0.1", "texture=0.15", "camera=0.01")


def offsets(spec: str) -> list[tuple[int, int]]:
    """'1' -> the one offset (0,0); 'g1' / 'g2' / 'g3' -> 3x3 grid of +-1 / 2 / 3 px; 'f2' -> full 5x5 (+-2 px)."""
    if spec == "1":
        return [(0, 0)]
    step, reach = {"g1": (1, 1), "g2": (2, 2), "f2": (1, 2), "g3": (3, 3)}[spec]
    r = range(-reach, reach + 1, step)
    return list(itertools.product(r, r))


def translated(rgb: np.ndarray, mask: np.ndarray, dy: int, dx: int) -> tuple[np.ndarray, np.ndarray]:
    """Frames and masks moved (dy, dx) pixels, borders repeated (DrQ's replicate padding)."""
    if dy == dx == 0:
        return rgb, mask
    n, h, w = rgb.shape[:3]
    one, zero = np.ones(n), np.zeros(n)
    p = AugmentParams(shift=np.tile([dx / w, dy / h], (n, 1)), scale=one, angle=zero, brightness=one, contrast=one,
                      saturation=one, gain=np.ones((n, 3)), sigma=zero)
    return augment_uint8(rgb, mask.astype(np.uint8), p)


def encode(encoder, rgb: np.ndarray, mask: np.ndarray, offs: list[tuple[int, int]], batch: int = 128) -> np.ndarray:
    """Image features averaged over the frames translated by each offset of ``offs``."""
    out = []
    for lo in range(0, len(rgb), batch):
        acc = 0
        for dy, dx in offs:
            r, m = translated(rgb[lo:lo + batch], mask[lo:lo + batch], dy, dx)
            acc = acc + encoder.encode_image(r, m if encoder.uses_mask else None).numpy()
        out.append(acc / len(offs))
    return np.concatenate(out)


def relative(f: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Each step's feature minus its episode's first: a constant per-episode offset (a fixed camera or light
    change, to first order) cancels."""
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    return f - np.repeat(f[starts], lengths, axis=0)


def ratio(fc: np.ndarray, fs: np.ndarray, lengths: np.ndarray, rel: bool = False, scaled: bool = True) -> float:
    """Displacement of ``fs`` from ``fc`` in task steps (``scaled``: per dimension standardised on ``fc``)."""
    mu, sd = fc.mean(0), (fc.std(0) + 1e-6 if scaled else 1.0)
    zc, zs = (fc - mu) / sd, (fs - mu) / sd
    if rel:
        zc, zs = relative(zc, lengths), relative(zs, lengths)
    ends = np.cumsum(lengths)
    keep = np.ones(len(fc) - 1, bool)
    keep[ends[:-1] - 1] = False  # no step across two episodes
    step = np.sqrt(np.mean(np.sum((zc[1:] - zc[:-1])[keep] ** 2, 1)))
    return float(np.sqrt(np.mean(np.sum((zs - zc) ** 2, 1))) / step)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--proxy", type=Path, required=True, help="proxy.py collect's --out")
    p.add_argument("--encoder", action="append", required=True, help="NAME=WEIGHTS, e.g. clip=shipped")
    p.add_argument("--sets", default="1,g1,g2", help="comma-separated shift sets (see offsets())")
    p.add_argument("--json", type=Path)
    a = p.parse_args()
    conds = {k: dict(np.load(a.proxy / f"{k}.npz")) for k in ("canonical", *SHIFTS)}
    lengths = conds["canonical"]["lengths"]
    rows = []
    for spec in a.encoder:
        name, weights = spec.split("=", 1)
        enc = build_encoder(name, weights=weights)
        for s in a.sets.split(","):
            offs = offsets(s)
            fc = encode(enc, conds["canonical"]["rgb"], conds["canonical"]["mask"], offs)
            row = {"encoder": spec, "set": s, "n_offsets": len(offs)}
            for k in SHIFTS:
                fs = encode(enc, conds[k]["rgb"], conds[k]["mask"], offs)
                row[k] = ratio(fc, fs, lengths)
                row[f"{k} relative"] = ratio(fc, fs, lengths, rel=True)
                row[f"{k} unscaled"] = ratio(fc, fs, lengths, scaled=False)
            if offs == [(0, 0)]:
                for label, move in (("translate 1px x", (0, 1)), ("translate 1px y", (1, 0))):
                    fs = encode(enc, *translated(conds["canonical"]["rgb"], conds["canonical"]["mask"], *move), offs)
                    row[label] = ratio(fc, fs, lengths)
            rows.append(row)
            print(json.dumps(row), flush=True)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
