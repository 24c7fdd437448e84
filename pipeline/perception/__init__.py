"""Perception: frames -> instance masks -> one vision-language feature per mask.

Public API (docs/architecture.md, "Perception encoder interface"):

* :func:`build_segmenter` (``perception.segmenter`` = ``sim`` | ``classical`` | ``sam``)
  -> object with ``name``, ``segment(rgb, depth, instance=None) -> labels [H, W] int16``
  (-1 = none, masks numbered 0..M-1 by decreasing area) and ``segment_with_scores``
  (-> labels, scores [M] float32).
* :func:`build_encoder` (``perception.encoder`` = ``tinyvlm`` | ``open_clip`` | ``sim_vlm``)
  -> object with ``name``, ``dim``, ``encode_text(list[str]) -> [N, D]``,
  ``encode_masks(rgb, labels, instance=None, depth=None) -> [M, D]`` and
  ``encode_image(rgb, instance=None, depth=None) -> [D]``; float32, L2-normalised.
* :func:`pixel_features` (labels [H, W], features [M, D]) -> [H, W, D], zeros where -1.

``tinyvlm`` (the offline default) and ``open_clip`` see pixels only; ``sim`` and ``sim_vlm`` read
the simulator's instance buffer (ground-truth-fed ablations). Real backends (``sam``, ``open_clip``)
raise :class:`~pipeline.errors.UserError` at
construction when their weights are not on disk; they never use random weights.
"""

from __future__ import annotations

from pipeline.errors import UserError
from pipeline.perception.config import PerceptionConfig, coerce_config
from pipeline.perception.masks import mask_stats, masks_table, pixel_features, relabel, table_features

SEGMENTERS = ("sim", "classical", "sam")
ENCODERS = ("tinyvlm", "open_clip", "sim_vlm")
#: the ground-truth-fed ablation backends: the only ones that receive the simulator's instance buffer
GT_SEGMENTERS = ("sim",)
GT_ENCODERS = ("sim_vlm",)


def reads_ground_truth(segmenter: str | None = None, encoder: str | None = None) -> bool:
    """True when the named segmenter or encoder is one of the ground-truth-fed ablation backends."""
    return segmenter in GT_SEGMENTERS or encoder in GT_ENCODERS

__all__ = [
    "check_weights",
    "PerceptionConfig", "coerce_config", "build_encoder", "build_segmenter", "pixel_features", "mask_stats",
    "masks_table", "table_features", "relabel", "resolve_device", "SEGMENTERS", "ENCODERS", "reads_ground_truth",
]


def resolve_device(device: str) -> str:
    """``auto`` -> ``cuda`` when available, else ``cpu``; ``cuda`` without a GPU is a UserError."""
    import torch

    d = str(device or "auto")
    if d == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if d.startswith("cuda") and not torch.cuda.is_available():
        raise UserError(f"perception.device={d} but no CUDA device is available; use perception.device=cpu or auto")
    if d != "cpu" and not d.startswith("cuda"):
        raise UserError(f"perception.device={d} is not one of auto | cpu | cuda")
    return d


def check_weights(perception_cfg=None) -> list[str]:
    """Fail fast (UserError naming the file or tag) when a configured real backend has no local weights.

    Cheap: checks files only, loads nothing. The runner calls it before any stage runs. Returns
    the weight files of the configured real backends (their fingerprint enters the perceive key).
    """
    cfg = coerce_config(perception_cfg)
    files = []
    if cfg.segmenter == "sam":
        from pipeline.perception.segment_sam import sam_checkpoint_path

        files.append(sam_checkpoint_path(cfg.sam.model_type, cfg.sam.checkpoint))
    if cfg.encoder == "open_clip":
        from pipeline.perception.clip import locate_weights

        files.append(locate_weights(cfg.open_clip)[0])
    if cfg.encoder == "tinyvlm":  # its sha256 is pinned in the config (and so in the key): no fingerprint needed
        from pipeline.config import resolve_path

        if not resolve_path(cfg.tinyvlm.weights).is_file():
            raise UserError(f"tinyvlm weights {cfg.tinyvlm.weights} not found (perception.tinyvlm.weights); they "
                            "ship in the repository: restore them with git or retrain with `make train-sensor`")
    return files


def build_segmenter(perception_cfg=None, intrinsics=None):
    """The configured segmenter. ``intrinsics`` (pipeline.camera.Intrinsics) helps ``classical`` compute normals."""
    cfg = coerce_config(perception_cfg)
    if cfg.segmenter == "sim":
        from pipeline.perception.segment_sim import SimSegmenter

        return SimSegmenter(cfg.sim, seed=cfg.seed, max_masks=cfg.max_masks_per_frame)
    if cfg.segmenter == "classical":
        from pipeline.perception.segment_classical import ClassicalSegmenter

        return ClassicalSegmenter(cfg.classical, intrinsics=intrinsics, max_masks=cfg.max_masks_per_frame)
    if cfg.segmenter == "sam":
        from pipeline.perception.segment_sam import SamSegmenter

        return SamSegmenter(cfg.sam, device=resolve_device(cfg.device), max_masks=cfg.max_masks_per_frame)
    raise UserError(f"perception.segmenter={cfg.segmenter!r} is unknown; choose one of {', '.join(SEGMENTERS)}")


def build_encoder(perception_cfg=None, instances=None):
    """The configured encoder. ``instances``: explore's instances table (pandas), needed by ``sim_vlm``
    for masks and image goals (text encoding works without it) and never passed to the others.
    Cheap to build again: model weights are shared within the process."""
    cfg = coerce_config(perception_cfg)
    if cfg.encoder == "tinyvlm":
        from pipeline.perception.tinyvlm import TinyVLMEncoder

        return TinyVLMEncoder(cfg.tinyvlm)
    if cfg.encoder == "sim_vlm":
        from pipeline.perception.sim_vlm import SimVLMEncoder

        return SimVLMEncoder(cfg.sim_vlm, instances=instances, seed=cfg.seed)
    if cfg.encoder == "open_clip":
        from pipeline.perception.clip import OpenClipEncoder

        return OpenClipEncoder(cfg.open_clip, device=resolve_device(cfg.device))
    raise UserError(f"perception.encoder={cfg.encoder!r} is unknown; choose one of {', '.join(ENCODERS)}")
