"""The numba warm-up of `make install` (pipeline/splat/warmup.py): every compiled kernel of the rasteriser and of
the memory stage is cached (cache=True) and compiled by it, with the argument types the memory stage uses."""

import torch
from numba.core.caching import NullCache

from pipeline.memory.render import WeightCache
from pipeline.splat import warmup


def test_warmup_compiles_every_cached_kernel_with_the_memory_stages_types(two_blobs):
    warmup.run()
    kernels = {n: k for n, k in warmup.kernels().items() if k.targetoptions.get("inline") != "always"}
    assert {"pipeline.memory.sparse._splat_rows", "pipeline.memory.sparse._label_pairs",
            "pipeline.memory.sparse._compact_rows", "pipeline.splat.numba_backend._forward",
            "pipeline.splat.numba_backend._backward", "pipeline.splat.numba_backend._weights",
            "pipeline.splat.numba32_backend._forward32", "pipeline.splat.numba32_backend._backward32",
            "pipeline.splat.numba32_backend._weights32", "pipeline.world.explore._carve"} <= set(kernels)
    not_cached = [n for n, k in kernels.items() if isinstance(k._cache, NullCache)]
    assert not not_cached, f"kernels without cache=True: {not_cached}"
    assert all(k.signatures for k in kernels.values())
    before = {n: set(k.signatures) for n, k in kernels.items()}

    inputs, blob, _ = two_blobs                            # what the memory stage does on CPU
    view = inputs.views[0]
    cache = WeightCache(inputs.gaussians, [view], "numba", min_weight=1e-3)
    f = torch.randn(inputs.gaussians.n, 3, generator=torch.Generator().manual_seed(0)).requires_grad_(True)
    img, _ = cache(view, f)
    img.sum().backward()
    cache.label_pairs(view, torch.from_numpy(blob), 2, 0.1)
    new = {n: set(k.signatures) - before[n] for n, k in kernels.items() if set(k.signatures) - before[n]}
    assert not new, f"the memory stage compiled signatures the warm-up does not: {new}"


def test_warmup_cli(capsys):
    assert warmup.main([]) == 0
    assert "numba kernels" in capsys.readouterr().out
    assert warmup.main(["--bogus"]) == 2
