"""Tiny randomly initialised GroundingDINO and SAM of ``transformers``' own classes, for tests and smoke runs.

Same classes, processors and call paths as the real checkpoints (``GroundingDinoForObjectDetection`` with a Swin
backbone and a BERT text tower, ``SamModel``), a few hundred thousand parameters, seeded, no download. Their boxes
and masks are noise: they exercise the pipeline, not its quality. The BERT vocabulary is built from the words
given (plus BERT's special tokens), since no tokenizer file can be downloaded.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Iterable

import torch

from .masking import GroundedSam, MaskerConfig

__all__ = ["tiny_grounded_sam", "save_tiny_models"]

_SPECIAL = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", "."]
GD_SIZE = 128  # GroundingDINO's smallest input here: its 4 feature levels need >= 2x2 at stride 64
SAM_SIZE = 64


def _tokenizer(words: Iterable[str]):
    from transformers import BertTokenizerFast  # noqa: PLC0415

    vocab = _SPECIAL + sorted({w.lower() for w in words} - set(_SPECIAL))
    folder = Path(tempfile.mkdtemp(prefix="rclip-tiny-vocab-"))
    (folder / "vocab.txt").write_text("\n".join(vocab) + "\n")
    return BertTokenizerFast(vocab_file=str(folder / "vocab.txt")), len(vocab)


def _grounding_dino(words: Iterable[str]):
    from transformers import (BertConfig, GroundingDinoConfig, GroundingDinoForObjectDetection,  # noqa: PLC0415
                              GroundingDinoImageProcessor, GroundingDinoProcessor, SwinConfig)

    tokenizer, vocab_size = _tokenizer(words)
    processor = GroundingDinoProcessor(
        image_processor=GroundingDinoImageProcessor(size={"shortest_edge": GD_SIZE, "longest_edge": GD_SIZE}),
        tokenizer=tokenizer)
    cfg = GroundingDinoConfig(
        backbone_config=SwinConfig(window_size=7, embed_dim=8, depths=[1, 1, 1, 1], num_heads=[1, 1, 1, 1],
                                   image_size=GD_SIZE, out_features=["stage2", "stage3", "stage4"],
                                   out_indices=[2, 3, 4]),
        text_config=BertConfig(vocab_size=vocab_size, hidden_size=32, num_hidden_layers=1, num_attention_heads=2,
                               intermediate_size=32, max_position_embeddings=64),
        # d_model 32: GroundingDINO's GroupNorm(32, d_model); 2 decoder layers: its box-head weight tying needs 2.
        d_model=32, encoder_layers=1, decoder_layers=2, encoder_attention_heads=2, decoder_attention_heads=2,
        encoder_ffn_dim=32, decoder_ffn_dim=32, num_queries=4, encoder_n_points=1, decoder_n_points=1,
        max_text_len=32)
    return GroundingDinoForObjectDetection(cfg), processor


def _sam():
    from transformers import (SamConfig, SamImageProcessor, SamMaskDecoderConfig, SamModel,  # noqa: PLC0415
                              SamProcessor, SamPromptEncoderConfig, SamVisionConfig)

    processor = SamProcessor(image_processor=SamImageProcessor(
        size={"longest_edge": SAM_SIZE}, pad_size={"height": SAM_SIZE, "width": SAM_SIZE},
        mask_size={"longest_edge": SAM_SIZE // 4}, mask_pad_size={"height": SAM_SIZE // 4, "width": SAM_SIZE // 4}))
    cfg = SamConfig(
        vision_config=SamVisionConfig(hidden_size=16, num_hidden_layers=1, num_attention_heads=2, image_size=SAM_SIZE,
                                      patch_size=16, output_channels=8, mlp_dim=16, global_attn_indexes=[0],
                                      window_size=0, num_pos_feats=4),
        prompt_encoder_config=SamPromptEncoderConfig(hidden_size=8, image_size=SAM_SIZE, patch_size=16,
                                                     mask_input_channels=4),
        mask_decoder_config=SamMaskDecoderConfig(hidden_size=8, num_hidden_layers=1, num_attention_heads=2,
                                                 mlp_dim=16, iou_head_hidden_dim=8))
    return SamModel(cfg), processor


def tiny_grounded_sam(words: Iterable[str] = (), cfg: MaskerConfig | None = None, seed: int = 0,
                      device: str | torch.device = "cpu") -> GroundedSam:
    """A :class:`GroundedSam` on tiny random models (thresholds 0 by default: random scores are low)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        detector, det_processor = _grounding_dino(words)
        sam, sam_processor = _sam()
    cfg = cfg or MaskerConfig(box_threshold=0.0, text_threshold=0.0, max_boxes=2)
    return GroundedSam(detector, det_processor, sam, sam_processor, cfg, device)


def save_tiny_models(folder: Path, words: Iterable[str] = (), seed: int = 0) -> tuple[Path, Path]:
    """Write the tiny models in ``save_pretrained`` layout -> (grounding_dino folder, sam folder), so the
    real-checkpoint path (:meth:`GroundedSam.from_pretrained`) can be tested without a download."""
    m = tiny_grounded_sam(words, seed=seed)
    gd, sam = Path(folder) / "grounding-dino", Path(folder) / "sam"
    m.detector.save_pretrained(gd)
    m.det_processor.save_pretrained(gd)
    m.sam.save_pretrained(sam)
    m.sam_processor.save_pretrained(sam)
    return gd, sam
