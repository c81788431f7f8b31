"""Cost of one stage-3 training step of the full-size model (ViT-B/16 Alpha-CLIP towers + the paper's 12-layer
ViT-B/16-sized adapter at 224 px), random weights and data, and the bytes a shard stores per video.

Prints: seconds per image of the frozen image tower's forward, seconds per training video (the whole step: two
frozen image forwards, the adapter's forward + backward over two frames, the text tower's forward + backward to the
token embeddings, AdamW), their ratio (what the GPU estimate in docs/robotic-clip-training.md scales a published
ViT-B/16 throughput by; a ratio measured in one run is robust to a busy CPU), and the JPEG + PNG bytes of one
224 px frame + mask from matplotlib's sample photo. ``--masking`` also times one frame through GroundingDINO-T
(transformers' default config: Swin-T + BERT-base, 800 x 1333 input) and SAM ViT-B (default config, 1024 px) with
random weights, as ratios to the same ViT-B/16 image forward.

    python benchmarks/bench_robotic_scale.py [--batch 2] [--repeats 3] [--device cpu] [--masking]
"""

from __future__ import annotations

import argparse
import io
import statistics
import time

import numpy as np
import torch


def _time(fn, repeats: int) -> float:
    fn()  # warm-up
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def shard_bytes_per_frame(size: int = 224) -> tuple[int, int]:
    """(JPEG q95 bytes of a natural photo at size x size, PNG bytes of a binary mask of an object in it)."""
    from matplotlib import cbook
    from PIL import Image

    with cbook.get_sample_data("grace_hopper.jpg") as f:
        img = Image.open(f).convert("RGB").resize((size, size), Image.BICUBIC)
    jpg, png = io.BytesIO(), io.BytesIO()
    img.save(jpg, format="JPEG", quality=95)
    mask = np.zeros((size, size), np.uint8)
    yy, xx = np.mgrid[:size, :size]
    mask[((yy - size * 0.55) ** 2 + (xx - size * 0.5) ** 2) < (size * 0.3) ** 2] = 255  # a blob (the person)
    Image.fromarray(mask).save(png, format="PNG")
    return len(jpg.getvalue()), len(png.getvalue())


def masking_seconds(repeats: int, frame: np.ndarray) -> tuple[float, float]:
    """(GroundingDINO-T seconds, SAM ViT-B seconds) for one frame, random weights, default configs."""
    from transformers import (GroundingDinoConfig, GroundingDinoForObjectDetection, GroundingDinoImageProcessor,
                              GroundingDinoProcessor, SamConfig, SamImageProcessor, SamModel, SamProcessor)

    from rclip_policy.actiondata.tiny import _tokenizer

    tokenizer, _ = _tokenizer(["red", "block", "cup"])
    gd_proc = GroundingDinoProcessor(image_processor=GroundingDinoImageProcessor(), tokenizer=tokenizer)
    gd = GroundingDinoForObjectDetection(GroundingDinoConfig()).eval()
    gd_in = gd_proc(images=[frame], text=["red block . cup ."], return_tensors="pt")
    sam_proc = SamProcessor(image_processor=SamImageProcessor())
    sam = SamModel(SamConfig()).eval()
    sam_in = sam_proc(images=[frame], input_boxes=[[[10.0, 10.0, 120.0, 120.0]]], return_tensors="pt")

    def run_gd() -> None:
        with torch.no_grad():
            gd(**gd_in)

    def run_sam() -> None:
        with torch.no_grad():
            sam(**sam_in, multimask_output=False)

    return _time(run_gd, repeats), _time(run_sam, repeats)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=2, help="videos per step (>= 2: in-batch negatives)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--masking", action="store_true", help="also time GroundingDINO-T and SAM ViT-B on one frame")
    ap.add_argument("--no-step", action="store_true", help="skip the training step (with --masking)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from rclip_policy.encoders import build_encoder
    from rclip_policy.encoders.configs import PAPER_ADAPTER
    from rclip_policy.pretrain.adapter_losses import robotic_clip_loss
    from rclip_policy.encoders.robotic import robotic_from_alpha

    dev = torch.device(args.device)
    alpha = build_encoder("alpha", weights="random:ViT-B-16", device=dev)
    enc = robotic_from_alpha(alpha, adapter_cfg=PAPER_ADAPTER).to(dev)
    enc.adapter.train().requires_grad_(True)
    opt = torch.optim.AdamW(enc.adapter.parameters(), lr=1e-4)
    rng = np.random.default_rng(0)
    b = args.batch
    rgb = torch.from_numpy(rng.integers(0, 255, (2, b, 224, 224, 3), dtype=np.uint8)).to(dev)
    mask = torch.from_numpy(rng.random((2, b, 224, 224)) > 0.5).to(dev)
    texts = [f"push the object number {i} to the left" for i in range(b)]
    n_adapter = sum(p.numel() for p in enc.adapter.parameters())

    def image_forward() -> None:
        with torch.no_grad():
            enc.encode_image_grad(rgb[0], mask[0])

    def step() -> None:
        v1, v2, p = enc.training_forward(rgb[0], mask[0], rgb[1], mask[1], texts)
        loss = robotic_clip_loss(v1, v2, p).total
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    t_img = _time(image_forward, args.repeats) / b
    jpg, png = shard_bytes_per_frame()
    print(f"device {dev}, torch threads {args.threads}, batch {b} videos, adapter {n_adapter / 1e6:.1f} M params")
    print(f"frozen image tower forward: {t_img:.3f} s per image")
    if not args.no_step:
        t_step = _time(step, args.repeats) / b
        print(f"training step: {t_step:.3f} s per video")
        print(f"ratio (training video / image forward): {t_step / t_img:.2f}")
    print(f"shard bytes per kept frame at 224 px: JPEG q95 {jpg} + mask PNG {png} = {jpg + png}")
    if args.masking:
        frame = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)  # a BridgeData-sized frame
        t_gd, t_sam = masking_seconds(args.repeats, frame)
        print(f"GroundingDINO-T (800 x 1333): {t_gd:.2f} s per frame = {t_gd / t_img:.1f} ViT-B/16 image forwards")
        print(f"SAM ViT-B (1024 px, 1 box): {t_sam:.2f} s per frame = {t_sam / t_img:.1f} ViT-B/16 image forwards")


if __name__ == "__main__":
    main()
