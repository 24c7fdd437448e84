"""Stage `vlmaps`: the VLMaps baseline grid from the explore frames and the perceived mask features."""

from __future__ import annotations

import time

import numpy as np
from omegaconf import OmegaConf

from pipeline.baselines.vlmaps import VLMapIndex, build_grid, grid_extent
from pipeline.baselines.config import validate_baseline
from pipeline.baselines.vlmaps.io import grid_to_arrays, iter_frames
from pipeline.camera import Intrinsics
from pipeline.runner import StageContext, StageSpec

SPEC = StageSpec(name="vlmaps", version=1, inputs=("explore", "perceive"), config=("baseline",))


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
    # query latency probe: a few fixed random unit embeddings (the real per-goal latency is in localize)
    rng = np.random.default_rng(0)
    vocab = rng.normal(size=(len(cfg.query.vocabulary), dim)) if cfg.query.mode != "threshold" else None  # probe only
    index = VLMapIndex(grid.feature, grid.weight, grid.height, origin_xz, float(cfg.cell_m), cfg.query, vocab)
    probes = rng.normal(size=(5, dim)).astype(np.float32)
    t1 = time.perf_counter()
    for e in probes:
        index.query(e, 5)
    probe_ms = (time.perf_counter() - t1) / len(probes) * 1e3
    ctx.out.attrs.update({
        "origin_xz": list(origin_xz), "cell_m": float(cfg.cell_m), "shape": [gz, gx], "dim": int(dim),
        "floor_y": floor_y, "n_frames": int(n_frames), "observed_cells": observed,
        "build_seconds": round(build_s, 3), "probe_query_ms": round(probe_ms, 3), "query": OmegaConf.to_container(cfg.query, resolve=True),
    })
    return {"build_seconds": round(build_s, 3), "probe_query_ms": round(probe_ms, 3), "observed_cells": observed, "grid": [gz, gx],
            "obstacle_cells": int(np.count_nonzero(grid.obstacle))}
