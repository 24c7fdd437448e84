"""Rasteriser tests: tiled torch and compiled numba backends vs the dense reference, closed-form footprints,
gradcheck, edge cases (empty scenes, Gaussians on tile borders, dense overlaps)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.camera import Intrinsics, look_at
from pipeline.errors import UserError
from pipeline.splat import Camera, render, splat_labels

BACKENDS = ("dense", "torch", "numba")


def _camera(W=24, H=18, hfov=80.0, c2w=None, near=0.01, dtype=torch.float64):
    return Camera.from_c2w(np.eye(4) if c2w is None else c2w, Intrinsics.from_hfov(W, H, hfov), near=near, dtype=dtype)


def _scene(n, seed, dtype=torch.float64, depth=(1.5, 4.0), rad=(0.02, 0.25), op=(0.05, 0.95), C=0):
    g = np.random.default_rng(seed)
    z = g.uniform(*depth, n)
    x = g.uniform(-0.9, 0.9, n) * z
    y = g.uniform(-0.7, 0.7, n) * z
    cols = [np.stack([x, y, z], 1), g.uniform(0, 1, (n, 3)), g.uniform(*rad, n), g.uniform(*op, n)]
    if C:
        cols.append(g.normal(size=(n, C)))
    return [torch.tensor(c, dtype=dtype) for c in cols]


def _loss(out, seed=1):
    """A random linear functional of every output, so every gradient path is exercised."""
    g = torch.Generator().manual_seed(seed)
    total = 0
    for t in (out.color, out.depth, out.alpha) + ((out.features,) if out.features is not None else ()):
        total = total + (t * torch.rand(t.shape, generator=g, dtype=t.dtype)).sum()
    return total


def _render_with_grads(params, cam, backend, **kw):
    ps = [p.clone().requires_grad_(True) for p in params]
    feats = ps[4] if len(ps) > 4 else None
    out = render(ps[0], ps[1], ps[2], ps[3], cam, features=feats, backend=backend, **kw)
    _loss(out).backward()
    return out, [p.grad for p in ps]


def _assert_same(ref, gref, out, gout, rtol=1e-9, atol=1e-10, grtol=1e-7, gatol=1e-8):
    for name in ("color", "depth", "alpha", "features"):
        a, b = getattr(ref, name), getattr(out, name)
        if a is None:
            assert b is None
            continue
        torch.testing.assert_close(b, a, rtol=rtol, atol=atol, msg=name)
    for ga, gb in zip(gref, gout):
        torch.testing.assert_close(gb, ga, rtol=grtol, atol=gatol)
    assert torch.equal(ref.visible, out.visible)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 60), seed=st.integers(0, 10_000), W=st.integers(5, 29), H=st.integers(4, 23),
       tile=st.sampled_from([2, 3, 4, 8, 16]), C=st.integers(0, 3), bg=st.booleans())
def test_numba_matches_dense_values_and_gradients(n, seed, W, H, tile, C, bg):
    cam = _camera(W, H)
    params = _scene(n, seed, C=C)
    kw = {"bg": torch.tensor([0.2, 0.5, 0.9], dtype=torch.float64)} if bg else {}
    ref, gref = _render_with_grads(params, cam, "dense", **kw)
    out, gout = _render_with_grads(params, cam, "numba", tile_size=tile, **kw)
    _assert_same(ref, gref, out, gout)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 60), seed=st.integers(0, 10_000), W=st.integers(5, 29), H=st.integers(4, 23),
       tile=st.sampled_from([2, 3, 4, 8, 16]), block=st.sampled_from([1, 4, 16, 32]), C=st.integers(0, 3),
       bg=st.booleans())
def test_tiles_match_dense_values_and_gradients(n, seed, W, H, tile, block, C, bg):
    cam = _camera(W, H)
    params = _scene(n, seed, C=C)
    kw = {"bg": torch.tensor([0.2, 0.5, 0.9], dtype=torch.float64)} if bg else {}
    ref, gref = _render_with_grads(params, cam, "dense", **kw)
    out, gout = _render_with_grads(params, cam, "torch", tile_size=tile, block=block, **kw)
    _assert_same(ref, gref, out, gout)


def test_tiles_match_dense_float32_crowded_scene():
    """Many overlapping Gaussians: early termination and multi-block tiles are exercised (float32)."""
    cam = _camera(40, 30, dtype=torch.float32)
    params = _scene(1500, 3, dtype=torch.float32, rad=(0.05, 0.2), op=(0.3, 1.0))
    ref, gref = _render_with_grads(params, cam, "dense")
    out, gout = _render_with_grads(params, cam, "torch", block=4)
    assert float(ref.alpha.detach().median()) > 0.999                        # crowded: most pixels terminate
    torch.testing.assert_close(out.color, ref.color, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(out.depth, ref.depth, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(out.alpha, ref.alpha, rtol=1e-4, atol=1e-5)
    for ga, gb in zip(gref, gout):
        torch.testing.assert_close(gb, ga, rtol=1e-3, atol=1e-3 * float(ga.abs().max()))


def test_numba_matches_dense_dense_overlap():
    """Dense overlap in float64: 1500 Gaussians, most pixels terminate early; values and gradients 1e-5."""
    cam = _camera(40, 30)
    params = _scene(1500, 3, rad=(0.05, 0.2), op=(0.3, 1.0), C=2)
    ref, gref = _render_with_grads(params, cam, "dense")
    assert float(ref.alpha.detach().median()) > 0.999
    for tile in (4, 16):
        out, gout = _render_with_grads(params, cam, "numba", tile_size=tile)
        _assert_same(ref, gref, out, gout, rtol=1e-5, atol=1e-5, grtol=1e-5, gatol=1e-5)


def test_all_cpu_backends_agree_float32():
    """float32 inputs, a random 160x120-like scene: numba and torch equal the dense reference within 1e-5."""
    cam = _camera(64, 48, dtype=torch.float32)
    params = _scene(3000, 11, dtype=torch.float32, rad=(0.01, 0.06))
    ref, gref = _render_with_grads(params, cam, "dense")
    for backend in ("torch", "numba"):
        out, gout = _render_with_grads(params, cam, backend)
        for name in ("color", "depth", "alpha"):
            torch.testing.assert_close(getattr(out, name), getattr(ref, name), rtol=1e-5, atol=1e-5, msg=backend + name)
        for ga, gb in zip(gref, gout):
            torch.testing.assert_close(gb, ga, rtol=1e-4, atol=1e-5 * float(ga.abs().max()), msg=backend)


def test_numba_many_packing_chunks_match_dense():
    """More visible Gaussians than several packing chunks (the parallel pack, tile-list fill and
    gradient reduction split the depth order into chunks): values, gradients and weights equal dense."""
    from pipeline.splat.numba_backend import PACK_CHUNK

    cam = _camera(36, 27)
    params = _scene(int(2.6 * PACK_CHUNK), 7, rad=(0.01, 0.05), C=2)
    ref, gref = _render_with_grads(params, cam, "dense")
    assert int(ref.visible.sum()) > 2 * PACK_CHUNK
    for tile in (4, 8):
        out, gout = _render_with_grads(params, cam, "numba", tile_size=tile)
        _assert_same(ref, gref, out, gout, rtol=1e-9, atol=1e-10, grtol=1e-7, gatol=1e-9)
    with torch.no_grad():
        wd = render(*params[:4], cam, backend="dense", return_weights=True).weights
        wn = render(*params[:4], cam, backend="numba", return_weights=True).weights
    key = lambda w: (w.pixel * len(params[0]) + w.gaussian).argsort()  # noqa: E731
    kd, kn = key(wd), key(wn)
    assert torch.equal(wd.pixel[kd], wn.pixel[kn]) and torch.equal(wd.gaussian[kd], wn.gaussian[kn])
    torch.testing.assert_close(wn.weight[kn], wd.weight[kd], rtol=1e-9, atol=1e-12)


def test_numba_tile_lists_are_complete_and_front_to_back():
    """The counting-sort tile lists equal a direct construction: per tile, every packed Gaussian whose
    tile box covers it, in compositing order; entry_of maps each Gaussian's slots (tiles in raster order)."""
    from pipeline.splat import numba_backend as nb

    cam = _camera(50, 38, dtype=torch.float32)
    m, rgb, r, o = _scene(3 * nb.PACK_CHUNK + 123, 5, dtype=torch.float32, rad=(0.01, 0.3))
    sc = nb._Scene(*(x.numpy() for x in (m, r, o, rgb)), np.empty((len(m), 0), np.float32), cam, 8)
    n = len(sc.order)
    assert n > 3 * nb.PACK_CHUNK
    expect = [[] for _ in range(sc.TW * sc.TH)]
    slots = []
    for g in range(n):
        x0, x1, y0, y1 = sc.TB[g]
        for ty in range(y0, y1 + 1):
            for tx in range(x0, x1 + 1):
                slots.append((ty * sc.TW + tx, len(expect[ty * sc.TW + tx])))
                expect[ty * sc.TW + tx].append(g)
    got = [list(sc.lists[sc.offsets[k]:sc.offsets[k + 1]]) for k in range(sc.TW * sc.TH)]
    assert got == expect
    assert list(sc.entry_of) == [int(sc.offsets[k]) + i for k, i in slots]
    assert list(sc.goff[1:] - sc.goff[:-1]) == [max(0, (b[1] - b[0] + 1) * (b[3] - b[2] + 1)) if b[1] >= b[0] else 0
                                                  for b in sc.TB]


@pytest.mark.parametrize("backend", ["torch", "numba"])
@pytest.mark.parametrize("tile", [4, 8])
def test_single_gaussian_on_tile_borders(backend, tile):
    """One Gaussian centred on a tile corner / edge / pixel just inside a tile: same as dense, values and gradients."""
    W, H = 3 * tile + 1, 2 * tile + 3
    intr = Intrinsics.from_hfov(W, H, 70.0)
    cam = Camera.from_c2w(np.eye(4), intr, dtype=torch.float64)
    z = 2.0
    for u, v in [(tile - 0.5, tile - 0.5), (tile - 0.5, 3.0), (2 * tile, tile - 1.0), (0.0, 0.0), (W - 1.0, H - 1.0)]:
        xyz = [(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z]
        t = lambda *x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
        params = [t(xyz), t([0.3, 0.6, 0.9]), t(1.5 * z / intr.fx), t(0.8)]
        ref, gref = _render_with_grads(params, cam, "dense")
        out, gout = _render_with_grads(params, cam, backend, tile_size=tile)
        _assert_same(ref, gref, out, gout)
        assert float(out.alpha.detach().max()) > 0.5


@pytest.mark.parametrize("backend", ["numba", "numba32"])
def test_numba_deterministic_across_thread_counts(backend):
    """Gradients go to per-entry slots summed in list order (per-lane sums in a fixed order for the
    float32 kernels): bit-identical for 1 and 2 threads, feature channels included."""
    cam = _camera(40, 30, dtype=torch.float32)
    params = _scene(800, 4, dtype=torch.float32, rad=(0.05, 0.2), C=3)
    n = torch.get_num_threads()
    results = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            results.append(_render_with_grads(params, cam, backend))
    finally:
        torch.set_num_threads(n)
    (o1, g1), (o2, g2) = results
    assert torch.equal(o1.color, o2.color) and torch.equal(o1.alpha, o2.alpha) and torch.equal(o1.features, o2.features)
    assert all(torch.equal(a, b) for a, b in zip(g1, g2))


def test_numba_rejects_cuda_tensors_cleanly():
    from pipeline.splat import select_backend
    with pytest.raises(UserError, match="numba"):
        select_backend("numba", torch.device("cuda"))


@pytest.mark.parametrize("backend", BACKENDS)
def test_single_gaussian_closed_form(backend):
    """On-axis Gaussian: peak o at the principal point, sigma^2 = (f r / z)^2 + 0.3 px^2, depth = alpha z."""
    W, H = 41, 31                                                            # odd: principal point on a pixel
    intr = Intrinsics.from_hfov(W, H, 60.0)
    cam = Camera.from_c2w(np.eye(4), intr, dtype=torch.float64)
    z, o = 2.0, 0.7
    r = 4.0 * z / intr.fx                                                    # 4 px standard deviation
    t = lambda *v: torch.tensor(v, dtype=torch.float64)  # noqa: E731
    out = render(t([0.0, 0.0, z]), t([0.2, 0.4, 1.0]), t(r), t(o), cam, backend=backend)
    alpha = out.alpha
    cu, cv = int(intr.cx), int(intr.cy)
    assert (cu, cv) == (20, 15)
    assert divmod(int(torch.argmax(alpha)), W) == (cv, cu)
    assert float(alpha[cv, cu]) == pytest.approx(o, rel=1e-12)
    sigma2 = 16.0 + 0.3
    for d in (1, 4, 7):
        expect = o * math.exp(-0.5 * d * d / sigma2)
        assert float(alpha[cv, cu + d]) == pytest.approx(expect, rel=1e-9)
        assert float(alpha[cv - d, cu]) == pytest.approx(expect, rel=1e-9)
    # 1-sigma falloff radius f r / z (plus the dilation): exp(-1/2) of the peak
    assert float(alpha[cv, cu + 4]) / o == pytest.approx(math.exp(-0.5 * 16.0 / sigma2), rel=1e-9)
    torch.testing.assert_close(out.color, alpha[..., None] * t([0.2, 0.4, 1.0]))
    torch.testing.assert_close(out.depth, alpha * z)
    # beyond the footprint (alpha < 1/255) nothing is drawn
    d_cut = math.sqrt(2 * sigma2 * math.log(255 * o))
    assert float(alpha[cv, cu + math.ceil(d_cut)]) == 0.0
    assert float(alpha[cv, cu + math.floor(d_cut)]) > 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_off_axis_centre_pixel(backend):
    """A Gaussian whose centre projects onto pixel (u0, v0) peaks there; look_at puts the target at the principal point."""
    intr = Intrinsics.from_hfov(33, 25, 70.0)
    c2w = look_at(np.array([1.0, 1.5, 2.0]), np.array([0.5, 1.0, -1.0]))
    cam = Camera.from_c2w(c2w, intr, dtype=torch.float64)
    u0, v0, z = 23.0, 7.0, 3.0
    p_cam = np.array([(u0 - intr.cx) / intr.fx * z, (v0 - intr.cy) / intr.fy * z, z])
    p_world = c2w[:3, :3] @ p_cam + c2w[:3, 3]
    targets = np.stack([p_world, [0.5, 1.0, -1.0]])
    means = torch.tensor(targets, dtype=torch.float64)
    out = render(means[:1], torch.ones(1, 3, dtype=torch.float64), torch.tensor([0.01], dtype=torch.float64),
                 torch.tensor([0.5], dtype=torch.float64), cam, backend=backend)
    assert divmod(int(torch.argmax(out.alpha)), intr.width) == (v0, u0)
    assert float(out.alpha.max()) == pytest.approx(0.5, rel=1e-12)
    out = render(means[1:], torch.ones(1, 3, dtype=torch.float64), torch.tensor([0.01], dtype=torch.float64),
                 torch.tensor([0.5], dtype=torch.float64), cam, backend=backend)
    assert divmod(int(torch.argmax(out.alpha)), intr.width) == (12, 16)     # (cy, cx)


@pytest.mark.parametrize("backend", BACKENDS)
def test_gradcheck_tiny_double(backend):
    cam = _camera(9, 7, hfov=70.0)
    means = torch.tensor([[0.05, 0.02, 1.0], [-0.1, 0.05, 1.3], [0.12, -0.08, 1.6]], dtype=torch.float64)
    rgb = torch.tensor([[0.9, 0.1, 0.2], [0.2, 0.8, 0.3], [0.1, 0.3, 0.7]], dtype=torch.float64)
    radius = torch.tensor([0.08, 0.12, 0.1], dtype=torch.float64)
    opacity = torch.tensor([0.6, 0.5, 0.8], dtype=torch.float64)           # o G < 0.99: the clamp is inactive
    feats = torch.tensor([[1.0, -2.0], [0.5, 0.3], [-1.0, 2.0]], dtype=torch.float64)

    def f(m, c, r, o, ft):
        out = render(m, c, r, o, cam, features=ft, backend=backend)
        return out.color, out.depth, out.alpha, out.features

    args = [t.clone().requires_grad_(True) for t in (means, rgb, radius, opacity, feats)]
    assert torch.autograd.gradcheck(f, args, eps=1e-6, atol=1e-6, rtol=1e-5, fast_mode=True)
    if backend == "dense":
        # full Jacobian of the silhouette w.r.t. the geometric parameters (the tiled backend's analytic
        # backward is compared with autograd of the dense reference in test_tiles_match_dense_*)
        g = lambda m, r, o: f(m, args[1].detach(), r, o, args[4].detach())[2]  # noqa: E731
        assert torch.autograd.gradcheck(g, [args[0], args[2], args[3]], eps=1e-6, atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
def test_near_plane_culling(backend):
    cam = _camera(16, 12, near=0.5)
    means = torch.tensor([[0.0, 0.0, 0.4], [0.0, 0.0, -2.0], [0.0, 0.0, 0.6]], dtype=torch.float64, requires_grad=True)
    rgb = torch.eye(3, dtype=torch.float64)
    radius = torch.full((3,), 0.05, dtype=torch.float64)
    opacity = torch.full((3,), 0.5, dtype=torch.float64, requires_grad=True)
    with torch.no_grad():
        out = render(means[:2], rgb[:2], radius[:2], opacity[:2], cam, backend=backend)
    assert float(out.alpha.abs().max()) == 0.0 and float(out.color.abs().max()) == 0.0
    assert not bool(out.visible.any())
    out = render(means, rgb, radius, opacity, cam, backend=backend)
    assert out.visible.tolist() == [False, False, True]
    assert float(out.color[..., 2].detach().max()) > 0.0 and float(out.color[..., :2].detach().abs().max()) == 0.0
    out.color.sum().backward()
    assert float(means.grad[:2].abs().max()) == 0.0 and float(opacity.grad[:2].abs().max()) == 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_alpha_clamp_and_termination(backend):
    cam = _camera(12, 10)
    t = lambda v: torch.tensor(v, dtype=torch.float64)  # noqa: E731
    big = t([5.0])                                                            # covers the image nearly uniformly
    out = render(t([[0.0, 0.0, 2.0]]), t([[1.0, 1.0, 1.0]]), big, t([1.0]), cam, backend=backend)
    assert float(out.alpha.max()) == pytest.approx(0.99, rel=1e-12)
    # a stack of opacity-0.8 layers: compositing stops before T would reach 1e-4 (0.2^5 > 1e-4 >= 0.2^6)
    n = 8
    means = t([[0.0, 0.0, 2.0 + 0.1 * i] for i in range(n)])
    rgb = torch.rand(n, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    out = render(means, rgb, big.repeat(n), t([0.8] * n), cam, backend=backend)
    cv, cu = 5, 6
    a = float(out.alpha[cv, cu])
    assert a == pytest.approx(1 - 0.2 ** 5, abs=1e-4)                         # 5 layers, not 6 or more
    w = [0.8 * 0.2 ** i for i in range(5)]
    expect = sum(wi * rgb[i] for i, wi in enumerate(w))
    torch.testing.assert_close(out.color[cv, cu], expect, rtol=2e-3, atol=2e-3)


@pytest.mark.parametrize("backend", BACKENDS)
def test_empty_scene(backend):
    cam = _camera(10, 8)
    z = torch.zeros(0, 3, dtype=torch.float64, requires_grad=True)
    out = render(z, torch.zeros(0, 3, dtype=torch.float64), torch.zeros(0, dtype=torch.float64),
                 torch.zeros(0, dtype=torch.float64), cam, features=torch.zeros(0, 4, dtype=torch.float64), backend=backend,
                 bg=torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64))
    assert out.color.shape == (8, 10, 3) and out.features.shape == (8, 10, 4)
    assert float(out.alpha.abs().max()) == 0.0 and float(out.depth.abs().max()) == 0.0
    torch.testing.assert_close(out.color[3, 4], torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64))
    out.color.sum().backward()
    assert z.grad.shape == (0, 3)


@pytest.mark.parametrize("backend", BACKENDS)
def test_features_equal_colour_path(backend):
    cam = _camera(20, 15)
    means, rgb, radius, opacity = _scene(80, 5)
    out = render(means, rgb, radius, opacity, cam, features=rgb, backend=backend)
    torch.testing.assert_close(out.features, out.color, rtol=0, atol=1e-14)


@pytest.mark.parametrize("backend", BACKENDS)
def test_pixel_weights_and_labels(backend):
    cam = _camera(20, 15)
    means, rgb, radius, opacity = _scene(120, 7)
    labels = torch.tensor(np.random.default_rng(0).integers(-1, 5, 120))
    onehot = torch.zeros(120, 5, dtype=torch.float64)
    onehot[labels >= 0, labels[labels >= 0]] = 1.0
    out = render(means, rgb, radius, opacity, cam, features=onehot, backend=backend, return_weights=True)
    wts = out.weights
    alpha = torch.zeros(15 * 20, dtype=torch.float64).index_add_(0, wts.pixel, wts.weight)
    torch.testing.assert_close(alpha.view(15, 20), out.alpha)
    srt = wts.sorted()
    assert bool((srt.pixel[1:] >= srt.pixel[:-1]).all())                      # grouped by pixel
    # within a pixel, front to back: the camera depth of successive contributions never decreases
    z = means[srt.gaussian, 2]
    same = srt.pixel[1:] == srt.pixel[:-1]
    assert bool((z[1:][same] >= z[:-1][same]).all())
    torch.testing.assert_close(splat_labels(wts, labels, 5), out.features)
    idx, top = wts.topk(3)
    assert idx.shape == (15, 20, 3) and bool((top[..., 0] >= top[..., 1]).all()) and bool((top[..., 1] >= top[..., 2]).all())
    # the top-1 weight is the maximum weight in each pixel
    best = torch.zeros(15 * 20, dtype=torch.float64).scatter_reduce_(0, wts.pixel, wts.weight, "amax")
    torch.testing.assert_close(top[..., 0].reshape(-1), best)
    assert bool(((idx[..., 0] >= 0) == (out.alpha > 0)).all())


def test_max_per_tile_keeps_nearest():
    cam = _camera(8, 8)
    t = lambda v: torch.tensor(v, dtype=torch.float64)  # noqa: E731
    means = t([[0.0, 0.0, 3.0], [0.0, 0.0, 2.0]])                            # the second one is in front
    rgb = t([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    out = render(means, rgb, t([0.05, 0.05]), t([0.5, 0.5]), cam, backend="torch", tile_size=8, max_per_tile=1)
    full = render(means, rgb, t([0.05, 0.05]), t([0.5, 0.5]), cam, backend="torch", tile_size=8)
    assert float(full.color[..., 0].max()) > 0.1 and float(out.color[..., 0].max()) == 0.0
    torch.testing.assert_close(out.color[..., 1], full.color[..., 1])


def test_bad_input_raises_user_error():
    cam = _camera(8, 8)
    m = torch.zeros(3, 3)
    with pytest.raises(UserError, match="rgb"):
        render(m, torch.zeros(3, 4), torch.ones(3), torch.ones(3), cam)
    with pytest.raises(UserError, match="means"):
        render(torch.zeros(3, 2), torch.zeros(3, 3), torch.ones(3), torch.ones(3), cam)
    with pytest.raises(UserError, match="backend"):
        render(m, torch.zeros(3, 3), torch.ones(3), torch.ones(3), cam, backend="opengl")
    with pytest.raises(UserError, match="gsplat"):
        render(m, torch.zeros(3, 3), torch.ones(3), torch.ones(3), cam, backend="gsplat")
    with pytest.raises(UserError, match="c2w"):
        Camera.from_c2w(np.eye(3), Intrinsics.from_hfov(8, 8, 90))


def test_numba_weights_equal_dense_weights():
    """return_weights: the same (pixel, Gaussian, weight) rows as the dense reference, grouped by pixel."""
    cam = _camera(30, 20)
    params = _scene(400, 9)
    ref = render(*params, cam, backend="dense", return_weights=True).weights.sorted()
    out = render(*params, cam, backend="numba", return_weights=True).weights
    assert bool((out.pixel[1:] >= out.pixel[:-1]).all())                      # already grouped by pixel
    assert torch.equal(out.pixel, ref.pixel) and torch.equal(out.gaussian, ref.gaussian)
    torch.testing.assert_close(out.weight, ref.weight, rtol=1e-12, atol=1e-14)


def test_numba_threads_follow_torch():
    """Kernel threads = torch's intra-op threads (runtime.torch_threads), capped by numba's pool."""
    import numba

    from pipeline.splat import numba_backend
    n = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        assert numba_backend.threads() == 1
        torch.set_num_threads(64)
        assert numba_backend.threads() == min(64, numba.config.NUMBA_NUM_THREADS)
    finally:
        torch.set_num_threads(n)


@settings(max_examples=60, deadline=None)
@given(z=st.lists(st.one_of(st.sampled_from([0.5, 1.0, 1.0 + 1e-12, 3.0]), st.floats(0.011, 1e4)), min_size=0, max_size=300),
       seed=st.integers(0, 1000))
def test_numba_depth_order_is_a_stable_argsort(z, seed):
    """The bucket sort of the numba backend = numpy's stable argsort over the visible entries
    (ties, clusters, spreads over six orders of magnitude, buckets above the insertion-sort size)."""
    from pipeline.splat.numba_backend import _depth_order

    z = np.array(z + [2.0] * 40 * (seed % 2))                   # sometimes one bucket with 40 ties
    visible = np.random.default_rng(seed).random(len(z)) < 0.8
    idx = np.flatnonzero(visible)
    np.testing.assert_array_equal(_depth_order(z, visible), idx[np.argsort(z[idx], kind="stable")])
