"""`rclip-bench actiondata`: Robotic-CLIP at the paper's scale, from action videos to a trained adapter.

``synth`` (a small fake dataset in a reader's layout), ``queries`` (the per-dataset query report), ``masks`` (the
resumable, sharded GroundingDINO + SAM job; one process per GPU under ``torchrun``) and ``train`` (distributed
stage 3 from the shards; ``torchrun --nproc-per-node N -m rclip_policy.cli actiondata train ...``). Each is a
thin shell over :mod:`rclip_policy.actiondata` / :mod:`rclip_policy.pretrain.robotic_scale`;
docs/robotic-clip-training.md has the full run.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from rclip_policy.cli.base import _fail, app, console, interrupted

actiondata_app = typer.Typer(help="Robotic-CLIP at the paper's scale: read action videos, mask, shard, train.")
app.add_typer(actiondata_app, name="actiondata")

DatasetOpt = Annotated[str, typer.Option("--dataset", help="layout: ssv2, bridge, roboset, jsonl")]
RootOpt = Annotated[Path, typer.Option("--root", help="the dataset's root folder (jsonl: the manifest file)")]
SplitOpt = Annotated[Optional[str], typer.Option(help="ssv2: label split (train, validation)")]
CameraOpt = Annotated[Optional[str], typer.Option(help="bridge: images<N> folder (0); roboset: rgb_<name> (top)")]
InstrOpt = Annotated[Optional[Path], typer.Option(help="roboset: {path substring: instruction} JSON")]


def _records(dataset: str, root: Path, split: str | None, camera: str | None, instructions: Path | None) -> list:
    from rclip_policy.actiondata.readers import read_dataset  # noqa: PLC0415
    from rclip_policy.common.errors import UnknownNameError  # noqa: PLC0415

    options: dict[str, Any] = {}
    if split:
        options["split"] = split
    if camera is not None:
        options["camera"] = int(camera) if dataset == "bridge" else camera
    if instructions:
        options["instructions"] = instructions
    try:
        return read_dataset(dataset, root, **options)
    except (UnknownNameError, FileNotFoundError, ValueError) as err:
        _fail(str(err))
        raise  # unreachable: _fail exits


@actiondata_app.command("synth")
def synth_cmd(
    layout: Annotated[str, typer.Argument(help="ssv2, bridge, roboset or jsonl")],
    out: Annotated[Path, typer.Argument(help="folder to write")],
    videos: Annotated[int, typer.Option(min=1)] = 8,
    frames: Annotated[int, typer.Option(min=2)] = 6,
    seed: int = 0,
    bad: Annotated[bool, typer.Option(help="add an unreadable video and an instruction without object")] = True,
) -> None:
    """Write a small synthetic dataset in a reader's published layout; prints the root to pass to --root."""
    from rclip_policy.actiondata.synthetic import make_synthetic  # noqa: PLC0415
    from rclip_policy.common.errors import UnknownNameError  # noqa: PLC0415

    try:
        console.print(str(make_synthetic(layout, out, videos, frames, seed, bad)))
    except (UnknownNameError, ValueError) as err:
        _fail(str(err))


@actiondata_app.command("queries")
def queries_cmd(dataset: DatasetOpt, root: RootOpt, split: SplitOpt = None, camera: CameraOpt = None,
                instructions: InstrOpt = None,
                tagger: Annotated[str, typer.Option(help="auto, rules, spacy or nltk")] = "auto",
                json_out: Annotated[Optional[Path], typer.Option("--json", help="also write the report here")] = None,
                ) -> None:
    """How many instructions yield an action word and at least one object (the query report)."""
    from rclip_policy.actiondata.queries import query_report, query_report_markdown  # noqa: PLC0415

    report = query_report(_records(dataset, root, split, camera, instructions), tagger)
    if json_out:
        json_out.write_text(json.dumps(report, indent=2))
    console.print(query_report_markdown(report))


@actiondata_app.command("masks")
def masks_cmd(
    dataset: DatasetOpt, root: RootOpt,
    out: Annotated[Path, typer.Option(help="shard folder (one per dataset)")],
    grounding_dino: Annotated[Optional[Path], typer.Option(help="local GroundingDINO folder (save_pretrained layout)")] = None,
    sam: Annotated[Optional[Path], typer.Option(help="local SAM folder (save_pretrained layout)")] = None,
    tiny_models: Annotated[bool, typer.Option(help="tiny random models instead (smoke runs: masks are noise)")] = False,
    split: SplitOpt = None, camera: CameraOpt = None, instructions: InstrOpt = None,
    frames_per_video: Annotated[int, typer.Option(min=2)] = 8,
    frame_size: Annotated[int, typer.Option(min=8)] = 224,
    videos_per_shard: Annotated[int, typer.Option(min=1)] = 256,
    box_threshold: float = 0.35, text_threshold: float = 0.25,
    max_boxes: Annotated[int, typer.Option(min=1)] = 4,
    batch_frames: Annotated[int, typer.Option(min=1)] = 16,
    tagger: str = "auto",
    device: Annotated[Optional[str], typer.Option(help="default: this process's GPU (LOCAL_RANK) or cpu")] = None,
    fp16: Annotated[bool, typer.Option(help="SAM in fp16 on CUDA")] = False,
    progress: bool = True,
) -> None:
    """Mask the objects of every kept frame and write tar shards (resumable; shard k on process k % WORLD_SIZE)."""
    import os  # noqa: PLC0415

    import torch  # noqa: PLC0415

    from rclip_policy.actiondata.masking import GroundedSam, MaskerConfig  # noqa: PLC0415
    from rclip_policy.actiondata.preprocess import PreprocessConfig, ShardMismatchError, dist_rank, preprocess  # noqa: PLC0415

    if not tiny_models and (grounding_dino is None or sam is None):
        _fail("give --grounding-dino DIR and --sam DIR (local checkpoints), or --tiny-models for a smoke run")
    records = _records(dataset, root, split, camera, instructions)
    rank, world = dist_rank()
    dev = device or (f"cuda:{os.environ.get('LOCAL_RANK', 0)}" if torch.cuda.is_available() else "cpu")
    mcfg = MaskerConfig(box_threshold, text_threshold, max_boxes, batch_frames)
    if tiny_models:
        from rclip_policy.actiondata.queries import record_query  # noqa: PLC0415
        from rclip_policy.actiondata.tiny import tiny_grounded_sam  # noqa: PLC0415

        words = {w for r in records for p in record_query(r, tagger).objects for w in p.split()}
        masker, models = tiny_grounded_sam(words, mcfg, device=dev), "tiny-random"
    else:
        try:
            dtype = torch.float16 if fp16 and dev.startswith("cuda") else torch.float32
            masker = GroundedSam.from_pretrained(grounding_dino, sam, mcfg, dev, dtype)
        except (FileNotFoundError, OSError) as err:
            _fail(str(err))
        models = f"{Path(grounding_dino).name}+{Path(sam).name}"
    cfg = PreprocessConfig(frames_per_video, frame_size, videos_per_shard, tagger=tagger, masker=mcfg, models=models)
    try:
        summary = preprocess(records, masker, cfg, out, rank=rank, world=world, progress=progress)
    except ShardMismatchError as err:
        _fail(str(err), 1)
    except KeyboardInterrupt:
        interrupted("finished shards are kept; rerun the same command to continue")
    console.print_json(json.dumps({k: v for k, v in summary.items() if k not in ("shards", "tag")}))


@actiondata_app.command("train")
def train_cmd(
    shards: Annotated[list[Path], typer.Option(help="shard folder(s) from `actiondata masks` (repeatable)")],
    out: Annotated[Path, typer.Option(help="checkpoint path: OUT.safetensors (+ .json, .train.pt, .log.jsonl)")],
    alpha: Annotated[str, typer.Option(help="Alpha-CLIP weight spec to start from, e.g. "
                                       "openclip:ViT-B-16/openai+file:clip_b16_grit1m_fultune_8xe.pth")] = "shipped:alpha-mini",
    adapter: Annotated[str, typer.Option(help="paper (12-layer ViT-B/16-sized, 224 px) or default (backbone's)")] = "default",
    substitution: str = "replace",
    steps: Annotated[int, typer.Option(min=1)] = 1000,
    micro_batch: Annotated[int, typer.Option(min=2, help="videos per GPU per forward")] = 64,
    accum: Annotated[int, typer.Option(min=1, help="gradient-accumulation micro-batches per step")] = 1,
    lr: float = 1e-4, warmup: int = 100, weight_decay: float = 0.01,
    triplet: Annotated[bool, typer.Option(help="--no-triplet: the ablation")] = True,
    bf16: Annotated[bool, typer.Option(help="bf16 autocast on CUDA")] = True,
    workers: Annotated[int, typer.Option(min=0, help="DataLoader workers per process")] = 4,
    seed: int = 0, ckpt_every: int = 500, log_every: int = 10,
    device: Annotated[Optional[str], typer.Option(help="cpu to force the CPU; default: the process's GPU")] = None,
    restart: bool = False, progress: bool = True,
) -> None:
    """Train the Robotic-CLIP adapter from shards (DDP under torchrun; one process otherwise); resumable."""
    from rclip_policy.encoders import CheckpointError, MissingWeightsError, UnknownNameError  # noqa: PLC0415
    from rclip_policy.pretrain.loop import TrainingStateError  # noqa: PLC0415
    from rclip_policy.pretrain.robotic_scale import ScaleTrainConfig, train_from_shards  # noqa: PLC0415

    cfg = ScaleTrainConfig(alpha=alpha, adapter=adapter, substitution=substitution, steps=steps,
                           micro_batch=micro_batch, accum=accum, lr=lr, warmup=warmup, weight_decay=weight_decay,
                           use_triplet=triplet, bf16=bf16, workers=workers, seed=seed, ckpt_every=ckpt_every,
                           log_every=log_every)
    try:
        cfg.validate()
        result = train_from_shards(shards, out, cfg, device=device, progress=progress, restart=restart)
    except (ValueError, FileNotFoundError, UnknownNameError, MissingWeightsError, CheckpointError) as err:
        _fail(str(err), 1 if isinstance(err, TrainingStateError) else 2)
    except KeyboardInterrupt:
        interrupted("the last checkpoint is kept; rerun the same command to resume")
    last = result["history"][-1] if result["history"] else {}
    console.print_json(json.dumps({"checkpoint": result["checkpoint"], "steps": result["steps"], "last": last,
                                   "world": result["world"], "replica_digests": result["replica_digests"]}))
    console.print(f"use it: --encoder robotic --weights file:{result['checkpoint']}")
