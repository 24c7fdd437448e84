"""Compiled CPU rasteriser (numba): per-tile front-to-back compositing and the 3DGS backward.

Same semantics as the dense reference (see the :mod:`pipeline.splat.rasterize` docstring); the
projection (``pipeline.splat.core.project_gaussians``) stays in torch autograd, O(N), and the
kernels below replace the O(pairs) part.

Algorithm (the CUDA kernels of 3DGS / gsplat, written for CPU cores)
--------------------------------------------------------------------
1. Binning (:func:`_bin_count`, :func:`_bin_fill`, serial, O(entries)): each on-screen Gaussian,
   taken front to back, is appended to the list of every ``tile_size`` x ``tile_size`` tile its
   footprint box (the exact ``alpha >= 1/255`` bound, ``core.footprint_extent``) overlaps, so every
   tile list is already sorted by depth (no per-tile sort).
2. Forward (:func:`_forward`, ``prange`` over tiles): per pixel, walk the tile list front to back,
   ``alpha = min(0.99, o exp(-m^2/2))``, skip ``alpha < 1/255``, stop before ``T (1 - alpha) <= 1e-4``,
   accumulate ``w = T alpha`` times every channel (colour, depth, features) and the silhouette. Per
   pixel it keeps the final transmittance, the end of the walked part of the list and the number of
   contributions (for ``return_weights``).
3. Backward (:func:`_backward`, ``prange`` over tiles): per pixel, walk the list back to front from
   that end, recovering ``T_i = T_{i+1} / (1 - alpha_i)`` and carrying the suffix sum
   ``S_i = sum_{j > i} w_j g_j`` (``g = dL/dw``): ``dL/dalpha_i = T_i g_i - S_i / (1 - alpha_i)``,
   chained through the clamp (inactive where ``o G >= 0.99``), the exponential and the conic to
   ``(u, v, a, b, c, o)``. Gradients go to one slot per list *entry* (no two tiles share a slot, so
   no atomics and no per-thread copies) and are summed per Gaussian in list order by
   :func:`_reduce`: the result does not depend on the thread count or the scheduling.

All arithmetic is float64 inside the kernels whatever the input dtype (the scalar loops cost the
same), so float32 renders match the float64 dense reference to float32 rounding. ``cache=True``
keeps the compiled machine code in ``pipeline/splat/__pycache__`` (one signature per kernel, as
inputs are always converted to float64 / int64), so only the very first call on a machine pays the
compile time (measured in ``benchmarks/bench_raster.py``).

Threads: the kernels use ``min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS)`` threads,
so ``runtime.torch_threads`` (or ``OMP_NUM_THREADS``, which the joblib launcher sets per job) sizes
both libraries and two Hydra jobs side by side do not oversubscribe the cores.
"""

from __future__ import annotations

import math
import os

import numba
import numpy as np
import torch
from numba import njit, prange

from pipeline.splat.core import (ALPHA_MAX, ALPHA_MIN, T_MIN, Camera, PixelWeights, RenderOutput,
                                 footprint_extent, on_screen, project_gaussians)

if "NUMBA_THREADING_LAYER" not in os.environ:
    # numba's own thread pool: its OpenMP layer loads a second OpenMP runtime next to torch's, whose
    # spinning threads made torch's ops ~15x slower in CPU time after the first kernel (measured); TBB
    # here is too old for numba. The workqueue layer does not allow two Python threads to launch
    # kernels at the same time (the pipeline renders from one thread).
    numba.config.THREADING_LAYER = "workqueue"

DEFAULT_TILE = 8   # tile side in pixels (benchmarks/bench_raster.py tile sweep at 160x120, 1-3 px Gaussians)


# ----------------------------------------------------------------------------------------------
# kernels (float64 / int64 arrays only: one compiled signature each)
# ----------------------------------------------------------------------------------------------

@njit(cache=True)
def _tile_box(u, v, e, H, W, t):
    """Tile index range (tx0, tx1, ty0, ty1), inclusive, of the pixel box |x - u| <= e, |y - v| <= e."""
    m = e * (1.0 + 1e-4) + 1e-3                       # margin against rounding at the boundary (as tiles.py)
    x0 = min(max(np.ceil(u - m), 0.0), W - 1.0)
    x1 = min(max(np.floor(u + m), 0.0), W - 1.0)
    y0 = min(max(np.ceil(v - m), 0.0), H - 1.0)
    y1 = min(max(np.floor(v + m), 0.0), H - 1.0)
    return int(x0) // t, int(x1) // t, int(y0) // t, int(y1) // t


@njit(cache=True)
def _bin_count(uv, ext, H, W, t, TW, TH):
    """Per-tile list offsets [TW * TH + 1] of the footprint boxes (uv [n, 2] pixels, ext [n] half-size)."""
    offsets = np.zeros(TW * TH + 1, np.int64)
    for i in range(uv.shape[0]):
        tx0, tx1, ty0, ty1 = _tile_box(uv[i, 0], uv[i, 1], ext[i], H, W, t)
        for ty in range(ty0, ty1 + 1):
            for tx in range(tx0, tx1 + 1):
                offsets[ty * TW + tx + 1] += 1
    for k in range(TW * TH):
        offsets[k + 1] += offsets[k]
    return offsets


@njit(cache=True)
def _bin_fill(uv, ext, H, W, t, TW, offsets):
    """Entries [E] int64 (index into uv), tile-major, front to back within a tile (uv is depth sorted)."""
    lists = np.empty(offsets[-1], np.int64)
    pos = offsets[:-1].copy()
    for i in range(uv.shape[0]):
        tx0, tx1, ty0, ty1 = _tile_box(uv[i, 0], uv[i, 1], ext[i], H, W, t)
        for ty in range(ty0, ty1 + 1):
            for tx in range(tx0, tx1 + 1):
                k = ty * TW + tx
                lists[pos[k]] = i
                pos[k] += 1
    return lists


@njit(cache=True, error_model="numpy")
def _gather(P, A, lists, s, e):
    """Contiguous copies of the tile's Gaussians: params [e - s, 7] (the 6 of P, then the m^2 cutoff), attrs [e - s, K].

    Cutoff: ``o exp(-m^2 / 2) >= 1/255`` needs ``m^2 <= 2 ln(255 o)``; pixels beyond it (plus a
    1e-9 relative margin, so the exact test below still decides every borderline case) skip the exp.
    """
    Pl = np.empty((e - s, 7))
    Al = np.empty((e - s, A.shape[1]))
    for j in range(s, e):
        g = lists[j]
        for c in range(6):
            Pl[j - s, c] = P[g, c]
        Pl[j - s, 6] = 2.0 * math.log(P[g, 5] / ALPHA_MIN) * (1.0 + 1e-9) + 1e-9
        for c in range(A.shape[1]):
            Al[j - s, c] = A[g, c]
    return Pl, Al


@njit(parallel=True, cache=True, error_model="numpy")
def _forward(P, A, offsets, lists, H, W, t, TW, out, t_final, n_end, count):
    """Composite every tile front to back.

    P [n, 6] (u, v, conic a, b, c, opacity); A [n, K] channels; out [H, W, K + 1] (channels,
    silhouette); t_final [H, W] final transmittance; n_end [H, W] end (exclusive, entry index) of
    the walked list; count [H, W] contributions (alpha >= 1/255 before the stop).
    """
    K = A.shape[1]
    for tile in prange(len(offsets) - 1):
        s, e = offsets[tile], offsets[tile + 1]
        Pl, Al = _gather(P, A, lists, s, e)
        ty, tx = tile // TW, tile % TW
        acc = np.empty(K + 1)
        for py in range(ty * t, min(H, ty * t + t)):
            for px in range(tx * t, min(W, tx * t + t)):
                acc[:] = 0.0
                T = 1.0
                end = s
                cnt = 0
                for j in range(e - s):
                    dx = px - Pl[j, 0]
                    dy = py - Pl[j, 1]
                    m2 = Pl[j, 2] * dx * dx + 2.0 * Pl[j, 3] * dx * dy + Pl[j, 4] * dy * dy
                    if m2 > Pl[j, 6]:
                        continue
                    al = min(ALPHA_MAX, Pl[j, 5] * math.exp(-0.5 * m2))
                    if al < ALPHA_MIN:
                        continue
                    t_next = T * (1.0 - al)
                    if t_next <= T_MIN:
                        break
                    w = T * al
                    for k in range(K):
                        acc[k] += w * Al[j, k]
                    acc[K] += w
                    T = t_next
                    end = s + j + 1
                    cnt += 1
                for k in range(K + 1):
                    out[py, px, k] = acc[k]
                t_final[py, px] = T
                n_end[py, px] = end
                count[py, px] = cnt


@njit(parallel=True, cache=True, error_model="numpy")
def _backward(P, A, offsets, lists, H, W, t, TW, grad_out, t_final, n_end, gP, gA):
    """3DGS backward: per pixel back to front with the suffix sum; gradients into per-entry slots.

    grad_out [H, W, K + 1] dL/d(channels, silhouette); gP [E, 6] dL/d(u, v, a, b, c, o) and gA [E, K]
    dL/d channels per list entry (zero-initialised; summed per Gaussian by :func:`_reduce`).
    """
    K = A.shape[1]
    for tile in prange(len(offsets) - 1):
        s = offsets[tile]
        e = offsets[tile + 1]
        Pl, Al = _gather(P, A, lists, s, e)
        ty, tx = tile // TW, tile % TW
        for py in range(ty * t, min(H, ty * t + t)):
            for px in range(tx * t, min(W, tx * t + t)):
                T = t_final[py, px]            # transmittance after the current entry
                S = 0.0                        # sum_{j > i} w_j dL/dw_j
                g_sil = grad_out[py, px, K]
                for j in range(n_end[py, px] - s - 1, -1, -1):
                    dx = px - Pl[j, 0]
                    dy = py - Pl[j, 1]
                    a, b, c, o = Pl[j, 2], Pl[j, 3], Pl[j, 4], Pl[j, 5]
                    m2 = a * dx * dx + 2.0 * b * dx * dy + c * dy * dy
                    if m2 > Pl[j, 6]:
                        continue
                    G = math.exp(-0.5 * m2)
                    raw = o * G
                    al = min(ALPHA_MAX, raw)
                    if al < ALPHA_MIN:
                        continue
                    T = T / (1.0 - al)         # transmittance before entry j
                    w = T * al
                    gw = g_sil
                    for k in range(K):
                        gk = grad_out[py, px, k]
                        gw += gk * Al[j, k]
                        gA[s + j, k] += w * gk
                    g_al = T * gw - S / (1.0 - al)
                    S += w * gw
                    if raw >= ALPHA_MAX:       # clamped: constant, no gradient to the geometry
                        continue
                    g_m2 = -0.5 * al * g_al    # d alpha / d m^2 = -alpha / 2
                    gP[s + j, 0] -= g_m2 * 2.0 * (a * dx + b * dy)
                    gP[s + j, 1] -= g_m2 * 2.0 * (b * dx + c * dy)
                    gP[s + j, 2] += g_m2 * dx * dx
                    gP[s + j, 3] += g_m2 * 2.0 * dx * dy
                    gP[s + j, 4] += g_m2 * dy * dy
                    gP[s + j, 5] += g_al * G


@njit(cache=True, error_model="numpy")
def _reduce(lists, g_entry, n):
    """Sum per-entry gradients [E, C] into per-Gaussian [n, C], in entry order (deterministic)."""
    out = np.zeros((n, g_entry.shape[1]))
    for j in range(len(lists)):
        g = lists[j]
        for c in range(g_entry.shape[1]):
            out[g, c] += g_entry[j, c]
    return out


@njit(parallel=True, cache=True, error_model="numpy")
def _weights(P, offsets, lists, H, W, t, TW, n_end, starts, pix, gau, wts):
    """Sparse weights of every pixel (rows at ``starts[v * W + u]``, front to back) after :func:`_forward`."""
    for tile in prange(len(offsets) - 1):
        s = offsets[tile]
        ty, tx = tile // TW, tile % TW
        for py in range(ty * t, min(H, ty * t + t)):
            for px in range(tx * t, min(W, tx * t + t)):
                p = py * W + px
                r = starts[p]
                T = 1.0
                for j in range(s, n_end[py, px]):
                    g = lists[j]
                    dx = px - P[g, 0]
                    dy = py - P[g, 1]
                    m2 = P[g, 2] * dx * dx + 2.0 * P[g, 3] * dx * dy + P[g, 4] * dy * dy
                    al = min(ALPHA_MAX, P[g, 5] * math.exp(-0.5 * m2))
                    if al < ALPHA_MIN:
                        continue
                    pix[r] = p
                    gau[r] = g
                    wts[r] = T * al
                    T *= 1.0 - al
                    r += 1


# ----------------------------------------------------------------------------------------------
# torch glue
# ----------------------------------------------------------------------------------------------

def threads() -> int:
    """Kernel threads: torch's intra-op thread count, at most numba's pool size."""
    return max(1, min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS))


class _Binning:
    """Tile lists of one render (numpy, detached)."""

    def __init__(self, uv: np.ndarray, ext: np.ndarray, H: int, W: int, tile: int):
        self.H, self.W, self.t = H, W, tile
        self.TW, self.TH = (W + tile - 1) // tile, (H + tile - 1) // tile
        self.offsets = _bin_count(uv, ext, H, W, tile, self.TW, self.TH)   # [TW * TH + 1]
        self.lists = _bin_fill(uv, ext, H, W, tile, self.TW, self.offsets)  # [E]

    @property
    def geometry(self):
        return self.offsets, self.lists, self.H, self.W, self.t, self.TW


def _np64(x: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(x.detach().to(torch.float64).numpy())


class _Composite(torch.autograd.Function):
    """params [n, 6] (u, v, a, b, c, opacity), attrs [n, K] -> image [H, W, K + 1] (channels, silhouette)."""

    @staticmethod
    def forward(ctx, params, attrs, binning: _Binning):
        P, A = _np64(params), _np64(attrs)
        H, W = binning.H, binning.W
        out = np.empty((H, W, A.shape[1] + 1))
        t_final = np.empty((H, W))
        n_end = np.empty((H, W), np.int64)
        count = np.empty((H, W), np.int64)
        numba.set_num_threads(threads())
        _forward(P, A, *binning.geometry, out, t_final, n_end, count)
        ctx.state = (P, A, binning, t_final, n_end)
        n_end_t, count_t = torch.from_numpy(n_end), torch.from_numpy(count)
        ctx.mark_non_differentiable(n_end_t, count_t)
        return torch.from_numpy(out).to(params.dtype), n_end_t, count_t

    @staticmethod
    def backward(ctx, grad_img, _g_end, _g_count):
        P, A, binning, t_final, n_end = ctx.state
        G = np.ascontiguousarray(grad_img.to(torch.float64).numpy())
        E, n, K = len(binning.lists), P.shape[0], A.shape[1]
        gP, gA = np.zeros((E, 6)), np.zeros((E, K))
        numba.set_num_threads(threads())
        _backward(P, A, *binning.geometry, G, t_final, n_end, gP, gA)
        dt = grad_img.dtype
        g_params = torch.from_numpy(_reduce(binning.lists, gP, n)).to(dt)
        g_attrs = torch.from_numpy(_reduce(binning.lists, gA, n)).to(dt) if ctx.needs_input_grad[1] else None
        return g_params, g_attrs, None


def render_numba(means, rgb, radius, opacity, camera: Camera, features=None, return_weights=False,
                 tile_size: int = DEFAULT_TILE) -> RenderOutput:
    """Compiled CPU render; same arguments and output as :func:`pipeline.splat.render`.

    ``tile_size``: square tile side in pixels (the unit of parallel work and of the Gaussian lists).
    """
    H, W = camera.height, camera.width
    proj = project_gaussians(means, radius, camera)
    ext = footprint_extent(proj, opacity)
    visible = on_screen(proj, ext, camera)
    vis = torch.nonzero(visible).squeeze(1)
    vis = vis.index_select(0, torch.argsort(proj.depth.detach().index_select(0, vis), stable=True))   # [n] front to back
    # one gather each (index_select: several times faster than advanced indexing on CPU, also backward)
    parts = [rgb, proj.depth[:, None]] + ([features] if features is not None else [])
    attrs = torch.cat([p.to(means.dtype) for p in parts], 1).index_select(0, vis)     # [n, 4 + C]
    params = torch.cat([proj.means2d, proj.conic, opacity.to(means.dtype)[:, None]], 1).index_select(0, vis)  # [n, 6]
    binning = _Binning(_np64(params[:, :2]), _np64(ext.index_select(0, vis)), H, W, int(tile_size))
    img, n_end, count = _Composite.apply(params, attrs, binning)           # [H, W, K + 1]
    weights = _pixel_weights(params, binning, n_end, count, vis) if return_weights else None
    return RenderOutput.from_channels(img, features is not None, visible, weights)


def _pixel_weights(params, binning: _Binning, n_end, count, vis) -> PixelWeights:
    """:class:`PixelWeights` grouped by pixel (raster order), front to back within a pixel."""
    counts = count.numpy().reshape(-1)                                      # [H * W]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    M = int(counts.sum())
    pix, gau, wts = np.empty(M, np.int64), np.empty(M, np.int64), np.empty(M)
    _weights(_np64(params), *binning.geometry, n_end.numpy(), starts, pix, gau, wts)
    gauss = vis[torch.from_numpy(gau)]                                       # index into the caller's means
    return PixelWeights(torch.from_numpy(pix), gauss, torch.from_numpy(wts).to(params.dtype), binning.H, binning.W)
