"""A three-stage toy graph (a -> b -> c) for testing the runner's caching, kill and lock behaviour.

Run as a script: ``python toy_pipeline.py <artifacts root> [key=value ...]`` prints the runner's
report lines, one per stage, so that tests can count what was computed and what was reused.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from omegaconf import OmegaConf

from pipeline.runner import Stage, StageSpec, run_target


def run_a(ctx):
    n, sleep = int(ctx.cfg.a.n), float(ctx.cfg.a.sleep)
    ctx.out.write_arrays("data", {"x": np.arange(n, dtype=np.float32)})
    (ctx.out.file("progress.txt")).write_text("started")
    # a slow stage that writes several files over time, so that a kill can land in the middle
    for i in range(int(sleep * 10)):
        ctx.out.file(f"part_{i:03d}.bin").write_bytes(b"x" * 1000)
        time.sleep(0.1)
    return {"n": n}


def run_b(ctx):
    x = ctx.inputs["a"].zarr("data")["x"][:]
    s = float(x.sum()) * float(ctx.cfg.b.scale)
    ctx.out.attrs["sum"] = s
    time.sleep(float(ctx.cfg.b.sleep))
    return {"sum": s}


def run_c(ctx):
    s = ctx.inputs["b"].attrs["sum"]
    import pandas as pd

    ctx.out.write_table("result", pd.DataFrame({"value": [s + float(ctx.cfg.c.offset)]}))
    return {"value": s + float(ctx.cfg.c.offset)}


REGISTRY = {
    "a": Stage(StageSpec("a", 1, (), ("a",)), run_a),
    "b": Stage(StageSpec("b", 1, ("a",), ("b",)), run_b),
    "c": Stage(StageSpec("c", 1, ("b",), ("c",)), run_c),
}


def make_cfg(root: str, **over) -> "OmegaConf":
    cfg = OmegaConf.create({
        "stage": "c", "scene": {"name": "toy"},
        "a": {"n": 10, "sleep": 0.0, "device": "cpu"},
        "b": {"scale": 1.0, "sleep": 0.0, "workers": 1},
        "c": {"offset": 0.0},
        "runtime": {"progress": False, "device": "cpu", "workers": 1},
        "paths": {"artifacts": root},
    })
    for k, v in over.items():
        OmegaConf.update(cfg, k, v)
    return cfg


if __name__ == "__main__":
    root, *pairs = sys.argv[1:]
    over = {}
    for p in pairs:
        k, v = p.split("=", 1)
        over[k] = float(v) if v.replace(".", "", 1).isdigit() else v
    cfg = make_cfg(root, **over)
    run_target(cfg, registry=REGISTRY, report=lambda m: print(m, flush=True))
