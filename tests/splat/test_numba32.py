"""float32 lane kernels (backend ``numba32``) against the float64 kernels and the dense reference:
the exponential's error bound, values and gradients within float32 tolerances, closed-form footprints,
the pixel-weight lists (thread-count determinism: tests/splat/test_raster.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.camera import Intrinsics
from pipeline.errors import UserError
from pipeline.splat import Camera, render
from tests.splat.test_raster import _camera, _render_with_grads, _scene


def _close(out, gout, ref, gref, atol=2e-5, grtol=2e-3, gatol=2e-4):
    """Values within ``atol`` (outputs lie in 0..1, depth in metres times alpha); each gradient within
    ``grtol`` relative plus ``gatol`` times its largest entry (float32 accumulation over many pairs)."""
    for name in ("color", "depth", "alpha", "features"):
        a, b = getattr(ref, name), getattr(out, name)
        if a is None:
            assert b is None
            continue
        torch.testing.assert_close(b.double(), a.double(), rtol=1e-5, atol=atol, msg=name)
    for ga, gb in zip(gref, gout):
        scale = float(ga.abs().max()) if ga.numel() else 0.0
        torch.testing.assert_close(gb.double(), ga.double(), rtol=grtol, atol=gatol * scale + 1e-12)
    assert torch.equal(ref.visible, out.visible)


def test_exp_neg_half_error_bound():
    """The polynomial exponential: relative error below 1e-5 on the whole range it is used on, and the
    exact value 1 at 0 (the peak of every Gaussian is its opacity)."""
    from pipeline.splat.numba32_backend import exp_neg_half
    from numba import njit

    @njit
    def ev(x):
        out = np.empty_like(x)
        for i in range(x.shape[0]):
            out[i] = exp_neg_half(x[i])
        return out

    m2 = np.linspace(0.0, 12.0, 200_001).astype(np.float32)
    got = ev(m2).astype(np.float64)
    ref = np.exp(-0.5 * m2.astype(np.float64))
    rel = np.abs(got / ref - 1.0)
    assert rel.max() < 1e-5
    assert ev(np.zeros(1, np.float32))[0] == np.float32(1.0)
    assert ev(np.zeros(1, np.float32)).dtype == np.float32


@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 60), seed=st.integers(0, 10_000), W=st.integers(5, 29), H=st.integers(4, 23),
       C=st.integers(0, 3), bg=st.booleans())
def test_numba32_matches_float64_kernels(n, seed, W, H, C, bg):
    """Random scenes, image sizes that are not multiples of the 8-pixel tile, feature channels."""
    cam = _camera(W, H)
    params = _scene(n, seed, C=C)
    kw = {"bg": torch.tensor([0.2, 0.5, 0.9], dtype=torch.float64)} if bg else {}
    ref, gref = _render_with_grads(params, cam, "numba", **kw)
    out, gout = _render_with_grads(params, cam, "numba32", **kw)
    assert out.color.dtype == torch.float64 and all(g.dtype == torch.float64 for g in gout)
    _close(out, gout, ref, gref)


def test_numba32_dense_overlap_matches_dense_reference():
    """1500 overlapping Gaussians (most pixels stop early), float32 inputs, against the dense reference."""
    cam = _camera(40, 30, dtype=torch.float32)
    params = _scene(1500, 3, dtype=torch.float32, rad=(0.05, 0.2), op=(0.3, 1.0), C=2)
    ref, gref = _render_with_grads(params, cam, "dense")
    assert float(ref.alpha.detach().median()) > 0.999
    out, gout = _render_with_grads(params, cam, "numba32")
    _close(out, gout, ref, gref, atol=1e-4, grtol=1e-3, gatol=1e-3)


def test_numba32_single_gaussian_closed_form():
    """On-axis Gaussian: the peak is the opacity, the falloff exp(-d^2 / (2 sigma^2)) to float32 accuracy."""
    W, H = 41, 31
    intr = Intrinsics.from_hfov(W, H, 60.0)
    cam = Camera.from_c2w(np.eye(4), intr, dtype=torch.float32)
    z, o = 2.0, 0.7
    t = lambda *v: torch.tensor(v, dtype=torch.float32)  # noqa: E731
    out = render(t([0.0, 0.0, z]), t([0.2, 0.4, 1.0]), t(4.0 * z / intr.fx), t(o), cam, backend="numba32")
    alpha = out.alpha
    cu, cv = 20, 15
    assert float(alpha[cv, cu]) == pytest.approx(o, rel=1e-6)
    sigma2 = 16.0 + 0.3
    for d in (1, 4, 7):
        expect = o * math.exp(-0.5 * d * d / sigma2)
        assert float(alpha[cv, cu + d]) == pytest.approx(expect, rel=2e-5)
        assert float(alpha[cv - d, cu]) == pytest.approx(expect, rel=2e-5)
    d_cut = math.sqrt(2 * sigma2 * math.log(255 * o))
    assert float(alpha[cv, cu + math.ceil(d_cut)]) == 0.0
    assert float(alpha[cv, cu + math.floor(d_cut)]) > 0.0
    torch.testing.assert_close(out.depth, alpha * z)


def test_numba32_weights_agree_with_its_forward_and_the_float64_pairs():
    """The pixel-weight lists: they sum to the silhouette of the same render, and (away from the
    thresholds) hold the same (pixel, Gaussian) pairs with the same weights as the float64 kernels."""
    cam = _camera(37, 26, dtype=torch.float32)
    means, rgb, radius, opacity = _scene(600, 9, dtype=torch.float32, rad=(0.03, 0.15))
    out = render(means, rgb, radius, opacity, cam, backend="numba32", return_weights=True)
    ref = render(means, rgb, radius, opacity, cam, backend="numba", return_weights=True)
    w, wr = out.weights, ref.weights
    alpha = torch.zeros(26 * 37, dtype=torch.float64).index_add_(0, w.pixel, w.weight.double())
    torch.testing.assert_close(alpha.view(26, 37), out.alpha.double(), rtol=0, atol=1e-6)
    key = lambda x: (x.pixel * 10_000 + x.gaussian).numpy()  # noqa: E731
    assert np.array_equal(np.sort(key(w)), np.sort(key(wr)))
    o, orr = np.argsort(key(w)), np.argsort(key(wr))
    np.testing.assert_allclose(w.weight.numpy()[o], wr.weight.numpy()[orr], rtol=1e-5, atol=1e-7)


def test_numba32_needs_8_pixel_tiles_and_cpu():
    from pipeline.splat import select_backend
    cam = _camera(10, 8)
    params = _scene(5, 0)
    with pytest.raises(UserError, match="8 x 8 tiles"):
        render(*params, cam, backend="numba32", tile_size=4)
    with pytest.raises(UserError, match="numba32"):
        select_backend("numba32", torch.device("cuda"))
