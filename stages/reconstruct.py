"""Stage `reconstruct`: SplaTAM-style Gaussian map of the exploration, with known poses.

Reads the explore artifact (``frames.zarr``, ``trajectory.parquet``, attrs ``intrinsics``);
runs :func:`pipeline.splat.mapping.reconstruct`; writes ``gaussians.zarr``,
``frames_metrics.parquet`` (kind ``mapping`` and ``eval`` rows), ``gaussians.ply`` (INRIA 3DGS
layout), ``compare_<frame>.png`` (observed | rendered colour over observed | rendered depth) and
attrs (keyframes, mean_psnr, mean_depth_l1 over every frame, n_gaussians, ...).
See docs/reconstruction.md.
"""

from __future__ import annotations

import logging

import numpy as np

from pipeline.camera import Intrinsics
from pipeline.errors import UserError
from pipeline.runner import StageContext, StageSpec
from pipeline.splat.config import ReconConfig
from pipeline.splat.mapping import prepare_frames, reconstruct, validate_config
from pipeline.splat.ply import write_ply

# version 2: the compiled numba render (float64 projection, its own depth sort) gives the same
# semantics with other rounding, so maps differ from version 1 in the last bits; cached v1 maps are not reused.
SPEC = StageSpec(name="reconstruct", version=2, inputs=("explore",), config=("recon",))

log = logging.getLogger("pipeline.reconstruct")


def recon_config(node) -> ReconConfig:
    """ReconConfig from the (read-only) ``recon`` config node."""
    from omegaconf import OmegaConf

    d = OmegaConf.to_container(node, resolve=True) if not isinstance(node, dict) else dict(node)
    return ReconConfig(**d)


def read_poses(explore) -> tuple[np.ndarray, np.ndarray]:
    """(frame ids [F] int, c2w [F, 4, 4] float64) from the explore trajectory, ordered by frame."""
    tbl = explore.arrow("trajectory")
    if "c2w" not in tbl.column_names or "frame" not in tbl.column_names:
        raise UserError(f"explore artifact {explore.path}: trajectory.parquet lacks 'frame'/'c2w' columns; re-run explore")
    frame = np.asarray(tbl.column("frame").to_numpy(), dtype=np.int64)
    c2w = np.asarray(tbl.column("c2w").combine_chunks().flatten().to_numpy(), dtype=np.float64).reshape(-1, 4, 4)
    order = np.argsort(frame, kind="stable")
    return frame[order], c2w[order]


def preflight(cfg) -> None:
    """Before any stage runs: valid recon values."""
    validate_config(recon_config(cfg.recon))


def run(ctx: StageContext) -> dict:
    cfg = recon_config(ctx.cfg.recon)
    if cfg.device == "auto" and "runtime" in ctx.cfg and str(ctx.cfg.runtime.get("device", "auto")) != "auto":
        from dataclasses import replace

        cfg = replace(cfg, device=str(ctx.cfg.runtime.device))
    explore = ctx.inputs["explore"]
    frames_z = explore.zarr("frames")
    intr = Intrinsics.from_dict(explore.attrs["intrinsics"])
    frame_ids, c2w = read_poses(explore)
    rgb, depth = frames_z["rgb"], frames_z["depth"]
    if len(frame_ids) != rgb.shape[0]:
        raise UserError(
            f"explore artifact {explore.path}: {rgb.shape[0]} frames but {len(frame_ids)} trajectory rows; re-run explore"
        )
    frames = prepare_frames(rgb, depth, c2w, intr, cfg, frame_ids=frame_ids, progress=ctx.progress)
    log.info("reconstruct: %d frames at %dx%d, mapping every %d-th", len(frames), frames.intr.width,
             frames.intr.height, cfg.frame_stride)
    res = reconstruct(frames, cfg, progress=ctx.progress)
    if res.summary["skipped_no_depth"]:
        log.warning("reconstruct: skipped %d frames without valid depth: %s", res.summary["skipped_no_depth"],
                    res.summary["skipped_frames"][:20])

    arrays = res.gaussians.to_numpy()
    ctx.out.write_arrays("gaussians", arrays)
    ctx.out.write_table("frames_metrics", res.metrics)
    write_ply(ctx.out.file("gaussians.ply"), **arrays)
    import cv2

    for fid, img in res.comparisons.items():
        cv2.imwrite(str(ctx.out.file(f"compare_{fid:05d}.png")), np.ascontiguousarray(img[..., ::-1]))
    s = res.summary
    ctx.out.attrs.update({**s, "skipped_frames": [int(f) for f in s["skipped_frames"]], "intrinsics": frames.intr.to_dict(),
                          "comparisons": [f"compare_{fid:05d}.png" for fid in res.comparisons]})
    return {k: s[k] for k in ("keyframes", "mean_psnr", "mean_depth_l1", "n_gaussians", "n_mapped", "skipped_no_depth")}
