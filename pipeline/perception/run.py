"""The perceive loop as a library function: frames -> label maps + mask table, with input checks.

Independent of the runner: :func:`perceive` takes arrays (numpy or zarr
arrays, read one frame at a time) and returns everything the stage writes.

Input handling (counted in :attr:`PerceiveResult.counts`, which the stage puts
in the manifest attrs):

* no frames, missing ``rgb``, wrong dtype or shape, depth / instance buffer of
  another shape, a segmenter or encoder that needs the instance buffer when
  there is none: :class:`UserError` before any work;
* a frame that cannot be read (corrupt chunk) or whose values are impossible
  (an RGB frame of the wrong shape): skipped, ``skipped_corrupt``;
* an empty frame (all-black RGB and no valid depth: nothing rendered): skipped,
  ``skipped_empty``;
* non-finite or negative depth values are treated as invalid (0);
  a frame with no valid depth at all is processed without depth cues,
  ``frames_invalid_depth``;
* a frame where the segmenter finds no mask keeps an all -1 label map and has
  no table rows, ``frames_without_masks``.

If every sampled frame is skipped, that is a UserError.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa
from tqdm import tqdm

from pipeline.errors import UserError
from pipeline.perception import reads_ground_truth
from pipeline.perception.masks import masks_table

log = logging.getLogger("pipeline.perception")


@dataclass
class PerceiveResult:
    frames: np.ndarray                 # [F'] int32 explore frame index of each label map
    labels: np.ndarray                 # [F', H, W] int16, -1 = none
    table: pa.Table                    # masks.parquet rows
    features: list[np.ndarray]         # per processed frame [M_f, D] float32
    counts: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)


def check_inputs(rgb, depth, instance, segmenter_name: str, encoder_name: str) -> tuple[int, int, int]:
    """Validate the frame arrays' metadata (no pixel is read) -> (F, H, W)."""
    if rgb is None:
        raise UserError("explore artifact has no frames.zarr/rgb; re-run the explore stage")
    shape = tuple(rgb.shape)
    if len(shape) != 4 or shape[-1] != 3:
        raise UserError(f"frames.zarr/rgb has shape {shape}, expected [F, H, W, 3]; re-run the explore stage")
    if np.dtype(rgb.dtype) != np.uint8:
        raise UserError(f"frames.zarr/rgb has dtype {rgb.dtype}, expected uint8; re-run the explore stage")
    F, H, W = shape[:3]
    if F == 0:
        raise UserError("explore artifact has 0 frames; nothing to perceive (check the explore config: max_steps)")
    if H == 0 or W == 0:
        raise UserError(f"frames.zarr/rgb has empty images {H}x{W}; re-run the explore stage")
    if depth is not None and tuple(depth.shape) != (F, H, W):
        raise UserError(f"frames.zarr/depth has shape {tuple(depth.shape)}, rgb {shape}; re-run the explore stage")
    if instance is not None and tuple(instance.shape) != (F, H, W):
        raise UserError(f"frames.zarr/instance has shape {tuple(instance.shape)}, rgb {shape}; re-run explore")
    if instance is None and reads_ground_truth(segmenter_name, encoder_name):
        raise UserError(f"perception.segmenter={segmenter_name} / encoder={encoder_name} need the simulator's "
                        "instance buffer, which this scene's frames lack (recorded scene); use "
                        "perception=real (sam + open_clip) or segmenter=classical with encoder=open_clip")
    return F, H, W


def _read(arr, i: int):
    return None if arr is None else np.asarray(arr[i])


def perceive(rgb, depth, instance, segmenter, encoder, frame_stride: int = 1,
             progress: bool = True) -> PerceiveResult:
    """Segment and encode every ``frame_stride``-th frame.

    rgb [F, H, W, 3] uint8, depth [F, H, W] metres (0 = invalid) or None,
    instance [F, H, W] int (-1 = none) or None; any array type indexable by frame.
    """
    F, H, W = check_inputs(rgb, depth, instance, segmenter.name, encoder.name)
    if frame_stride < 1:
        raise UserError(f"perception.frame_stride={frame_stride} must be >= 1")
    counts = {"frames_total": int(F), "frames_sampled": 0, "skipped_corrupt": 0, "skipped_empty": 0,
              "frames_invalid_depth": 0, "frames_without_masks": 0, "masks": 0}
    skipped: list[int] = []
    frames, labels, feats, scores = [], [], [], []
    t_seg = t_enc = 0.0
    idx = list(range(0, F, frame_stride))
    counts["frames_sampled"] = len(idx)
    for i in tqdm(idx, desc="perceive", unit="frame", disable=not progress):
        try:
            im = _read(rgb, i)
            d = _read(depth, i)
            inst = _read(instance, i)
        except Exception as e:                         # corrupt chunk / unreadable file
            log.warning("perceive: frame %d unreadable (%s: %s); skipped", i, type(e).__name__, e)
            counts["skipped_corrupt"] += 1
            skipped.append(i)
            continue
        if im.shape != (H, W, 3) or im.dtype != np.uint8:
            counts["skipped_corrupt"] += 1
            skipped.append(i)
            continue
        if d is not None:
            d = np.asarray(d, np.float32)
            d = np.where(np.isfinite(d) & (d > 0), d, 0.0).astype(np.float32)
            has_depth = bool((d > 0).any())
        else:
            has_depth = False
        if not im.any() and not has_depth:
            counts["skipped_empty"] += 1
            skipped.append(i)
            continue
        if not has_depth:
            counts["frames_invalid_depth"] += 1
        t0 = time.perf_counter()
        lab, sc = segmenter.segment_with_scores(im, d if has_depth else None, inst)
        t1 = time.perf_counter()
        m = int(lab.max()) + 1 if lab.size else 0
        if m <= 0:
            counts["frames_without_masks"] += 1
            f = np.zeros((0, encoder.dim), np.float32)
        else:
            f = encoder.encode_masks(im, lab, instance=inst, depth=d if has_depth else None)
        t_seg += t1 - t0
        t_enc += time.perf_counter() - t1
        frames.append(i); labels.append(lab.astype(np.int16)); feats.append(f); scores.append(sc)
        counts["masks"] += m
    if not frames:
        raise UserError(f"perceive: all {len(idx)} sampled frames were skipped "
                        f"({counts['skipped_corrupt']} unreadable, {counts['skipped_empty']} empty); "
                        "check the explore artifact and re-run explore")
    table = masks_table(frames, labels, scores, feats, encoder.dim)
    counts["frames_processed"] = len(frames)
    counts["skipped_frames"] = skipped[:100]
    return PerceiveResult(frames=np.asarray(frames, np.int32), labels=np.stack(labels), table=table,
                          features=feats, counts=counts,
                          seconds={"segment": round(t_seg, 3), "encode": round(t_enc, 3)})
