"""Compile the numba kernels ahead of the first run: ``python -m pipeline.splat.warmup`` (the last step of
``make install``).

Every kernel is compiled with ``cache=True``, so its machine code is written next to its module
(``__pycache__``, or ``NUMBA_CACHE_DIR``) on the first call and loaded from there by every later process.
Without this step the first ``make localize`` on a machine compiles them inside ``reconstruct`` and
``memory``. The warm-up calls each kernel once on a tiny scene with the argument types the pipeline
uses (float32 Gaussians; the memory stage's int32 / int64 rows and float32 weights): the rasteriser's
forward, backward and per-pixel weights (:mod:`pipeline.splat.numba_backend`, and the float32 lane kernels
of :mod:`pipeline.splat.numba32_backend`, so that ``backend=numba32`` starts without compiling too) and the
memory stage's sparse kernels (:mod:`pipeline.memory.sparse`) and the occupancy mapper's ray carve
(:mod:`pipeline.world.explore`, explore and navigation). A second run only loads the cache.

``pipeline`` is imported first (as ``python -m`` does), so the kernels are compiled for the pinned
instruction set of :mod:`pipeline.numerics`, the one the pipeline runs with.
"""

from __future__ import annotations

import sys
import time


def kernels() -> dict[str, object]:
    """{``module.name``: numba dispatcher} of every compiled kernel: the rasteriser, the memory stage, the
    occupancy mapper."""
    from numba.core.registry import CPUDispatcher

    from pipeline.memory import sparse
    from pipeline.splat import numba32_backend, numba_backend
    from pipeline.world import explore

    mods = (numba_backend, numba32_backend, sparse, explore)
    return {f"{m.__name__}.{k}": v for m in mods for k, v in vars(m).items() if isinstance(v, CPUDispatcher)}


def run() -> float:
    """Call every kernel once on tiny inputs (module doc); returns the wall seconds."""
    import numpy as np
    import torch

    from pipeline.camera import Intrinsics
    from pipeline.memory import sparse
    from pipeline.splat import Camera, render

    t0 = time.perf_counter()
    intr = Intrinsics.from_hfov(32, 24, 90.0)
    cam = Camera.from_c2w(np.eye(4), intr)
    g = torch.Generator().manual_seed(0)
    n = 16
    means = torch.cat([torch.rand(n, 2, generator=g) - 0.5, 1.5 + torch.rand(n, 1, generator=g)], 1).requires_grad_(True)
    rgb = torch.rand(n, 3, generator=g).requires_grad_(True)
    radius = torch.full((n,), 0.1, requires_grad=True)
    opacity = torch.full((n,), 0.6, requires_grad=True)
    feats = torch.rand(n, 4, generator=g).requires_grad_(True)
    for backend in ("numba32", "numba"):                                       # numba last: its weights feed the sparse kernels
        out = render(means, rgb, radius, opacity, cam, features=feats, backend=backend, return_weights=True)
        (out.color.sum() + out.depth.sum() + out.features.sum()).backward()    # forward, backward, weights

    w = out.weights                                                            # as pipeline.memory.render does
    rows = sparse.compact_rows(w.pixel, w.gaussian, w.weight, 0.0, intr.width * intr.height)
    if rows is None:
        raise RuntimeError("warm-up: the rasteriser's weight rows are not grouped by pixel")
    pixel, gaussian, weight, indptr = rows
    f = torch.rand(n, 3, generator=g).requires_grad_(True)
    sparse.splat_rows(f, pixel, gaussian, weight, indptr).sum().backward()
    labels = torch.arange(n, dtype=torch.int64) % 3 - 1                      # -1 = no label
    sparse.label_pairs(indptr, gaussian, weight, labels, 0.01)

    from pipeline.world import explore                                         # the occupancy mapper's ray carve
    explore._carve(np.zeros((4, 4), bool), 0.0, 0.0, 0.5, 0.0, 0.0, np.ones(2), np.ones(2), np.linspace(0.0, 1.0, 3))
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print("usage: python -m pipeline.splat.warmup   (make warmup; the last step of make install)\n\n"
              + __doc__.split("\n\n", 1)[1].strip())
        return 0
    if argv:
        print(f"error: unknown arguments {' '.join(argv)}; python -m pipeline.splat.warmup takes none", file=sys.stderr)
        return 2
    seconds = run()
    ks = kernels()
    print(f"warmup: {len(ks)} numba kernels compiled or loaded from the cache in {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
