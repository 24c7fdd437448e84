"""``segmenter=sam``: segment-anything's automatic mask generator from a local checkpoint.

Reference settings (config): 32 points per side, predicted IoU >= 0.7,
stability >= 0.85, box NMS 0.7, SAM's own small-region removal at 100 px.
Then the reference pipeline's filtering (:func:`resolve_masks`): masks under
``min_mask_px`` dropped, mask-level NMS (a mask overlapping a better-scored
kept mask with IoU > ``mask_nms_iou`` is dropped), and overlaps resolved into
one label map by painting masks from the largest to the smallest (so parts
and objects on top of large surfaces stay visible); masks left with fewer
than ``min_mask_px`` visible pixels are dropped. Score = SAM's predicted IoU.
"""

from __future__ import annotations

import os

import cv2
import numpy as np
import torch

from pipeline.errors import UserError
from pipeline.perception.config import SamConfig
from pipeline.perception.masks import NONE, relabel

CHECKPOINT_URLS = {
    "vit_h": "https://dl.fbaipublicfiles.com/segment_anything/sam_vit_h_4b8939.pth",
    "vit_l": "https://dl.fbaipublicfiles.com/segment_anything/sam_vit_l_0b3195.pth",
    "vit_b": "https://dl.fbaipublicfiles.com/segment_anything/sam_vit_b_01ec64.pth",
}


def _iou(a: np.ndarray, ba: np.ndarray, b: np.ndarray, bb: np.ndarray, area_a: int, area_b: int) -> float:
    """IoU of boolean masks a, b [H, W] with bboxes (x0, y0, x1, y1 exclusive), computed on the bbox overlap."""
    x0, y0 = max(ba[0], bb[0]), max(ba[1], bb[1])
    x1, y1 = min(ba[2], bb[2]), min(ba[3], bb[3])
    if x1 <= x0 or y1 <= y0:
        return 0.0
    inter = int(np.count_nonzero(a[y0:y1, x0:x1] & b[y0:y1, x0:x1]))
    union = area_a + area_b - inter
    return inter / union if union else 0.0


def resolve_masks(masks: list[np.ndarray], scores: np.ndarray, min_mask_px: int, nms_iou: float,
                  max_masks: int = 255) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping boolean masks [H, W] with scores [N] -> (labels [H, W] int16, scores [M] float32).

    Steps: drop masks under ``min_mask_px``; mask NMS by decreasing score; paint the
    survivors largest first; drop masks with fewer than ``min_mask_px`` visible
    pixels; number by decreasing visible area.
    """
    if not masks:
        raise ValueError("resolve_masks needs at least one mask to know the image size")
    H, W = masks[0].shape
    scores = np.asarray(scores, np.float64)
    areas = np.array([int(m.sum()) for m in masks])
    boxes = []
    for m in masks:
        ys, xs = np.nonzero(m)
        boxes.append(np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]) if len(xs) else np.zeros(4, int))
    cand = [i for i in np.argsort(-scores, kind="stable") if areas[i] >= min_mask_px]
    kept: list[int] = []
    for i in cand:
        if all(_iou(masks[i], boxes[i], masks[j], boxes[j], areas[i], areas[j]) <= nms_iou for j in kept):
            kept.append(int(i))
    lab = np.full((H, W), NONE, np.int64)
    for i in sorted(kept, key=lambda i: (-areas[i], i)):       # largest first, smaller painted on top
        lab[masks[i]] = i
    return relabel(lab, min_area=min_mask_px, max_masks=max_masks, scores={i: float(scores[i]) for i in kept})


def sam_checkpoint_path(model_type: str, checkpoint: str) -> str:
    """The local checkpoint file for ``model_type``; UserError naming the file and its URL when missing."""
    if model_type not in CHECKPOINT_URLS:
        raise UserError(f"perception.sam.model_type={model_type!r}; choose one of {', '.join(CHECKPOINT_URLS)}")
    how = f"download {CHECKPOINT_URLS[model_type]} and set perception.sam.checkpoint=/path/to/{os.path.basename(CHECKPOINT_URLS[model_type])}"
    if not checkpoint:
        raise UserError(f"segmenter=sam needs a local checkpoint (perception.sam.checkpoint is empty); {how}")
    path = os.path.expanduser(checkpoint)
    if not os.path.isfile(path):
        raise UserError(f"SAM checkpoint {path} does not exist (perception.sam.checkpoint); {how}")
    return path


def build_sam_model(model_type: str, checkpoint: str, device: str):
    """segment-anything model from a local checkpoint; UserError naming the file and its URL when missing."""
    from segment_anything import sam_model_registry

    path = sam_checkpoint_path(model_type, checkpoint)
    how = f"download {CHECKPOINT_URLS[model_type]} and set perception.sam.checkpoint=/path/to/{os.path.basename(CHECKPOINT_URLS[model_type])}"
    sam = sam_model_registry[model_type](checkpoint=None)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        sam.load_state_dict(state)
    except Exception as e:
        raise UserError(f"SAM checkpoint {path} could not be loaded as {model_type} ({type(e).__name__}: {e}); "
                        f"check perception.sam.model_type or re-download: {how}") from None
    return sam.to(device).eval()


class SamSegmenter:
    """SAM automatic masks -> one label map. ``model`` may be given directly (tests: random weights)."""

    name = "sam"

    def __init__(self, cfg: SamConfig, device: str = "cpu", max_masks: int = 255, model=None):
        from segment_anything import SamAutomaticMaskGenerator

        self.cfg = cfg
        self.max_masks = int(max_masks)
        self.model = model if model is not None else build_sam_model(cfg.model_type, cfg.checkpoint, device)
        self.generator = SamAutomaticMaskGenerator(
            self.model, points_per_side=cfg.points_per_side, points_per_batch=cfg.points_per_batch,
            pred_iou_thresh=cfg.pred_iou_thresh, stability_score_thresh=cfg.stability_score_thresh,
            box_nms_thresh=cfg.box_nms_thresh, crop_n_layers=cfg.crop_n_layers,
            min_mask_region_area=cfg.min_mask_region_area, output_mode="binary_mask")

    def segment(self, rgb: np.ndarray, depth=None, instance=None) -> np.ndarray:
        return self.segment_with_scores(rgb, depth, instance)[0]

    def segment_with_scores(self, rgb, depth=None, instance=None) -> tuple[np.ndarray, np.ndarray]:
        """-> (labels [H, W] int16, -1 none; scores [M] float32). Depth and instance are not used."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise UserError(f"sam: expected RGB uint8 [H, W, 3], got {rgb.dtype} {rgb.shape}")
        H, W = rgb.shape[:2]
        im = rgb
        if self.cfg.max_side and max(H, W) > self.cfg.max_side:
            s = self.cfg.max_side / max(H, W)
            im = cv2.resize(rgb, (max(1, round(W * s)), max(1, round(H * s))), interpolation=cv2.INTER_AREA)
        with torch.no_grad():
            out = self.generator.generate(im)
        if not out:
            return np.full((H, W), NONE, np.int16), np.zeros(0, np.float32)
        masks = [np.asarray(o["segmentation"], bool) for o in out]
        if im is not rgb:
            masks = [cv2.resize(m.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST).astype(bool) for m in masks]
        scores = np.array([float(o["predicted_iou"]) for o in out])
        return resolve_masks(masks, scores, self.cfg.min_mask_px, self.cfg.mask_nms_iou, self.max_masks)
