"""Compiled CPU rasteriser (numba): projection, tile binning, compositing and the 3DGS backward.

Same semantics as the dense reference (see the :mod:`pipeline.splat.rasterize` docstring). The
whole render is one autograd function whose forward and backward are numba kernels; nothing of it
goes through torch's autograd graph.

Algorithm (the CUDA pipeline of 3DGS / gsplat, laid out for CPU cores)
---------------------------------------------------------------------
1. Projection (:func:`_project`, ``prange`` over Gaussians): camera frame, pixel centre, EWA 2D
   covariance and conic, the ``alpha >= 1/255`` footprint, the ``visible`` flag. The visible
   Gaussians are sorted front to back (:func:`_depth_order`, a stable O(n) bucket sort equal to
   ``argsort(kind="stable")``) and packed by :func:`_pack` (``prange`` over chunks of the depth
   order) into one 128-byte row per Gaussian: parameters, channels and the pixel box ``|x - u| <= m
   sqrt(Sigma_xx)``, ``|y - v| <= m sqrt(Sigma_yy)`` of its footprint ellipse ``m^2 = 2 ln(255 o)``
   (exact per-axis bounds plus a 1e-4 relative margin), clipped to the image. Each chunk also counts
   its entries per tile.
2. Binning (:func:`_scan`, :func:`_fill`, ``prange`` over the same chunks): a counting sort. From
   the per-chunk counts every chunk knows where its entries of each tile start, and appends its
   Gaussians, front to back, to the list of every ``tile_size`` x ``tile_size`` tile their box
   overlaps, so every tile list is already depth-sorted (no per-tile sort). The fill also records,
   per Gaussian, where its entries sit (for the deterministic gradient reduction).
3. Forward (:func:`_forward`, ``prange`` over tiles): Gaussian-major within a tile. Tile-local
   buffers hold every pixel's transmittance and accumulators; each Gaussian of the list, front to
   back, visits only the pixels of its box inside the tile: ``alpha = min(0.99, o exp(-m^2/2))``,
   skip ``alpha < 1/255``, a pixel stops before ``T (1 - alpha) <= 1e-4``, and the tile stops when all
   its pixels have. Every pixel still sees its Gaussians front to back with the arithmetic of a
   per-pixel loop, while the number of tested (Gaussian, pixel) pairs falls from list length x 64
   to the footprints' area.
4. Backward (:func:`_backward`, ``prange`` over tiles): the same traversal back to front from each
   pixel's last contribution, recovering ``T_i = T_{i+1} / (1 - alpha_i)`` and carrying the suffix sum
   ``S_i = sum_{j > i} w_j g_j`` (``g = dL/dw``): ``dL/dalpha_i = T_i g_i - S_i / (1 - alpha_i)``,
   chained through the clamp (inactive where ``o G >= 0.99``), the exponential and the conic to
   ``(u, v, a, b, c, o)`` and the channels. Each list entry's gradient is summed over its pixels in
   raster order and written once to its own row (no atomics, no per-thread copies); entries that
   no pixel of their tile reached (occluded) are skipped and never written.
5. Reduction and projection backward (:func:`_project_backward`, ``prange`` over chunks of
   Gaussians): a Gaussian's entry gradients are summed in the raster order of its tiles, then
   chained through the conic, the EWA covariance and the pinhole projection to ``means``,
   ``radius``, ``opacity``, ``rgb`` and ``features``. Nothing depends on the thread count or the
   scheduling.

All arithmetic is float64 inside the kernels whatever the input dtype (float32 inputs are read and
widened in the kernels, outputs and gradients rounded once when stored), so float32 renders match
the float64 dense reference to float32 rounding. ``cache=True`` keeps the compiled machine code in
``pipeline/splat/__pycache__`` (one signature per kernel and input dtype), so only the very first
call on a machine pays the compile time (``benchmarks/bench_raster.py``).

Memory layout matters more than flops on two cores: the loops whose rows arrive in an order other
than memory order (the pack's gather of the inputs by depth, the gradient reduction's gather of a
Gaussian's list entries) gather first in a tight loop, so that many cache misses are in flight,
and compute on the local copy (benchmarks/RESULTS.md, raster).

Threads: the kernels use ``min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS)`` threads,
so ``runtime.torch_threads`` (or ``OMP_NUM_THREADS``, which the joblib launcher sets per job) sizes
both libraries and two Hydra jobs side by side do not oversubscribe the cores. Tiles are handed to
the threads interleaved (:func:`_tile_order`), so a busy band of the image does not land on one thread.

The memory stage's frozen-geometry kernels (sparse feature splatting from cached weights) live in
:mod:`pipeline.memory.sparse`.
"""

from __future__ import annotations

import math
import os

import numba
import numpy as np
import torch
from numba import njit, prange

from pipeline.splat.core import ALPHA_MAX, ALPHA_MIN, EPS2D, FOV_CLAMP, T_MIN, Camera, PixelWeights, RenderOutput

if "NUMBA_THREADING_LAYER" not in os.environ:
    # numba's own thread pool: its OpenMP layer loads a second OpenMP runtime next to torch's, whose
    # spinning threads made torch's ops ~15x slower in CPU time after the first kernel (measured); TBB
    # here is too old for numba. The workqueue layer does not allow two Python threads to launch
    # kernels at the same time (the pipeline renders from one thread).
    numba.config.THREADING_LAYER = "workqueue"

DEFAULT_TILE = 8    # tile side in pixels (benchmarks/bench_raster.py tile sweep at 160x120, 1-3 px Gaussians)
BOX_MARGIN = 1e-4   # relative margin of the footprint boxes (covers rounding; the exact alpha test decides)

# column layout of the per-Gaussian arrays
# packed rows P [n, 16] float64, in compositing order (one 128-byte row: everything a tile kernel reads
#   of a list entry comes in one adjacent pair of cache lines):
#   0 u, 1 v, 2 a, 3 b, 4 c (conic), 5 opacity, 6 m^2 cutoff, 7-10 channels r, g, b, z,
#   11-14 pixel box x0, x1, y0, y1 (inclusive, clipped; empty: x0 > x1), 15 unused
# feature channels F [n, C] (read only for contributing pairs); camera frame Q [n, 4]: x, y, z, radius;
#   tile boxes TB [n, 4] int64
# per-entry gradient [E, 6 + K], rows grouped by Gaussian (slot goff[g] + k for its k-th tile in
#   raster order): u, v, a, b, c, opacity, then the K = 4 + C channels
# input gradients [N, 8 + C] (input dtype): means 3, radius, opacity, rgb 3, features C
PU, PV, PA, PB, PC, PO, PCUT, PCH, PBOX = 0, 1, 2, 3, 4, 5, 6, 7, 11
PACK_COLS = 16
PACK_CHUNK = 2048   # Gaussians per packing chunk (the unit of the parallel pack and tile-list fill)


# ----------------------------------------------------------------------------------------------
# projection and packing
# ----------------------------------------------------------------------------------------------

@njit(inline="always", error_model="numpy")
def _ewa(mx, my, mz, r, R, tv, cam):
    """Camera frame, pixel centre and EWA 2D covariance of a Gaussian at world ``(mx, my, mz)`` with
    radius ``r`` (float64 scalars; as ``core.project_gaussians``).

    Returns (x, y, z, zs, u, v, cxx, cxy, cyy); ``zs`` = z in front of the near plane, else 1 (safe divisor).
    """
    fx, fy, cx, cy, near = cam[0], cam[1], cam[2], cam[3], cam[6]
    x = R[0, 0] * mx + R[0, 1] * my + R[0, 2] * mz + tv[0]
    y = R[1, 0] * mx + R[1, 1] * my + R[1, 2] * mz + tv[1]
    z = R[2, 0] * mx + R[2, 1] * my + R[2, 2] * mz + tv[2]
    zs = z if z > near else 1.0
    u = fx * x / zs + cx
    v = fy * y / zs + cy
    tx = min(max(x / zs, -cam[7]), cam[8])
    ty = min(max(y / zs, -cam[9]), cam[10])
    r2z2 = (r / zs) ** 2
    cxx = r2z2 * fx * fx * (1.0 + tx * tx) + EPS2D
    cxy = r2z2 * fx * fy * tx * ty
    cyy = r2z2 * fy * fy * (1.0 + ty * ty) + EPS2D
    return x, y, z, zs, u, v, cxx, cxy, cyy


@njit(parallel=True, cache=True, error_model="numpy")
def _project(means, radius, opacity, R, tv, cam, depth, visible):
    """Depth [N] and visibility [N] of the Gaussians (means [N, 3] world metres, radius [N] m, opacity [N]).

    ``cam`` = (fx, fy, cx, cy, W, H, near, lim_x-, lim_x+, lim_y-, lim_y+) with the Jacobian's
    clamp limits on x/z and y/z; ``visible`` as :func:`pipeline.splat.core.on_screen` with the
    extent of :func:`~pipeline.splat.core.footprint_extent`.
    """
    W, H, near = cam[4], cam[5], cam[6]
    for i in prange(means.shape[0]):
        x, y, z, zs, u, v, cxx, cxy, cyy = _ewa(np.float64(means[i, 0]), np.float64(means[i, 1]),
                                                np.float64(means[i, 2]), np.float64(radius[i]), R, tv, cam)
        valid = z > near
        lam = 0.5 * (cxx + cyy) + math.sqrt((0.5 * (cxx - cyy)) ** 2 + cxy * cxy)
        m2 = 2.0 * math.log(max(np.float64(opacity[i]), 1e-30) / ALPHA_MIN)
        ext = math.sqrt(max(m2, 0.0) * lam) if (valid and m2 >= 0.0) else 0.0
        depth[i] = z
        visible[i] = valid and ext > 0.0 and u + ext >= 0.0 and u - ext <= W - 1.0 and v + ext >= 0.0 and v - ext <= H - 1.0


@njit(parallel=True, cache=True, error_model="numpy")
def _pack(means, radius, opacity, rgb, feat, order, R, tv, cam, t, TW, P, F, Q, TB, counts):
    """Visible Gaussians in compositing order (``order`` [n] into the N input rows).

    Fills P [n, 16] (see the column layout above), F [n, C] features, Q [n, 4] camera-frame centre
    and radius (x, y, z, r), TB [n, 4] tile box (empty: x0 > x1 or y0 > y1) and ``counts``
    [chunks, tiles], the number of tile-list entries of every chunk of ``PACK_CHUNK`` Gaussians. The
    pixel box is ``|x - u| <= m sqrt(Sigma_xx)``, ``|y - v| <= m sqrt(Sigma_yy)`` with the cutoff
    ``m^2 = 2 ln(255 o)`` (plus a 1e-9 relative margin, so the exact test still decides every borderline
    pixel), widened by ``BOX_MARGIN`` and clipped to the image; the cutoff lets pixels outside the
    ellipse skip the exponential.

    Each chunk first gathers its input rows in a tight loop (many cache misses in flight: the rows
    are in memory order, not depth order), then computes on the local copy.
    """
    W, H = cam[4], cam[5]
    n = order.shape[0]
    C = feat.shape[1]
    for ch in prange(counts.shape[0]):
        j0, j1 = ch * PACK_CHUNK, min(n, (ch + 1) * PACK_CHUNK)
        raw = np.empty((j1 - j0, 8))
        for j in range(j0, j1):
            i = order[j]
            raw[j - j0, 0], raw[j - j0, 1], raw[j - j0, 2] = means[i, 0], means[i, 1], means[i, 2]
            raw[j - j0, 3], raw[j - j0, 4] = radius[i], opacity[i]
            raw[j - j0, 5], raw[j - j0, 6], raw[j - j0, 7] = rgb[i, 0], rgb[i, 1], rgb[i, 2]
            for c in range(C):
                F[j, c] = feat[i, c]
        for j in range(j0, j1):
            g = raw[j - j0]
            o = g[4]
            x, y, z, zs, u, v, cxx, cxy, cyy = _ewa(g[0], g[1], g[2], g[3], R, tv, cam)
            det = cxx * cyy - cxy * cxy
            cut = 2.0 * math.log(o / ALPHA_MIN) * (1.0 + 1e-9) + 1e-9
            P[j, PU], P[j, PV], P[j, PA], P[j, PB], P[j, PC] = u, v, cyy / det, -cxy / det, cxx / det
            P[j, PO], P[j, PCUT] = o, cut
            P[j, PCH], P[j, PCH + 1], P[j, PCH + 2], P[j, PCH + 3] = g[5], g[6], g[7], z
            P[j, 15] = 0.0
            Q[j, 0], Q[j, 1], Q[j, 2], Q[j, 3] = x, y, z, g[3]
            mx = math.sqrt(cut * cxx) * (1.0 + BOX_MARGIN) + 1e-3
            my = math.sqrt(cut * cyy) * (1.0 + BOX_MARGIN) + 1e-3
            x0, x1 = max(np.ceil(u - mx), 0.0), min(np.floor(u + mx), W - 1.0)
            y0, y1 = max(np.ceil(v - my), 0.0), min(np.floor(v + my), H - 1.0)
            if x0 > x1 or y0 > y1:
                P[j, PBOX], P[j, PBOX + 1], P[j, PBOX + 2], P[j, PBOX + 3] = 0.0, -1.0, 0.0, -1.0
                TB[j, 0], TB[j, 1], TB[j, 2], TB[j, 3] = 0, -1, 0, -1
            else:
                P[j, PBOX], P[j, PBOX + 1], P[j, PBOX + 2], P[j, PBOX + 3] = x0, x1, y0, y1
                tx0, tx1, ty0, ty1 = int(x0) // t, int(x1) // t, int(y0) // t, int(y1) // t
                TB[j, 0], TB[j, 1], TB[j, 2], TB[j, 3] = tx0, tx1, ty0, ty1
                for ty in range(ty0, ty1 + 1):
                    for tx in range(tx0, tx1 + 1):
                        counts[ch, ty * TW + tx] += 1


@njit(cache=True)
def _depth_order(z, visible):
    """Indices of the ``visible`` [N] entries sorted by depth ``z`` [N], stable (ties keep index order):
    the order of ``idx[np.argsort(z[idx], kind="stable")]`` with ``idx = np.flatnonzero(visible)``.

    A counting sort into ``n`` buckets of a monotone key (equal depths share a bucket and keep their
    index order), then a stable sort inside each bucket (insertion sort when small): O(n) for spread
    depths, O(n log n) at worst.
    """
    n = 0
    for i in range(visible.shape[0]):
        n += visible[i]
    out = np.empty(n, np.int64)
    if n == 0:
        return out
    idx = np.empty(n, np.int64)
    zv = np.empty(n)
    j = 0
    for i in range(visible.shape[0]):
        if visible[i]:
            idx[j], zv[j] = i, z[i]
            j += 1
    zmin, zmax = zv.min(), zv.max()
    scale = (n - 1) / (zmax - zmin) if zmax > zmin else 0.0
    key = np.empty(n, np.int64)
    start = np.zeros(n + 1, np.int64)
    for j in range(n):
        key[j] = min(n - 1, int((zv[j] - zmin) * scale))
        start[key[j] + 1] += 1
    for b in range(n):
        start[b + 1] += start[b]
    pos = start[:-1].copy()
    zs = np.empty(n)
    for j in range(n):
        out[pos[key[j]]] = idx[j]
        zs[pos[key[j]]] = zv[j]
        pos[key[j]] += 1
    for b in range(n):
        s, e = start[b], start[b + 1]
        if e - s <= 32:
            for k in range(s + 1, e):
                cur, zc = out[k], zs[k]
                m = k
                while m > s and zs[m - 1] > zc:
                    out[m], zs[m] = out[m - 1], zs[m - 1]
                    m -= 1
                out[m], zs[m] = cur, zc
        else:
            o = np.argsort(zs[s:e], kind="mergesort")
            out[s:e] = out[s:e][o]
    return out


# ----------------------------------------------------------------------------------------------
# binning
# ----------------------------------------------------------------------------------------------

@njit(cache=True)
def _scan(TB, counts):
    """Offsets of the tile lists and of every chunk's part of them, from the per-chunk counts [chunks, tiles].

    Returns offsets [tiles + 1] (tile-major lists), start [chunks, tiles] (where chunk ``ch`` writes
    its first entry of each tile: chunks are consecutive runs of the depth order, so filling them in
    parallel keeps every list front to back) and goff [n + 1] (first slot of every Gaussian).
    """
    nch, ntiles = counts.shape
    offsets = np.zeros(ntiles + 1, np.int64)
    start = np.empty((nch, ntiles), np.int64)
    for k in range(ntiles):
        s = 0
        for ch in range(nch):
            start[ch, k] = s
            s += counts[ch, k]
        offsets[k + 1] = offsets[k] + s
    for ch in range(nch):
        for k in range(ntiles):
            start[ch, k] += offsets[k]
    n = TB.shape[0]
    goff = np.zeros(n + 1, np.int64)
    for g in range(n):
        per_g = (TB[g, 1] - TB[g, 0] + 1) * (TB[g, 3] - TB[g, 2] + 1) if TB[g, 1] >= TB[g, 0] else 0
        goff[g + 1] = goff[g] + per_g
    return offsets, start, goff


@njit(parallel=True, cache=True)
def _fill(TB, TW, start, goff, lists, entry_of):
    """Tile lists [E] (index into the packed Gaussians; tile-major, front to back within a tile) from
    the tile boxes TB [n, 4], ``prange`` over the packing chunks (each appends its Gaussians, in order,
    from its ``start`` [chunks, tiles] positions).

    Slot ``goff[g] + k`` stands for Gaussian g's k-th tile in raster order and ``entry_of[slot]`` is
    its list position (the gradient reduction sums a Gaussian's entries in slot order).
    """
    n = TB.shape[0]
    for ch in prange(start.shape[0]):
        pos = start[ch].copy()
        for g in range(ch * PACK_CHUNK, min(n, (ch + 1) * PACK_CHUNK)):
            r = goff[g]
            for ty in range(TB[g, 2], TB[g, 3] + 1):
                for tx in range(TB[g, 0], TB[g, 1] + 1):
                    k = ty * TW + tx
                    p = pos[k]
                    lists[p] = g
                    entry_of[r] = p
                    pos[k] = p + 1
                    r += 1


@njit(cache=True)
def _tile_order(TW, TH, k):
    """Tiles interleaved over ``k`` threads: numba hands each thread a contiguous chunk of a prange,
    so chunk ``r`` gets the tiles ``r, r + k, r + 2k, ...`` (image bands spread over every thread)."""
    n = TW * TH
    out = np.empty(n, np.int64)
    j = 0
    for r in range(k):
        for tile in range(r, n, k):
            out[j] = tile
            j += 1
    return out


# ----------------------------------------------------------------------------------------------
# compositing kernels
# ----------------------------------------------------------------------------------------------

@njit(inline="always")
def _box_in_tile(P, g, ox, oy, tw, th):
    """Pixel box (x0, x1, y0, y1), inclusive, of packed Gaussian g inside the tile at (ox, oy) of size tw x th."""
    return (max(int(P[g, PBOX]), ox), min(int(P[g, PBOX + 1]), ox + tw - 1),
            max(int(P[g, PBOX + 2]), oy), min(int(P[g, PBOX + 3]), oy + th - 1))


@njit(parallel=True, cache=True, error_model="numpy")
def _forward(P, F, offsets, lists, tiles, H, W, t, TW, out, t_final, n_end, count):
    """Composite every tile front to back, Gaussian-major (see the module docstring).

    out [H, W, K + 1] (channels rgb, z, features, then the silhouette); t_final [H, W] final
    transmittance; n_end [H, W] end (exclusive, list position) of the walked list; count [H, W]
    contributions (alpha >= 1/255 before the stop).
    """
    C = F.shape[1]
    K = 4 + C
    for it in prange(tiles.shape[0]):
        tile = tiles[it]
        s, e = offsets[tile], offsets[tile + 1]
        oy, ox = (tile // TW) * t, (tile % TW) * t
        th, tw = min(H - oy, t), min(W - ox, t)
        npix = th * tw
        T = np.ones(npix)
        acc = np.zeros((npix, K + 1))
        done = np.zeros(npix, np.bool_)
        end = np.full(npix, s)
        cnt = np.zeros(npix, np.int64)
        ndone = 0
        for j in range(s, e):
            g = lists[j]
            u, v, a, b, c, o, cut = P[g, PU], P[g, PV], P[g, PA], P[g, PB], P[g, PC], P[g, PO], P[g, PCUT]
            x0, x1, y0, y1 = _box_in_tile(P, g, ox, oy, tw, th)
            for py in range(y0, y1 + 1):
                dy = py - v
                for px in range(x0, x1 + 1):
                    q = (py - oy) * tw + (px - ox)
                    if done[q]:
                        continue
                    dx = px - u
                    m2 = a * dx * dx + 2.0 * b * dx * dy + c * dy * dy
                    if m2 > cut:
                        continue
                    al = min(ALPHA_MAX, o * math.exp(-0.5 * m2))
                    if al < ALPHA_MIN:
                        continue
                    t_next = T[q] * (1.0 - al)
                    if t_next <= T_MIN:
                        done[q] = True
                        ndone += 1
                        continue
                    w = T[q] * al
                    for k in range(4):
                        acc[q, k] += w * P[g, PCH + k]
                    for k in range(C):
                        acc[q, 4 + k] += w * F[g, k]
                    acc[q, K] += w
                    T[q] = t_next
                    end[q] = j + 1
                    cnt[q] += 1
            if ndone == npix:
                break
        for q in range(npix):
            py, px = oy + q // tw, ox + q % tw
            for k in range(K + 1):
                out[py, px, k] = acc[q, k]
            t_final[py, px] = T[q]
            n_end[py, px] = end[q]
            count[py, px] = cnt[q]


@njit(parallel=True, cache=True, error_model="numpy")
def _backward(P, F, offsets, lists, tiles, H, W, t, TW, grad_out, t_final, n_end, gE, tile_last):
    """3DGS backward, Gaussian-major back to front with per-pixel suffix sums.

    grad_out [H, W, K + 1] dL/d(channels, silhouette); gE [E, 6 + K] receives in row j, for every
    list entry j a pixel of the tile reached, dL/d(u, v, a, b, c, o) and dL/d channels summed over the
    entry's pixels in raster order; tile_last [TW * TH] the end of the reached entries (later rows of
    gE are not written: occluded entries cost nothing).
    """
    C = F.shape[1]
    K = 4 + C
    for it in prange(tiles.shape[0]):
        tile = tiles[it]
        s = offsets[tile]
        oy, ox = (tile // TW) * t, (tile % TW) * t
        th, tw = min(H - oy, t), min(W - ox, t)
        npix = th * tw
        T = np.empty(npix)              # transmittance after the current entry
        S = np.zeros(npix)              # sum_{j > i} w_j dL/dw_j
        end = np.empty(npix, np.int64)
        go = np.empty((npix, K + 1))
        last = s
        for q in range(npix):
            py, px = oy + q // tw, ox + q % tw
            T[q] = t_final[py, px]
            end[q] = n_end[py, px]
            last = max(last, end[q])
            for k in range(K + 1):
                go[q, k] = grad_out[py, px, k]
        tile_last[tile] = last
        gl = np.empty(6 + K)
        for j in range(last - 1, s - 1, -1):
            gl[:] = 0.0
            g = lists[j]
            u, v, a, b, c, o, cut = P[g, PU], P[g, PV], P[g, PA], P[g, PB], P[g, PC], P[g, PO], P[g, PCUT]
            x0, x1, y0, y1 = _box_in_tile(P, g, ox, oy, tw, th)
            for py in range(y0, y1 + 1):
                dy = py - v
                for px in range(x0, x1 + 1):
                    q = (py - oy) * tw + (px - ox)
                    if j >= end[q]:
                        continue
                    dx = px - u
                    m2 = a * dx * dx + 2.0 * b * dx * dy + c * dy * dy
                    if m2 > cut:
                        continue
                    G = math.exp(-0.5 * m2)
                    raw = o * G
                    al = min(ALPHA_MAX, raw)
                    if al < ALPHA_MIN:
                        continue
                    Tq = T[q] / (1.0 - al)   # transmittance before entry j
                    T[q] = Tq
                    w = Tq * al
                    gw = go[q, K]
                    for k in range(4):
                        gk = go[q, k]
                        gw += gk * P[g, PCH + k]
                        gl[6 + k] += w * gk
                    for k in range(C):
                        gk = go[q, 4 + k]
                        gw += gk * F[g, k]
                        gl[10 + k] += w * gk
                    g_al = Tq * gw - S[q] / (1.0 - al)
                    S[q] += w * gw
                    if raw >= ALPHA_MAX:    # clamped: constant, no gradient to the geometry
                        continue
                    g_m2 = -0.5 * al * g_al  # d alpha / d m^2 = -alpha / 2
                    gl[0] -= g_m2 * 2.0 * (a * dx + b * dy)
                    gl[1] -= g_m2 * 2.0 * (b * dx + c * dy)
                    gl[2] += g_m2 * dx * dx
                    gl[3] += g_m2 * 2.0 * dx * dy
                    gl[4] += g_m2 * dy * dy
                    gl[5] += g_al * G
            for c in range(6 + K):
                gE[j, c] = gl[c]


@njit(parallel=True, cache=True, error_model="numpy")
def _project_backward(gE, goff, entry_of, TB, TW, tile_last, order, Q, R, cam, grad):
    """Sum each Gaussian's entry gradients (in list order), chain them through the projection.

    gE [E, 6 + K] by list position (rows of entries past their tile's ``tile_last`` were not written
    and count zero); ``entry_of`` [E] the list position of every slot; TB [n, 4] tile boxes; Q [n, 4]
    packed camera-frame centres and radii. Writes row ``order[j]`` of ``grad`` [N, 8 + C]
    (zero-initialised; culled Gaussians keep zero): dL/d means (3), radius, opacity, rgb (3), features.
    Chunks of ``PACK_CHUNK`` Gaussians first gather and sum their entry rows in a tight loop (rows
    sit in tile order, so the loads are scattered), then run the projection chain on the sums, then
    scatter the results to ``grad``.
    """
    fx, fy = cam[0], cam[1]
    C = grad.shape[1] - 8
    n, D = order.shape[0], gE.shape[1]
    for ch in prange((n + PACK_CHUNK - 1) // PACK_CHUNK):
        j0, j1 = ch * PACK_CHUNK, min(n, (ch + 1) * PACK_CHUNK)
        sums = np.zeros((j1 - j0, D))
        rows = np.empty((j1 - j0, 8 + C))
        for j in range(j0, j1):
            sl = goff[j]
            for ky in range(TB[j, 2], TB[j, 3] + 1):
                for kx in range(TB[j, 0], TB[j, 1] + 1):
                    e = entry_of[sl]
                    sl += 1
                    if e >= tile_last[ky * TW + kx]:
                        continue
                    for c in range(D):
                        sums[j - j0, c] += gE[e, c]
        for j in range(j0, j1):
            acc = sums[j - j0]
            x, y, z, r = Q[j, 0], Q[j, 1], Q[j, 2], Q[j, 3]
            xz, yz = x / z, y / z
            tx = min(max(xz, -cam[7]), cam[8])
            ty = min(max(yz, -cam[9]), cam[10])
            r2z2 = (r / z) ** 2
            cxx = r2z2 * fx * fx * (1.0 + tx * tx) + EPS2D
            cxy = r2z2 * fx * fy * tx * ty
            cyy = r2z2 * fy * fy * (1.0 + ty * ty) + EPS2D
            det = cxx * cyy - cxy * cxy
            # conic (a, b, c) = (cyy, -cxy, cxx) / det  ->  covariance
            ga, gb, gc = acc[2], acc[3], acc[4]
            d2 = det * det
            g_cxx = (-ga * cyy * cyy + gb * cxy * cyy + gc * (det - cxx * cyy)) / d2
            g_cyy = (ga * (det - cyy * cxx) + gb * cxy * cxx - gc * cxx * cxx) / d2
            g_cxy = (2.0 * ga * cxy * cyy - gb * (det + 2.0 * cxy * cxy) + 2.0 * gc * cxx * cxy) / d2
            # covariance -> (r^2 / z^2, tx, ty)
            g_r2z2 = g_cxx * fx * fx * (1.0 + tx * tx) + g_cxy * fx * fy * tx * ty + g_cyy * fy * fy * (1.0 + ty * ty)
            g_tx = r2z2 * (2.0 * g_cxx * fx * fx * tx + g_cxy * fx * fy * ty)
            g_ty = r2z2 * (2.0 * g_cyy * fy * fy * ty + g_cxy * fx * fy * tx)
            if xz != tx:                    # clamped: constant
                g_tx = 0.0
            if yz != ty:
                g_ty = 0.0
            gu, gv = acc[0], acc[1]
            g_x = (gu * fx + g_tx) / z
            g_y = (gv * fy + g_ty) / z
            g_z = acc[9] - (gu * fx * x + g_tx * x + gv * fy * y + g_ty * y) / (z * z) - g_r2z2 * 2.0 * r2z2 / z
            out = rows[j - j0]
            for c in range(3):
                out[c] = R[0, c] * g_x + R[1, c] * g_y + R[2, c] * g_z
            out[3] = g_r2z2 * 2.0 * r / (z * z)
            out[4] = acc[5]
            for c in range(3):
                out[5 + c] = acc[6 + c]
            for c in range(C):
                out[8 + c] = acc[10 + c]
        for j in range(j0, j1):         # scatter to the callers' rows (memory order) in a tight loop
            i = order[j]
            for c in range(8 + C):
                grad[i, c] = rows[j - j0, c]


@njit(parallel=True, cache=True, error_model="numpy")
def _weights(P, offsets, lists, tiles, H, W, t, TW, n_end, starts, pix, gau, wts):
    """Sparse weights of every pixel (rows at ``starts[v * W + u]``, front to back) after :func:`_forward`."""
    for it in prange(tiles.shape[0]):
        tile = tiles[it]
        s = offsets[tile]
        oy, ox = (tile // TW) * t, (tile % TW) * t
        th, tw = min(H - oy, t), min(W - ox, t)
        npix = th * tw
        T = np.ones(npix)
        end = np.empty(npix, np.int64)
        row = np.empty(npix, np.int64)
        last = s
        for q in range(npix):
            py, px = oy + q // tw, ox + q % tw
            end[q] = n_end[py, px]
            row[q] = starts[py * W + px]
            last = max(last, end[q])
        for j in range(s, last):
            g = lists[j]
            u, v, a, b, c, o = P[g, PU], P[g, PV], P[g, PA], P[g, PB], P[g, PC], P[g, PO]
            x0, x1, y0, y1 = _box_in_tile(P, g, ox, oy, tw, th)
            for py in range(y0, y1 + 1):
                dy = py - v
                for px in range(x0, x1 + 1):
                    q = (py - oy) * tw + (px - ox)
                    if j >= end[q]:
                        continue
                    dx = px - u
                    m2 = a * dx * dx + 2.0 * b * dx * dy + c * dy * dy
                    al = min(ALPHA_MAX, o * math.exp(-0.5 * m2))
                    if al < ALPHA_MIN:
                        continue
                    r = row[q]
                    pix[r] = py * W + px
                    gau[r] = g
                    wts[r] = T[q] * al
                    T[q] *= 1.0 - al
                    row[q] = r + 1


# ----------------------------------------------------------------------------------------------
# torch glue
# ----------------------------------------------------------------------------------------------

def threads() -> int:
    """Kernel threads: torch's intra-op thread count, at most numba's pool size."""
    return max(1, min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS))


def _np(x: torch.Tensor) -> np.ndarray:
    """Contiguous numpy view (or copy) of a detached CPU tensor, dtype kept (the kernels read float32 or float64)."""
    return np.ascontiguousarray(x.detach().numpy())


def _np64(x: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(x.detach().to(torch.float64).numpy())


def _camera_consts(camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R [3, 3], t [3], cam [11]) float64 for the kernels; clamp limits as in ``core.project_gaussians``."""
    V = _np64(camera.viewmat)
    fx, fy, cx, cy = (float(k) for k in _np64(camera.K)[[0, 1, 0, 1], [0, 1, 2, 2]])
    W, H = camera.width, camera.height
    tan_x, tan_y = 0.5 * W / fx, 0.5 * H / fy
    lims = [(cx + 0.5) / fx + (FOV_CLAMP - 1) * tan_x, (W - 0.5 - cx) / fx + (FOV_CLAMP - 1) * tan_x,
            (cy + 0.5) / fy + (FOV_CLAMP - 1) * tan_y, (H - 0.5 - cy) / fy + (FOV_CLAMP - 1) * tan_y]
    cam = np.array([fx, fy, cx, cy, W, H, camera.near] + lims, np.float64)
    return np.ascontiguousarray(V[:3, :3]), np.ascontiguousarray(V[:3, 3]), cam


class _Scene:
    """Projection, packing and tile lists of one render (numpy, detached). The projection and packing
    compute in float64; the packed rows P and features F are stored in ``dtype`` (float64 for these
    kernels, float32 for :mod:`pipeline.splat.numba32_backend`)."""

    def __init__(self, means, radius, opacity, rgb, feat, camera: Camera, tile: int, dtype=np.float64):
        self.H, self.W, self.t = camera.height, camera.width, tile
        self.TW, self.TH = (self.W + tile - 1) // tile, (self.H + tile - 1) // tile
        self.N = means.shape[0]
        self.R, tv, self.cam = _camera_consts(camera)
        depth, self.visible = np.empty(self.N), np.empty(self.N, np.bool_)
        _project(means, radius, opacity, self.R, tv, self.cam, depth, self.visible)
        self.order = _depth_order(depth, self.visible)                      # [n] front to back
        n = len(self.order)
        self.P, self.F = np.empty((n, PACK_COLS), dtype), np.empty((n, feat.shape[1]), dtype)
        self.Q = np.empty((n, 4))
        self.TB = np.empty((n, 4), np.int64)
        counts = np.zeros(((n + PACK_CHUNK - 1) // PACK_CHUNK, self.TW * self.TH), np.int64)
        _pack(means, radius, opacity, rgb, feat, self.order, self.R, tv, self.cam, tile, self.TW,
              self.P, self.F, self.Q, self.TB, counts)
        self.offsets, start, self.goff = _scan(self.TB, counts)
        E = int(self.offsets[-1])
        self.lists, self.entry_of = np.empty(E, np.int64), np.empty(E, np.int64)
        _fill(self.TB, self.TW, start, self.goff, self.lists, self.entry_of)
        self.tiles = _tile_order(self.TW, self.TH, threads())

    @property
    def geometry(self):
        return self.offsets, self.lists, self.tiles, self.H, self.W, self.t, self.TW


class _Render(torch.autograd.Function):
    """(means, rgb, radius, opacity, features) -> image [H, W, K + 1] (rgb, depth, features, silhouette)."""

    @staticmethod
    def forward(ctx, means, rgb, radius, opacity, features, camera: Camera, tile: int):
        numba.set_num_threads(threads())
        feat = _np(features) if features is not None else np.empty((means.shape[0], 0), _np(means).dtype)
        sc = _Scene(_np(means), _np(radius), _np(opacity), _np(rgb), feat, camera, tile)
        K = 4 + sc.F.shape[1]
        out = np.empty((sc.H, sc.W, K + 1), feat.dtype)
        t_final = np.empty((sc.H, sc.W))
        n_end = np.empty((sc.H, sc.W), np.int64)
        count = np.empty((sc.H, sc.W), np.int64)
        _forward(sc.P, sc.F, *sc.geometry, out, t_final, n_end, count)
        ctx.state = (sc, t_final, n_end, features is not None)
        visible, n_end_t, count_t = (torch.from_numpy(a) for a in (sc.visible, n_end, count))
        ctx.mark_non_differentiable(visible, n_end_t, count_t)
        return torch.from_numpy(out), visible, n_end_t, count_t, sc

    @staticmethod
    def backward(ctx, grad_img, *_):
        sc, t_final, n_end, has_feat = ctx.state
        numba.set_num_threads(threads())
        K = 4 + sc.F.shape[1]
        gE = np.empty((len(sc.lists), 6 + K))                               # [E, 6 + K] by list position
        tile_last = np.empty(sc.TW * sc.TH, np.int64)
        go = _np(grad_img)                                                  # [H, W, K + 1]
        _backward(sc.P, sc.F, *sc.geometry, go, t_final, n_end, gE, tile_last)
        grad = np.zeros((sc.N, 4 + K), go.dtype)                            # [N, 8 + C], input dtype
        _project_backward(gE, sc.goff, sc.entry_of, sc.TB, sc.TW, tile_last, sc.order, sc.Q, sc.R, sc.cam, grad)
        g = torch.from_numpy(grad)
        g_feat = g[:, 8:] if has_feat else None
        return g[:, :3], g[:, 5:8], g[:, 3], g[:, 4], g_feat, None, None


def render_numba(means, rgb, radius, opacity, camera: Camera, features=None, return_weights=False,
                 tile_size: int = DEFAULT_TILE) -> RenderOutput:
    """Compiled CPU render; same arguments and output as :func:`pipeline.splat.render`.

    ``tile_size``: square tile side in pixels (the unit of parallel work and of the Gaussian lists).
    """
    dt = means.dtype
    img, visible, n_end, count, sc = _Render.apply(means, rgb.to(dt), radius.to(dt), opacity.to(dt),
                                                   None if features is None else features.to(dt), camera, int(tile_size))
    weights = _pixel_weights(sc, n_end, count, dt) if return_weights else None
    return RenderOutput.from_channels(img, features is not None, visible, weights)


def _pixel_weights(sc: _Scene, n_end, count, dtype, fill=None, weight_dtype=np.float64) -> PixelWeights:
    """:class:`PixelWeights` grouped by pixel (raster order), front to back within a pixel.

    ``fill(starts, pix, gau, wts)`` writes the rows (default: :func:`_weights` on this scene; the float32
    kernels pass their own, which repeats their forward's arithmetic)."""
    counts = count.numpy().reshape(-1)                                      # [H * W]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    M = int(counts.sum())
    pix, gau, wts = np.empty(M, np.int64), np.empty(M, np.int64), np.empty(M, weight_dtype)
    numba.set_num_threads(threads())
    if fill is None:
        _weights(sc.P, *sc.geometry, n_end.numpy(), starts, pix, gau, wts)
    else:
        fill(starts, pix, gau, wts)
    gauss = torch.from_numpy(sc.order[gau])                                 # index into the caller's means
    return PixelWeights(torch.from_numpy(pix), gauss, torch.from_numpy(wts).to(dtype), sc.H, sc.W)
