"""float32 lane kernels of the compiled CPU rasteriser (backend ``numba32``).

Same semantics, projection, packing and tile lists as :mod:`pipeline.splat.numba_backend` (the float64
kernels, kept as the reference beside these, the gsplat pattern); only the compositing kernels differ.
They compute in float32 and are written so that LLVM turns the pixel loops into SIMD lanes:

* **Lanes.** A tile is 8 x 8 pixels and one tile row is 8 lanes (:data:`LANES`, a compile-time
  constant, so every lane loop has a fixed trip count). Each Gaussian of a tile list visits the rows
  of its pixel box, and each row runs over all 8 lanes with the box, the early stop and the alpha
  tests as masks (selects instead of branches). Pixel state lives in structure-of-arrays tiles
  ``[row, lane]`` and channels ``[channel, row, lane]``, so each lane loop reads and writes contiguous
  float32 rows.
* **Exponential.** ``exp(-m^2 / 2)`` for ``0 <= m^2 <= cut`` (``cut <= 2 ln 255 < 11.1`` because
  opacity <= 1) is :func:`exp_neg_half`: a degree-7 Taylor polynomial of ``exp(x / 16)`` on
  ``[-0.375, 0]`` (Horner, float32) squared four times. Only multiplications and additions, so it
  vectorises and rounds the same on every x86-64 CPU; relative error below 1e-5 on the whole range
  (measured against float64 ``exp`` in tests/splat/test_numba32.py; the truncation error alone is
  below 1e-8, the rest is float32 rounding amplified by the squarings).
* **Deterministic sums.** Per-pixel sums run over the tile list in the same order as the float64
  kernels (front to back, back to front in the backward). An entry's gradient, a sum over its pixels,
  is accumulated per lane over the rows of its box and then summed over the 8 lanes in lane order:
  a fixed order, independent of the thread count and of the vector width. No fast-math flag is set
  (no reassociation, no FMA contraction), so scalar and vector code round identically and the bytes
  depend only on the code-generation target, which the numerics pins fix (``NUMBA_CPU_NAME``,
  :mod:`pipeline.numerics`).

Precision: float32 throughout the compositing (transmittance, accumulators, gradients); the projection
and the packing still compute in float64 and store float32 rows; the gradient reduction over a
Gaussian's tiles and the projection backward accumulate in float64. Outputs agree with the float64
kernels to float32 rounding (tests/splat/test_numba32.py states the tolerances). Pairs whose alpha
lies within float32 rounding of a threshold (1/255, the 0.99 clamp, the 1e-4 stop) may fall on the
other side than in float64; the pixel-weight lists are built with the same arithmetic as this
forward, so they always agree with its contribution counts.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from numba import njit, prange

from pipeline.errors import UserError
from pipeline.splat import numba_backend as nb
from pipeline.splat.core import ALPHA_MAX, ALPHA_MIN, T_MIN, Camera, PixelWeights, RenderOutput

LANES = 8   # tile side = lanes per tile row (8 float32 = one AVX2 register)

F0 = np.float32(0.0)
F1 = np.float32(1.0)
F2 = np.float32(2.0)
FHALF = np.float32(0.5)
AMAX = np.float32(ALPHA_MAX)
AMIN = np.float32(ALPHA_MIN)
TMIN = np.float32(T_MIN)
# exp(y) = sum_k y^k / k!, y = -m^2 / 32 in [-0.375, 0]; then ^16
E16 = np.float32(-1.0 / 32.0)
C2, C3, C4 = np.float32(1.0 / 2), np.float32(1.0 / 6), np.float32(1.0 / 24)
C5, C6, C7 = np.float32(1.0 / 120), np.float32(1.0 / 720), np.float32(1.0 / 5040)


@njit(inline="always", error_model="numpy")
def exp_neg_half(m2):
    """``exp(-m2 / 2)`` in float32 for float32 ``m2`` in [0, 12] (relative error < 1e-5; see the module docstring)."""
    y = m2 * E16
    p = F1 + y * (F1 + y * (C2 + y * (C3 + y * (C4 + y * (C5 + y * (C6 + y * C7))))))
    p = p * p
    p = p * p
    p = p * p
    return p * p


@njit(inline="always", error_model="numpy")
def _alpha(a, b, c, o, cut, dx, dy):
    """(m^2, G, raw = o G, alpha) of one pixel offset (dx, dy) [px] from a Gaussian with conic (a, b, c),
    opacity o and cutoff ``cut`` (float32). The forward, the weights and the backward all call this,
    so they agree bit for bit on which pairs contribute."""
    m2 = a * dx * dx + F2 * b * dx * dy + c * dy * dy
    G = exp_neg_half(min(max(m2, F0), cut))
    raw = o * G
    return m2, G, raw, min(AMAX, raw)


@njit(inline="always")
def _box(P, g, ox, oy, th):
    """Pixel box of packed Gaussian g inside the tile at (ox, oy): lanes x0..x1, rows y0..y1 (tile-local, inclusive)."""
    return (max(int(P[g, nb.PBOX]) - ox, 0), min(int(P[g, nb.PBOX + 1]) - ox, LANES - 1),
            max(int(P[g, nb.PBOX + 2]) - oy, 0), min(int(P[g, nb.PBOX + 3]) - oy, th - 1))


# forward scratch: one float32 array per tile, regions of 8 rows x 8 lanes at these offsets. Every lane loop
# indexes it as offset + row base + lane with unsigned integers, so all accesses of a loop lie at constant
# distances from each other: LLVM then proves them independent and vectorises the loop without runtime
# alias checks (which it refuses for an 8-trip loop) and without numba's negative-index wraparound.
U = np.uint64
UL = U(LANES)
RT, RA, RE, RC, RX, RW = U(0), U(64), U(128), U(192), U(256), U(320)   # T, alive, end - s, count, pixel x, weight
R0, R1, R2, R3, R4 = U(384), U(448), U(512), U(576), U(640)   # rgb, z, silhouette; then C feature accumulators
FWD_BASE = 384 + 5 * 64
GATHER = 32                      # packed rows a tile kernel copies ahead of use


@njit(inline="always")
def _tile(tile, TW, H, W):
    """Origin (oy, ox) and size (th, tw) of 8 x 8 tile ``tile`` of a TW-tile-wide grid over an H x W image."""
    oy, ox = (tile // TW) * LANES, (tile % TW) * LANES
    return oy, ox, min(H - oy, LANES), min(W - ox, LANES)


@njit(parallel=True, cache=True, error_model="numpy")
def _forward32(P, F, offsets, lists, tiles, H, W, TW, out, t_final, n_end, count):
    """Composite every 8 x 8 tile front to back in float32 lanes (outputs as ``numba_backend._forward``).

    Lane state is float32 only (masks, the end of the walked list relative to the tile's list start, the
    contribution count), in one scratch array (see the offsets above).
    """
    C = F.shape[1]
    K = 4 + C
    L = LANES
    for it in prange(tiles.shape[0]):
        tile = tiles[it]
        s, e = offsets[tile], offsets[tile + 1]
        oy, ox, th, tw = _tile(tile, TW, H, W)
        sc = np.zeros(FWD_BASE + 64 * C, np.float32)
        for r in range(L):
            for l in range(L):
                q = r * L + l
                sc[RT + U(q)] = F1
                sc[RX + U(q)] = np.float32(ox + l)
                if r < th and l < tw:
                    sc[RA + U(q)] = F1               # pixels of the image start alive
        rows = np.empty((GATHER, nb.PACK_COLS), np.float32)
        for j in range(s, e):
            if (j - s) % GATHER == 0:
                alive = F0                           # every pixel stopped: nothing later counts
                for q in range(th * L):
                    alive += sc[RA + U(q)]
                if alive == F0:
                    break
                for jj in range(j, min(e, j + GATHER)):   # the next rows in a tight loop (misses in flight)
                    gj = lists[jj]
                    for k in range(nb.PACK_COLS):
                        rows[jj - j, k] = P[gj, k]
            pr = rows[(j - s) % GATHER]
            g = lists[j]
            u, v, a, b, c, o, cut = pr[0], pr[1], pr[2], pr[3], pr[4], pr[5], pr[6]
            c0, c1, c2, c3 = pr[nb.PCH], pr[nb.PCH + 1], pr[nb.PCH + 2], pr[nb.PCH + 3]
            bx0, bx1 = pr[nb.PBOX], pr[nb.PBOX + 1]
            y0 = max(int(pr[nb.PBOX + 2]) - oy, 0)
            y1 = min(int(pr[nb.PBOX + 3]) - oy, th - 1)
            jf = np.float32(j + 1 - s)
            for r in range(y0, y1 + 1):
                dy = np.float32(oy + r) - v
                base = U(r * L)
                for l in range(UL):
                    i = base + l
                    x = sc[RX + i]
                    m2, G, raw, al = _alpha(a, b, c, o, cut, x - u, dy)
                    T = sc[RT + i]
                    tn = T * (F1 - al)
                    ok = (x >= bx0) & (x <= bx1) & (sc[RA + i] > F0) & (m2 <= cut) & (al >= AMIN)
                    con = ok & (tn > TMIN)
                    w = T * al if con else F0
                    sc[RW + i] = w
                    sc[RT + i] = tn if con else T
                    sc[RA + i] = F0 if (ok & (tn <= TMIN)) else sc[RA + i]
                    sc[RE + i] = jf if con else sc[RE + i]
                    sc[RC + i] = sc[RC + i] + (F1 if con else F0)
                    sc[R0 + i] += w * c0
                    sc[R1 + i] += w * c1
                    sc[R2 + i] += w * c2
                    sc[R3 + i] += w * c3
                    sc[R4 + i] += w
                for k in range(C):
                    fk = F[g, k]
                    rk = U(FWD_BASE + 64 * k) + base
                    for l in range(UL):
                        sc[rk + l] += sc[RW + base + l] * fk
        for r in range(th):
            for l in range(tw):
                py, px = oy + r, ox + l
                q = U(r * L + l)
                for k in range(4):
                    out[py, px, k] = sc[R0 + U(64 * k) + q]
                for k in range(C):
                    out[py, px, 4 + k] = sc[U(FWD_BASE + 64 * k) + q]
                out[py, px, K] = sc[R4 + q]
                t_final[py, px] = sc[RT + q]
                n_end[py, px] = s + int(sc[RE + q])
                count[py, px] = int(sc[RC + q])


@njit(parallel=True, cache=True, error_model="numpy")
def _backward32(P, F, offsets, lists, tiles, H, W, TW, grad_out, t_final, n_end, gE, tile_last):
    """3DGS backward in float32, back to front over the box pixels of each entry (outputs as
    ``numba_backend._backward``; gE float32).

    Scalar per pixel, not lanes: an entry's gradient is a sum over its pixels, and an 8-lane layout
    would need a per-entry horizontal reduction that costs more than the 1-3 pixel boxes of a typical map.
    The pair test is :func:`_alpha`, the forward's, so both walk exactly the same pairs.
    """
    C = F.shape[1]
    K = 4 + C
    for it in prange(tiles.shape[0]):
        tile = tiles[it]
        s = offsets[tile]
        oy, ox, th, tw = _tile(tile, TW, H, W)
        npix = th * tw
        T = np.empty(npix, np.float32)              # transmittance after the current entry
        S = np.zeros(npix, np.float32)              # sum_{j > i} w_j dL/dw_j
        end = np.empty(npix, np.int64)
        go = np.empty((npix, K + 1), np.float32)
        last = s
        for q in range(npix):
            py, px = oy + q // tw, ox + q % tw
            T[q] = t_final[py, px]
            end[q] = n_end[py, px]
            last = max(last, end[q])
            for k in range(K + 1):
                go[q, k] = grad_out[py, px, k]
        tile_last[tile] = last
        gf = np.empty(C, np.float32)
        rows = np.empty((GATHER, nb.PACK_COLS), np.float32)
        for j in range(last - 1, s - 1, -1):
            if (last - 1 - j) % GATHER == 0:        # the next rows (back to front) in a tight loop
                for jj in range(j, max(s, j - GATHER + 1) - 1, -1):
                    gj = lists[jj]
                    for k in range(nb.PACK_COLS):
                        rows[(last - 1 - jj) % GATHER, k] = P[gj, k]
            pr = rows[(last - 1 - j) % GATHER]
            g = lists[j]
            u, v, a, b, c, o, cut = pr[0], pr[1], pr[2], pr[3], pr[4], pr[5], pr[6]
            c0, c1, c2, c3 = pr[nb.PCH], pr[nb.PCH + 1], pr[nb.PCH + 2], pr[nb.PCH + 3]
            x0, x1 = max(int(pr[nb.PBOX]), ox), min(int(pr[nb.PBOX + 1]), ox + tw - 1)
            y0, y1 = max(int(pr[nb.PBOX + 2]), oy), min(int(pr[nb.PBOX + 3]), oy + th - 1)
            gu = gv = ga = gb = gc = go_ = gr = gg = gbl = gz = F0
            gf[:] = F0
            for py in range(y0, y1 + 1):
                dy = np.float32(py) - v
                for px in range(x0, x1 + 1):
                    q = (py - oy) * tw + (px - ox)
                    if j >= end[q]:
                        continue
                    dx = np.float32(px) - u
                    m2, G, raw, al = _alpha(a, b, c, o, cut, dx, dy)
                    if (m2 > cut) | (al < AMIN):
                        continue
                    i1 = F1 / (F1 - al)
                    Tq = T[q] * i1                  # transmittance before entry j
                    T[q] = Tq
                    w = Tq * al
                    g0, g1, g2, g3 = go[q, 0], go[q, 1], go[q, 2], go[q, 3]
                    gw = go[q, K] + g0 * c0 + g1 * c1 + g2 * c2 + g3 * c3
                    gr += w * g0
                    gg += w * g1
                    gbl += w * g2
                    gz += w * g3
                    for k in range(C):
                        gk = go[q, 4 + k]
                        gw += gk * F[g, k]
                        gf[k] += w * gk
                    dal = Tq * gw - S[q] * i1       # dL/d alpha
                    S[q] += w * gw
                    if raw < AMAX:                  # clamped: constant, no gradient to the geometry
                        g_m2 = -FHALF * al * dal    # d alpha / d m^2 = -alpha / 2
                        gu -= g_m2 * F2 * (a * dx + b * dy)
                        gv -= g_m2 * F2 * (b * dx + c * dy)
                        ga += g_m2 * dx * dx
                        gb += g_m2 * F2 * dx * dy
                        gc += g_m2 * dy * dy
                        go_ += dal * G
            gE[j, 0], gE[j, 1], gE[j, 2], gE[j, 3], gE[j, 4], gE[j, 5] = gu, gv, ga, gb, gc, go_
            gE[j, 6], gE[j, 7], gE[j, 8], gE[j, 9] = gr, gg, gbl, gz
            for k in range(C):
                gE[j, 10 + k] = gf[k]


@njit(parallel=True, cache=True, error_model="numpy")
def _weights32(P, offsets, lists, tiles, H, W, TW, n_end, starts, pix, gau, wts):
    """Sparse weights of every pixel after :func:`_forward32`, with its arithmetic (rows at ``starts[v * W + u]``)."""
    L = LANES
    for it in prange(tiles.shape[0]):
        tile = tiles[it]
        s = offsets[tile]
        oy, ox, th, tw = _tile(tile, TW, H, W)
        T = np.ones((L, L), np.float32)
        end = np.zeros((L, L), np.int64)
        row = np.zeros((L, L), np.int64)
        last = s
        for r in range(th):
            for l in range(tw):
                end[r, l] = n_end[oy + r, ox + l]
                row[r, l] = starts[(oy + r) * W + ox + l]
                last = max(last, end[r, l])
        for j in range(s, last):
            g = lists[j]
            u, v, a, b, c, o, cut = P[g, 0], P[g, 1], P[g, 2], P[g, 3], P[g, 4], P[g, 5], P[g, 6]
            x0, x1, y0, y1 = _box(P, g, ox, oy, th)
            for r in range(y0, y1 + 1):
                dy = np.float32(oy + r) - v
                for l in range(x0, x1 + 1):
                    if j >= end[r, l]:
                        continue
                    m2, G, raw, al = _alpha(a, b, c, o, cut, np.float32(ox + l) - u, dy)
                    if m2 > cut or al < AMIN:
                        continue
                    q = row[r, l]
                    pix[q] = (oy + r) * W + ox + l
                    gau[q] = g
                    wts[q] = T[r, l] * al
                    T[r, l] = T[r, l] * (F1 - al)
                    row[r, l] = q + 1


class _Render32(torch.autograd.Function):
    """(means, rgb, radius, opacity, features) -> image [H, W, K + 1], float32 lane kernels."""

    @staticmethod
    def forward(ctx, means, rgb, radius, opacity, features, camera: Camera):
        numba.set_num_threads(nb.threads())
        n = means.shape[0]
        feat = nb._np(features) if features is not None else np.empty((n, 0), np.float32)
        sc = nb._Scene(nb._np(means), nb._np(radius), nb._np(opacity), nb._np(rgb), feat, camera, LANES,
                       dtype=np.float32)
        if len(sc.lists) and int(np.diff(sc.offsets).max()) >= 1 << 24:
            raise UserError("render: a tile list holds more than 2^24 Gaussians, beyond the float32 lane "
                            "kernels' exact list positions; use backend=numba")
        K = 4 + sc.F.shape[1]
        out = np.empty((sc.H, sc.W, K + 1), np.float32)
        t_final = np.empty((sc.H, sc.W), np.float32)
        n_end = np.empty((sc.H, sc.W), np.int64)
        count = np.empty((sc.H, sc.W), np.int64)
        _forward32(sc.P, sc.F, sc.offsets, sc.lists, sc.tiles, sc.H, sc.W, sc.TW, out, t_final, n_end, count)
        ctx.state = (sc, t_final, n_end, features is not None, means.dtype)
        visible, n_end_t, count_t = (torch.from_numpy(x) for x in (sc.visible, n_end, count))
        ctx.mark_non_differentiable(visible, n_end_t, count_t)
        return torch.from_numpy(out).to(means.dtype), visible, n_end_t, count_t, sc

    @staticmethod
    def backward(ctx, grad_img, *_):
        sc, t_final, n_end, has_feat, dtype = ctx.state
        numba.set_num_threads(nb.threads())
        K = 4 + sc.F.shape[1]
        gE = np.empty((len(sc.lists), 6 + K), np.float32)                  # [E, 6 + K] by list position
        tile_last = np.empty(sc.TW * sc.TH, np.int64)
        go = np.ascontiguousarray(grad_img.detach().to(torch.float32).numpy())   # [H, W, K + 1]
        _backward32(sc.P, sc.F, sc.offsets, sc.lists, sc.tiles, sc.H, sc.W, sc.TW, go, t_final, n_end, gE, tile_last)
        grad = np.zeros((sc.N, 4 + K), np.float32)                          # [N, 8 + C]
        nb._project_backward(gE, sc.goff, sc.entry_of, sc.TB, sc.TW, tile_last, sc.order, sc.Q, sc.R, sc.cam, grad)
        g = torch.from_numpy(grad).to(dtype)
        return g[:, :3], g[:, 5:8], g[:, 3], g[:, 4], g[:, 8:] if has_feat else None, None


def render_numba32(means, rgb, radius, opacity, camera: Camera, features=None, return_weights=False,
                   tile_size: int = LANES) -> RenderOutput:
    """float32 lane-kernel render; same arguments and output as :func:`pipeline.splat.render`.

    Computes in float32 whatever the input dtype (outputs and gradients come back in the input dtype).
    ``tile_size`` must be :data:`LANES` (8): the lane loops are compiled for that width.
    """
    if int(tile_size) != LANES:
        raise UserError(f"render: backend 'numba32' works on {LANES} x {LANES} tiles, got tile_size={tile_size}; "
                        "use backend=numba for other tile sizes")
    dt = means.dtype
    img, visible, n_end, count, sc = _Render32.apply(means, rgb.to(dt), radius.to(dt), opacity.to(dt),
                                                     None if features is None else features.to(dt), camera)
    weights = _pixel_weights32(sc, n_end, count, dt) if return_weights else None
    return RenderOutput.from_channels(img, features is not None, visible, weights)


def _pixel_weights32(sc, n_end, count, dtype) -> PixelWeights:
    """:class:`PixelWeights` of a float32 render, grouped by pixel (raster order), front to back."""
    def fill(starts, pix, gau, wts):
        _weights32(sc.P, sc.offsets, sc.lists, sc.tiles, sc.H, sc.W, sc.TW, n_end.numpy(), starts, pix, gau, wts)
    return nb._pixel_weights(sc, n_end, count, dtype, fill, np.float32)
