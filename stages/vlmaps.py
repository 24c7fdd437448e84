"""Stage `vlmaps`: the VLMaps baseline grid from the explore frames and the perceived mask features."""

from __future__ import annotations

import time

import numpy as np
from pipeline.baselines.vlmaps import build_grid, grid_extent
from pipeline.baselines.config import validate_baseline
from pipeline.baselines.vlmaps.io import grid_to_arrays, iter_frames
from pipeline.camera import Intrinsics
from pipeline.runner import StageContext, StageSpec

# version 2: the grid artifact holds no query setting (query: localize.vlmaps): its attrs lost
# `query` and the `probe_query_ms` latency probe (localize records the real per-goal lookup_ms); grid unchanged.
SPEC = StageSpec(name="vlmaps", version=2, inputs=("explore", "perceive"), config=("baseline",))


def preflight(cfg) -> None:
    """Before any stage runs: valid VLMaps values."""
    validate_baseline(cfg.baseline)


def run(ctx: StageContext) -> dict:
    cfg = ctx.cfg.baseline
    explore, perceive = ctx.inputs["explore"], ctx.inputs["perceive"]
    intr = Intrinsics.from_dict(explore.attrs["intrinsics"])
    floor_y = float(explore.attrs.get("floor_y", 0.0))
    m = explore.zarr("map")
    origin_xz, shape = grid_extent(m.attrs["origin_xz"], m["navigable"].shape, float(m.attrs["cell_m"]),
                                   float(cfg.cell_m), float(cfg.pad_m))
    t0 = time.perf_counter()
    frames, n_frames, dim = iter_frames(explore, perceive, int(cfg.frame_stride))
    grid = build_grid(frames, intr, cfg, origin_xz, shape, floor_y, dim, n_frames=n_frames, progress=ctx.progress)
    build_s = time.perf_counter() - t0
    gz, gx = grid.shape
    ctx.out.write_arrays("grid", grid_to_arrays(grid), attrs={"origin_xz": list(origin_xz), "cell_m": float(cfg.cell_m)},
                         chunks={"feature": (min(gz, 32), gx, dim), "rgb": (gz, gx, 3)})
    observed = int((grid.weight > 0).sum())
    ctx.out.attrs.update({
        "origin_xz": list(origin_xz), "cell_m": float(cfg.cell_m), "shape": [gz, gx], "dim": int(dim),
        "floor_y": floor_y, "n_frames": int(n_frames), "observed_cells": observed,
        "build_seconds": round(build_s, 3),
    })
    return {"build_seconds": round(build_s, 3), "observed_cells": observed, "grid": [gz, gx],
            "obstacle_cells": int(np.count_nonzero(grid.obstacle))}
