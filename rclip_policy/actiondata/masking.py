"""Object masks for frames from their object phrases: GroundingDINO boxes, SAM masks inside them (the paper's
pipeline), through ``transformers``' ``GroundingDinoForObjectDetection`` / ``SamModel`` and their processors.

:class:`GroundedSam` works on a batch of frames of one video: GroundingDINO gets each frame with the text prompt
``"phrase one . phrase two ."`` (its documented format: lower case, phrases separated by " . "), keeps boxes
scoring at least ``box_threshold`` (text tokens at least ``text_threshold``), the ``max_boxes`` best per frame; SAM
then predicts one mask per box (``multimask_output=False``) and a frame's mask is the union. A frame with no box
gets an empty mask (the preprocessing job decides what to do with it). Real checkpoints load from local folders
(:meth:`GroundedSam.from_pretrained`, e.g. ``IDEA-Research/grounding-dino-base`` and ``facebook/sam-vit-huge``
downloaded beforehand); tests use tiny random models of the same classes (:mod:`.tiny`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

__all__ = ["MaskerConfig", "GroundedSam", "grounding_prompt"]


@dataclass(frozen=True)
class MaskerConfig:
    """GroundingDINO + SAM settings.

    Attributes:
        box_threshold: minimum box score (GroundingDINO's demo default 0.35).
        text_threshold: minimum text-token score for a box's label (demo default 0.25).
        max_boxes: boxes kept per frame (best first), each one SAM prompt.
        batch_frames: frames per model call (GPU memory; 16 fits SAM ViT-H on a 24 GB card in fp16).
    """

    box_threshold: float = 0.35
    text_threshold: float = 0.25
    max_boxes: int = 4
    batch_frames: int = 16


def grounding_prompt(phrases: Sequence[str]) -> str:
    """GroundingDINO's text format: "red block . cup ." (lower case, each phrase ending with " .")."""
    return " ".join(f"{p.strip().lower()} ." for p in phrases if p.strip())


class GroundedSam:
    """Text-prompted masks: GroundingDINO detector + SAM segmenter, on ``device``."""

    def __init__(self, detector: Any, det_processor: Any, sam: Any, sam_processor: Any,
                 cfg: MaskerConfig = MaskerConfig(), device: str | torch.device = "cpu",
                 dtype: torch.dtype = torch.float32) -> None:
        self.detector = detector.to(device).eval()
        self.det_processor = det_processor
        self.sam = sam.to(device=device, dtype=dtype).eval()
        self.sam_processor = sam_processor
        self.cfg, self.device, self.dtype = cfg, torch.device(device), dtype

    @classmethod
    def from_pretrained(cls, grounding_dino: str | Path, sam: str | Path, cfg: MaskerConfig = MaskerConfig(),
                        device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32) -> "GroundedSam":
        """Load both models and processors from local folders (``save_pretrained`` layouts); no network."""
        from transformers import (GroundingDinoForObjectDetection, GroundingDinoProcessor, SamModel,  # noqa: PLC0415
                                  SamProcessor)

        for p in (grounding_dino, sam):
            if not Path(p).is_dir():
                raise FileNotFoundError(f"model folder {p} does not exist (download the checkpoint first; "
                                        "docs/robotic-clip-training.md says which)")
        return cls(GroundingDinoForObjectDetection.from_pretrained(grounding_dino, local_files_only=True),
                   GroundingDinoProcessor.from_pretrained(grounding_dino, local_files_only=True),
                   SamModel.from_pretrained(sam, local_files_only=True),
                   SamProcessor.from_pretrained(sam, local_files_only=True), cfg, device, dtype)

    @torch.inference_mode()
    def boxes(self, frames: np.ndarray, phrases: Sequence[str]) -> list[torch.Tensor]:
        """Per frame, (k, 4) xyxy pixel boxes (k <= max_boxes, best first) for the phrases."""
        prompt = grounding_prompt(phrases)
        images = list(frames)
        inputs = self.det_processor(images=images, text=[prompt] * len(images), return_tensors="pt").to(self.device)
        out = self.detector(**inputs)
        results = self.det_processor.post_process_grounded_object_detection(
            out, inputs["input_ids"], threshold=self.cfg.box_threshold, text_threshold=self.cfg.text_threshold,
            target_sizes=[f.shape[:2] for f in images])
        kept = []
        for r in results:
            order = torch.argsort(r["scores"], descending=True)[: self.cfg.max_boxes]
            kept.append(r["boxes"][order].float().cpu())
        return kept

    @torch.inference_mode()
    def segment(self, frames: np.ndarray, boxes: list[torch.Tensor]) -> np.ndarray:
        """(T, H, W) bool: per frame the union of SAM's masks for its boxes (empty where it has none)."""
        t, h, w = frames.shape[:3]
        masks = np.zeros((t, h, w), dtype=bool)
        todo = [i for i in range(t) if len(boxes[i])]
        if not todo:
            return masks
        k = max(len(boxes[i]) for i in todo)
        # SAM's processor needs as many boxes per image: pad with the frame's best box (same mask again).
        padded = [[b.tolist() for b in boxes[i]] + [boxes[i][0].tolist()] * (k - len(boxes[i])) for i in todo]
        inputs = self.sam_processor(images=[frames[i] for i in todo], input_boxes=padded, return_tensors="pt")
        pixel_values = inputs["pixel_values"].to(self.device, self.dtype)
        out = self.sam(pixel_values=pixel_values, input_boxes=inputs["input_boxes"].to(self.device, self.dtype),
                       multimask_output=False)
        per_image = self.sam_processor.image_processor.post_process_masks(
            out.pred_masks.float().cpu(), inputs["original_sizes"], inputs["reshaped_input_sizes"])
        for j, i in enumerate(todo):
            masks[i] = per_image[j][: len(boxes[i]), 0].any(dim=0).numpy()
        return masks

    def masks(self, frames: np.ndarray, phrases: Sequence[str]) -> np.ndarray:
        """(T, H, W, 3) uint8 frames + object phrases -> (T, H, W) bool masks, ``batch_frames`` at a time."""
        out = []
        for s in range(0, len(frames), self.cfg.batch_frames):
            chunk = frames[s:s + self.cfg.batch_frames]
            out.append(self.segment(chunk, self.boxes(chunk, phrases)))
        return np.concatenate(out) if out else np.zeros(frames.shape[:3], dtype=bool)
