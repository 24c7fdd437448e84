"""Stage `memory`: the LagMemo language memory (instance features, two-level codebook, 2D-3D association).

All the method lives in :mod:`pipeline.memory`; this module reads the upstream artifacts,
calls :func:`pipeline.memory.build.build_memory` and writes ``features.zarr``,
``codebook.parquet``, ``memory.ply`` (and ``decoder.zarr`` for the autoencoder ablation).
"""

from __future__ import annotations

from pipeline.memory.build import build_memory, validate_config, write_memory
from pipeline.memory.data import load_inputs
from pipeline.runner import StageContext, StageSpec

# version 3: view weights from the compiled render and the compiled sparse splat (float64 sums):
# same semantics, other rounding than version 2.
# version 4: no query setting in the artifact: codebook.parquet lost its `centroid` column (entry
# locations are computed at query time from features.zarr under localize.lagmemo) and the attrs their `query`
# (and the autoencoder's query_grid / top_fraction / cluster_cell_m / min_cluster_gaussians); features,
# codebook features, entries and association are unchanged.
SPEC = StageSpec(name="memory", version=4, inputs=("reconstruct", "perceive", "explore"), config=("memory",))


def preflight(cfg) -> None:
    """Before any stage runs: valid memory values (codebook sizes, view settings, ...)."""
    validate_config(cfg.memory)


def run(ctx: StageContext) -> dict:
    cfg = ctx.cfg.memory
    validate_config(cfg)   # also here: tests and scripts call run() without the runner's preflight
    inputs = load_inputs(ctx.inputs["reconstruct"], ctx.inputs["perceive"], ctx.inputs["explore"], cfg.views,
                         cfg.association)
    build = build_memory(inputs, cfg, progress=ctx.progress)
    write_memory(ctx.out, build, inputs.gaussians.means.numpy())
    ctx.out.attrs["keyframes"] = bool(ctx.inputs["reconstruct"].attrs.get("keyframes", True))
    ctx.out.attrs["perception"] = {k: ctx.inputs["perceive"].attrs.get(k) for k in ("encoder", "segmenter", "dim")}
    return build.summary
