"""Compiled CPU kernels (numba) of the memory stage's frozen-geometry feature splatting.

The geometry is frozen while the memory learns its features, so every feature image is the sparse
product ``F(p) = sum_r w_r f_{g_r}`` over cached compositing weights (:class:`pipeline.memory.render.WeightCache`),
with the rows grouped by pixel and per-pixel offsets. :func:`splat_rows` computes it (and its backward),
:func:`label_pairs` the per-pixel label silhouettes, :func:`compact_rows` drops weights below a floor.
Their torch references live in :mod:`pipeline.memory.render`; sums run in a fixed order, so the results
do not depend on the thread count. ``cache=True`` keeps the compiled code next to this module
(``python -m pipeline.splat.warmup`` compiles it at install time).
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from numba import njit, prange

from pipeline.splat.numba_backend import threads


@njit(parallel=True, cache=True, error_model="numpy")
def _splat_rows(indptr, gauss, wts, F, out):
    """out [P, C] = per pixel p, sum over its rows r (``indptr[p]:indptr[p + 1]``) of wts[r] F[gauss[r]] (float64 sums)."""
    C = F.shape[1]
    for p in prange(indptr.shape[0] - 1):
        acc = np.zeros(C)
        for r in range(indptr[p], indptr[p + 1]):
            w = np.float64(wts[r])
            g = gauss[r]
            for c in range(C):
                acc[c] += w * F[g, c]
        for c in range(C):
            out[p, c] = acc[c]


@njit(cache=True, error_model="numpy")
def _scatter_rows(pixel, gauss, wts, G, out):
    """out [N, C] += wts[r] G[pixel[r]] at row gauss[r], rows in order (serial: deterministic)."""
    for r in range(pixel.shape[0]):
        w = np.float64(wts[r])
        p, g = pixel[r], gauss[r]
        for c in range(G.shape[1]):
            out[g, c] += w * G[p, c]


class _SplatRows(torch.autograd.Function):
    @staticmethod
    def forward(ctx, features, pixel, gauss, weight, indptr):
        F = np.ascontiguousarray(features.detach().numpy())
        out = np.empty((len(indptr) - 1, F.shape[1]), F.dtype)
        numba.set_num_threads(threads())
        _splat_rows(indptr.numpy(), gauss.numpy(), weight.numpy(), F, out)
        ctx.save_for_backward(pixel, gauss, weight)
        ctx.n = features.shape[0]
        return torch.from_numpy(out)

    @staticmethod
    def backward(ctx, grad):
        pixel, gauss, weight = ctx.saved_tensors
        out = np.zeros((ctx.n, grad.shape[1]))
        _scatter_rows(pixel.numpy(), gauss.numpy(), weight.numpy(), np.ascontiguousarray(grad.numpy()), out)
        return torch.from_numpy(out).to(grad.dtype), None, None, None, None


def splat_rows(features: torch.Tensor, pixel: torch.Tensor, gaussian: torch.Tensor, weight: torch.Tensor,
               indptr: torch.Tensor) -> torch.Tensor:
    """Compiled ``F(p) = sum_r weight[r] features[gaussian[r]]`` over the rows of pixel p, differentiable in ``features``.

    features [N, C] (CPU, float32/64); pixel, gaussian [M] int32 with the rows grouped by pixel in
    increasing order; weight [M] float32; indptr [P + 1] int64 row offsets of every pixel
    (``pixel[indptr[p]:indptr[p + 1]] == p``). Returns [P, C] in the dtype of ``features``. Sums are
    float64 per pixel (forward) and per Gaussian in row order (backward), so the result does not
    depend on the thread count. The reference is the ``index_add`` of
    :meth:`pipeline.memory.render.WeightCache.splat_reference`.
    """
    return _SplatRows.apply(features, pixel, gaussian, weight, indptr)


@njit(cache=True, error_model="numpy")
def _label_pairs(indptr, gauss, wts, labels, threshold):
    """(pixel, label) pairs whose summed weight > threshold, ascending (pixel, label); rows grouped by pixel.

    Per pixel, the weights of its rows are summed per label (label < 0 ignored) in row order in
    float32, as the reference's ``index_add`` into a float32 image does, and compared with the
    float32 threshold.
    """
    M = gauss.shape[0]
    pix, lab = np.empty(M, np.int64), np.empty(M, np.int64)
    most = 0
    for p in range(indptr.shape[0] - 1):
        most = max(most, indptr[p + 1] - indptr[p])
    ls, ws = np.empty(most, np.int64), np.empty(most, np.float32)
    thr = np.float32(threshold)
    n = 0
    for p in range(indptr.shape[0] - 1):
        m = 0
        for r in range(indptr[p], indptr[p + 1]):
            lb = labels[gauss[r]]
            if lb < 0:
                continue
            k = 0
            while k < m and ls[k] != lb:
                k += 1
            if k == m:
                ls[m], ws[m] = lb, wts[r]
                m += 1
            else:
                ws[k] += wts[r]
        for k in range(1, m):                   # insertion sort by label (few labels per pixel)
            lk, wk = ls[k], ws[k]
            j = k
            while j > 0 and ls[j - 1] > lk:
                ls[j], ws[j] = ls[j - 1], ws[j - 1]
                j -= 1
            ls[j], ws[j] = lk, wk
        for k in range(m):
            if ws[k] > thr:
                pix[n], lab[n] = p, ls[k]
                n += 1
    return pix[:n], lab[:n]


def label_pairs(pixel_indptr: torch.Tensor, gaussian: torch.Tensor, weight: torch.Tensor, labels: torch.Tensor,
                threshold: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Compiled (pixel [S], label [S]) int64 pairs whose per-pixel label silhouette exceeds ``threshold``.

    Rows grouped by pixel (``pixel_indptr`` [P + 1] int64 offsets), gaussian [M] int32, weight [M]
    float32, labels [N] int (-1 = none). The reference is ``torch.unique`` over (pixel, label) keys
    in :meth:`pipeline.memory.render.WeightCache.label_pairs_reference`.
    """
    pix, lab = _label_pairs(pixel_indptr.numpy(), gaussian.numpy(), weight.numpy(),
                            np.ascontiguousarray(labels.long().numpy()), float(threshold))
    return torch.from_numpy(pix), torch.from_numpy(lab)


@njit(cache=True, error_model="numpy")
def _compact_rows(pixel, gauss, wts, min_weight, P):
    """Rows with weight > min_weight as (pixel int32, gaussian int32, weight float32, indptr [P + 1] int64).

    ``pixel`` must be grouped by pixel in increasing order (checked: returns an empty indptr otherwise).
    """
    M = pixel.shape[0]
    indptr = np.zeros(P + 1, np.int64)
    for r in range(M):
        if r > 0 and pixel[r] < pixel[r - 1]:
            return np.empty(0, np.int32), np.empty(0, np.int32), np.empty(0, np.float32), np.empty(0, np.int64)
        if wts[r] > min_weight:
            indptr[pixel[r] + 1] += 1
    for p in range(P):
        indptr[p + 1] += indptr[p]
    n = indptr[P]
    pix, gau, w = np.empty(n, np.int32), np.empty(n, np.int32), np.empty(n, np.float32)
    k = 0
    for r in range(M):
        if wts[r] > min_weight:
            pix[k], gau[k], w[k] = pixel[r], gauss[r], wts[r]
            k += 1
    return pix, gau, w, indptr


def compact_rows(pixel: torch.Tensor, gaussian: torch.Tensor, weight: torch.Tensor, min_weight: float, num_pixels: int):
    """Compiled filter of sparse weight rows grouped by pixel: (pixel int32, gaussian int32, weight
    float32 [M'], indptr int64 [P + 1]) of the rows with ``weight > min_weight``; None when the rows
    are not grouped by increasing pixel."""
    out = _compact_rows(pixel.numpy(), gaussian.numpy(), np.ascontiguousarray(weight.detach().numpy()),
                        float(min_weight), int(num_pixels))
    if len(out[3]) == 0:
        return None
    return tuple(torch.from_numpy(a) for a in out)
