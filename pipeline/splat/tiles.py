"""Fast tiled rasteriser in pure PyTorch (CPU or GPU), with an analytic backward.

Same semantics as the dense reference (see the :mod:`pipeline.splat.rasterize` docstring).

Algorithm
---------
1. Project every Gaussian (autograd, O(N)); keep those on screen, sorted front to back by depth.
2. Binning, once per render, no Python loop over tiles or Gaussians: each Gaussian's footprint box
   (the exact ``alpha >= 1/255`` bound, :func:`footprint_extent`) is expanded into (tile, Gaussian)
   *entries* with ``repeat_interleave``; entries are stably sorted by tile id (so they stay front to
   back inside a tile) and per-tile offsets come from ``bincount``/``cumsum``. Every tile list is
   bounded to its ``max_per_tile`` nearest Gaussians.
3. Block layout: each tile's list is padded to a multiple of ``block`` rows, giving blocks
   ``[block, t*t]`` (row = entry, column = pixel of the tile) that each belong to one tile. The
   Gaussian exponent at a pixel is a quadratic polynomial in the pixel offset from the tile centre,
   so ``q = log(o) - m^2 / 2`` for a whole block is one ``[block, 6] @ [6, t*t]`` matmul with the
   monomial basis ``(1, x, y, x^2, xy, y^2)``; no per-pair gathers, no per-pair sort.
4. Compositing walks block *ranks* front to back (rank k = the k-th block of every tile, batched):
   the transmittance is a prefix sum of ``log(1 - alpha)`` (a lower-triangular ``[block, block]``
   matmul inside the block plus the tile's running log-transmittance), and every channel (colour,
   depth, features and a column of ones for the silhouette) is accumulated with one batched matmul
   ``w^T @ attrs``. A tile leaves the loop once all its pixels have terminated (T < 1e-4), so
   Gaussians hidden behind opaque surfaces cost almost nothing; only live blocks are kept.
5. Backward (:class:`_Composite`): the 3DGS gradient ``dL/dalpha_i = T_i g_i - S_i / (1 - alpha_i)``
   with ``g_i = dL/dw_i`` (a batched matmul) and the per-pixel suffix sum ``S_i = sum_{j>i} w_j g_j``
   (strict upper-triangular matmul plus a running per-tile sum, ranks back to front), chained
   analytically through the clamp, the exp and the polynomial coefficients to the per-Gaussian
   (u, v, conic, log opacity); autograd carries those O(N) quantities back to means, radius and opacity.

Cost is O(live blocks x block x t^2) plus O(entries) for the binning; memory for the backward is a
few float32 arrays per live block. Wide features (e.g. C = 200 one-hot labels under no_grad) go
through the same batched matmul; for one-hot labels ``return_weights=True`` with
:func:`pipeline.splat.splat_labels` costs O(contributions) independent of the number of labels.
Pixels of border tiles outside the image are computed and cropped (pixel columns are independent).
"""

from __future__ import annotations

import math

import torch

from pipeline.splat.core import (ALPHA_MAX, ALPHA_MIN, T_MIN, Camera, PixelWeights, RenderOutput,
                                      footprint_extent, on_screen, project_gaussians)

LOG_T_MIN = math.log(T_MIN)
LOG_ALPHA_MIN = math.log(ALPHA_MIN)
DEFAULT_TILE = 4            # tile side in pixels (benchmarked: 4 beats 2, 8 and 16 for 1-3 px Gaussians)
DEFAULT_BLOCK = 32          # rows per scan block (entries of a tile are padded to a multiple)
DEFAULT_MAX_PER_TILE = 4096  # bound on each tile's list (nearest first)
PAD_EXPONENT = -1e4         # exponent of padding rows (alpha = 0)


def _take(x, idx):
    """``x[idx]`` along dim 0 via ``index_select`` (several times faster than advanced indexing on CPU)."""
    return x.index_select(0, idx.reshape(-1)).view(*idx.shape, *x.shape[1:])


class _Layout:
    """Binning of one render: entries sorted by tile, padded into blocks (integer/detached tensors)."""

    def __init__(self, means2d, extent, H, W, tile, block, max_per_tile):
        dev = means2d.device
        t = tile
        TW, TH = (W + t - 1) // t, (H + t - 1) // t
        u, v = means2d.detach().unbind(-1)
        e = extent * (1 + 1e-4) + 1e-3                                    # margin against rounding at the boundary
        i32 = torch.int32                                                    # int32 halves the memory traffic
        x_lo = torch.ceil(u - e).clamp(0, W - 1).to(i32)
        x_hi = torch.floor(u + e).clamp(0, W - 1).to(i32)
        y_lo = torch.ceil(v - e).clamp(0, H - 1).to(i32)
        y_hi = torch.floor(v + e).clamp(0, H - 1).to(i32)
        tx0, ty0 = x_lo // t, y_lo // t
        ntx = x_hi // t - tx0 + 1
        counts = ntx * (y_hi // t - ty0 + 1)                                # [n] tiles per Gaussian
        n = len(u)
        g = torch.repeat_interleave(torch.arange(n, device=dev, dtype=i32), counts)   # [E] visible index (depth rank)
        local = torch.arange(len(g), device=dev, dtype=i32) - _take(torch.cumsum(counts, 0, dtype=i32) - counts, g)
        ntx_g = _take(ntx, g)
        tile_id = (_take(ty0, g) + local // ntx_g) * TW + _take(tx0, g) + local % ntx_g
        tile_id, order = torch.sort(tile_id, stable=True)                    # stable: front to back in a tile
        g = _take(g, order)
        T = TW * TH
        tcount = torch.bincount(tile_id, minlength=T)
        tstart = torch.cumsum(tcount, 0) - tcount
        rank = torch.arange(len(g), device=dev) - _take(tstart, tile_id)
        if max_per_tile is not None and len(g) and int(tcount.max()) > max_per_tile:
            keep = rank < max_per_tile
            g, tile_id, rank = g[keep], tile_id[keep], rank[keep]
            tcount = torch.bincount(tile_id, minlength=T)
        nblk = (tcount + block - 1) // block                                 # [T] blocks per tile
        bstart = torch.cumsum(nblk, 0) - nblk
        self.block_tile = torch.repeat_interleave(torch.arange(T, device=dev), nblk)   # [nb]
        self.block_first = _take(bstart, self.block_tile)                           # [nb] first block of the same tile
        self.nb = int(nblk.sum())
        self.n = n
        row_g = torch.full((self.nb * block,), n, dtype=torch.long, device=dev)   # n = padding (dummy Gaussian)
        row_g.index_copy_(0, _take(bstart, tile_id) * block + rank, g.long())
        self.row_g = row_g.view(self.nb, block)                              # [nb, B] visible index per row
        brank = torch.arange(self.nb, device=dev) - self.block_first          # [nb] block rank within its tile
        self.rank_order = torch.argsort(brank, stable=True)                   # rank-major, tiles ascending
        rc = torch.bincount(brank, minlength=1) if self.nb else torch.zeros(0, dtype=torch.long)
        self.rank_offsets = [0] + torch.cumsum(rc, 0).tolist() if self.nb else [0]
        self.R = self.nb * block
        lp = torch.arange(t * t, device=dev)
        half = (t - 1) / 2.0
        self.lx, self.ly = (lp % t).double() - half, (lp // t).double() - half   # [t*t] offsets from tile centre
        self.cx = ((self.block_tile % TW) * t).double() + half                # [nb] tile centre (pixels)
        self.cy = ((self.block_tile // TW) * t).double() + half
        self.t, self.block, self.H, self.W, self.TW, self.TH = t, block, H, W, TW, TH

    def basis(self, dtype):
        """[6, t*t] monomials (1, x, y, x^2, xy, y^2) of the pixel offset from the tile centre."""
        x, y = self.lx, self.ly
        return torch.stack([torch.ones_like(x), x, y, x * x, x * y, y * y]).to(dtype)

    def tiles_to_image(self, x):
        """[T, t*t, K] tile-major -> [H, W, K] raster.

        Border tiles may stick out of the image; those pixels are computed (pixel columns are
        independent) and cropped here, so they receive no gradient.
        """
        t = self.t
        img = x.view(self.TH, self.TW, t, t, -1).permute(0, 2, 1, 3, 4).reshape(self.TH * t, self.TW * t, -1)
        return img[: self.H, : self.W]


def _block_coefficients(P, rg, cx, cy):
    """[nk, B, 6] coefficients of q = log(o) - m^2 / 2 as a polynomial in the pixel offset (x, y) from the tile centre.

    ``P`` [n + 1, 6] per Gaussian (u, v, a, b, c, log o) with a dummy last row for padding, ``rg``
    [nk, B] rows' Gaussians, ``cx``/``cy`` [nk] tile centres. With d = (dx0 + x, dy0 + y),
    dx0 = cx - u, dy0 = cy - v and m^2 = a dx^2 + 2 b dx dy + c dy^2:
    q = [log o - m0/2] - (a dx0 + b dy0) x - (b dx0 + c dy0) y - a/2 x^2 - b xy - c/2 y^2.
    Also returns dx0, dy0 [nk, B] for the backward.
    """
    u, v, a, b, c, lo = _take(P, rg).unbind(-1)                                    # [nk, B] each
    dx0 = cx[:, None] - u
    dy0 = cy[:, None] - v
    ax, by = a * dx0 + b * dy0, b * dx0 + c * dy0
    coef = torch.stack([lo - 0.5 * (ax * dx0 + by * dy0), -ax, -by, -0.5 * a, -b, -0.5 * c], -1)
    return coef, dx0, dy0


def _coefficient_grad(gc, P, rg, dx0, dy0):
    """Chain dL/dcoef [nk, B, 6] to dL/d(u, v, a, b, c, log o) [nk, B, 6] (see :func:`_block_coefficients`)."""
    g0, g1, g2, g3, g4, g5 = gc.unbind(-1)
    _, _, a, b, c, _ = _take(P, rg).unbind(-1)
    gu = g0 * (a * dx0 + b * dy0) + g1 * a + g2 * b
    gv = g0 * (b * dx0 + c * dy0) + g1 * b + g2 * c
    ga = -0.5 * g0 * dx0 * dx0 - g1 * dx0 - 0.5 * g3
    gb = -g0 * dx0 * dy0 - g1 * dy0 - g2 * dx0 - g4
    gcc = -0.5 * g0 * dy0 * dy0 - g2 * dy0 - 0.5 * g5
    return torch.stack([gu, gv, ga, gb, gcc, g0], -1)


class _Composite(torch.autograd.Function):
    """Per visible Gaussian (params [n, 6] = u, v, conic a, b, c, log opacity; attrs [n, K]) ->
    per-tile channels [T, tt, K + 1] (attrs..., alpha).

    The forward walks block ranks front to back (rank k = every tile's k-th block, batched) and stops
    a tile as soon as all its pixels have terminated, so Gaussians hidden behind opaque surfaces cost
    (almost) nothing; only the live blocks are kept for the backward, which walks the ranks back to
    front carrying the per-pixel suffix sums ``S``.
    """

    @staticmethod
    def forward(ctx, params, attrs, lay: _Layout, want_weights: bool):
        B, tt, nT = lay.block, lay.t * lay.t, lay.TW * lay.TH
        dt, dev = params.dtype, params.device
        K = attrs.shape[1]
        pad = params.new_zeros(1, 6)
        pad[0, 5] = PAD_EXPONENT
        P = torch.cat([params, pad], 0)                                      # [n + 1, 6]
        A = torch.cat([torch.cat([attrs, torch.ones_like(attrs[:, :1])], 1), attrs.new_zeros(1, K + 1)], 0)
        basis = lay.basis(dt)
        tri = torch.tril(torch.ones(B, B, dtype=dt, device=dev))
        out = attrs.new_zeros(nT, tt, K + 1)
        logT = torch.zeros(nT, tt, dtype=dt, device=dev)                    # running log transmittance
        alive = torch.ones(nT, dtype=torch.bool, device=dev)
        grad = ctx.needs_input_grad[0] or ctx.needs_input_grad[1]
        groups = []
        for k in range(len(lay.rank_offsets) - 1):
            blk = lay.rank_order[lay.rank_offsets[k]:lay.rank_offsets[k + 1]]   # k-th block of each tile
            tiles = _take(lay.block_tile, blk)
            live_t = _take(alive, tiles)
            if not bool(live_t.all()):
                blk, tiles = blk[live_t], tiles[live_t]
                if len(blk) == 0:
                    break                                                    # later ranks belong to dead tiles only
            rg = _take(lay.row_g, blk)                                             # [nk, B]
            coef, dx0, dy0 = _block_coefficients(P, rg, _take(lay.cx, blk).to(dt), _take(lay.cy, blk).to(dt))
            q = torch.matmul(coef, basis)                                    # [nk, B, tt] log(o) - m^2/2
            raw = torch.exp(q)
            alpha = raw.clamp(max=ALPHA_MAX).masked_fill_(q < LOG_ALPHA_MIN, 0.0)   # skip alpha < 1/255
            log1m = torch.log1p(-alpha)
            incl = torch.matmul(tri, log1m).add_(_take(logT, tiles)[:, None, :])   # log T after each row
            T = torch.exp(incl - log1m)                                      # transmittance before the row
            alpha.masked_fill_(incl <= LOG_T_MIN, 0.0)                       # stop before T reaches 1e-4
            w = T * alpha
            a_rows = _take(A, rg)                                                  # [nk, B, K + 1]
            out.index_add_(0, tiles, torch.bmm(w.transpose(1, 2), a_rows))
            last = incl[:, -1, :]
            logT.index_copy_(0, tiles, last)
            alive.index_copy_(0, tiles, (last > LOG_T_MIN).any(1))
            free = alpha.masked_fill_(raw >= ALPHA_MAX, 0.0) if grad else None   # alpha where the clamp is inactive
            groups.append((blk, tiles, rg, w, T, free, a_rows, dx0, dy0) if grad else (blk, tiles, rg, w))
        ctx.lay, ctx.groups, ctx.P, ctx.n = lay, groups, P, params.shape[0]
        if want_weights and groups:
            blk, w = torch.cat([g[0] for g in groups]), torch.cat([g[3] for g in groups])
        else:
            blk, w = torch.zeros(0, dtype=torch.long, device=dev), torch.zeros(0, B, tt, dtype=dt, device=dev)
        ctx.mark_non_differentiable(blk, w)
        return out, blk, w

    @staticmethod
    def backward(ctx, grad_out, _g_blk, _g_w):
        lay: _Layout = ctx.lay
        B, tt, nT = lay.block, lay.t * lay.t, lay.TW * lay.TH
        dt, dev = grad_out.dtype, grad_out.device
        K1 = grad_out.shape[2]
        n, P = ctx.n, ctx.P
        basis_t = lay.basis(dt).T                                            # [tt, 6]
        upper = torch.triu(torch.ones(B, B, dtype=dt, device=dev), diagonal=1)   # strict: later rows
        run = torch.zeros(nT, tt, dtype=dt, device=dev)                      # sum of w g over later ranks
        gp = torch.zeros(n + 1, 6, dtype=dt, device=dev)
        ga = torch.zeros(n + 1, K1, dtype=dt, device=dev) if ctx.needs_input_grad[1] else None
        for blk, tiles, rg, w, T, free, a_rows, dx0, dy0 in reversed(ctx.groups):
            gb = _take(grad_out, tiles)                                            # [nk, tt, K + 1]
            flat_g = rg.reshape(-1)
            if ga is not None:
                ga.index_add_(0, flat_g, torch.bmm(w, gb).reshape(-1, K1))
            gw = torch.bmm(a_rows, gb.transpose(1, 2))                       # [nk, B, tt] dL/dw
            wg = w * gw
            S = torch.matmul(upper, wg).add_(_take(run, tiles)[:, None, :])         # sum_{j > i} w_j g_j in the pixel
            run.index_add_(0, tiles, wg.sum(1))
            # dL/dq = alpha (T g - S / (1 - alpha)) where the clamp is inactive (free = 0 elsewhere)
            g_q = free * (T * gw - S / (1.0 - free))
            gc = torch.matmul(g_q, basis_t)                                  # [nk, B, 6]
            gp.index_add_(0, flat_g, _coefficient_grad(gc, P, rg, dx0, dy0).reshape(-1, 6))
        return gp[:n], (ga[:n, : K1 - 1] if ga is not None else None), None, None


def render_tiles(means, rgb, radius, opacity, camera: Camera, features=None, return_weights=False,
                 tile_size: int = DEFAULT_TILE, block: int = DEFAULT_BLOCK,
                 max_per_tile: int | None = DEFAULT_MAX_PER_TILE) -> RenderOutput:
    """Tiled render; same arguments and output as :func:`pipeline.splat.render`.

    ``tile_size``: square tile side in pixels; ``block``: rows per scan block; ``max_per_tile``: bound
    on each tile's list (its nearest Gaussians are kept; None = unbounded). The defaults were picked
    by ``benchmarks/bench_raster.py`` at 160x120 with ~1-3 px Gaussians; ``max_per_tile`` = 4096 is
    never reached there (a tile terminates long before).
    """
    H, W = camera.height, camera.width
    proj = project_gaussians(means, radius, camera)
    ext = footprint_extent(proj, opacity)
    visible = on_screen(proj, ext, camera)
    vis = torch.nonzero(visible).squeeze(1)
    vis = _take(vis, torch.argsort(_take(proj.depth.detach(), vis), stable=True))          # [n] front to back
    parts = [rgb, proj.depth[:, None]] + ([features] if features is not None else [])
    attrs_vis = _take(torch.cat([p.to(means.dtype) for p in parts], 1), vis)       # [n, 4 + C]
    m2d = _take(proj.means2d, vis)
    lay = _Layout(m2d, _take(ext, vis), H, W, int(tile_size), int(block), max_per_tile)
    params = torch.cat([m2d, _take(proj.conic, vis), torch.log(_take(opacity, vis).to(means.dtype))[:, None]], 1)
    out, blk, w = _Composite.apply(params, attrs_vis, lay, return_weights)
    img = lay.tiles_to_image(out)                                            # [H, W, K + 1]
    weights = _pixel_weights(blk, w.detach(), lay, vis) if return_weights else None
    return RenderOutput.from_channels(img, features is not None, visible, weights)


def _pixel_weights(blk, w, lay: _Layout, vis) -> PixelWeights:
    """Compact the live block weights ``w`` [nL, B, tt] (blocks ``blk``, rank-major) into :class:`PixelWeights`.

    Rows come rank by rank, so the contributions of any one pixel appear front to back (not grouped).
    """
    tt, t, B = lay.t * lay.t, lay.t, lay.block
    row_gauss = torch.cat([vis, vis.new_full((1,), -1)])[lay.row_g.reshape(-1)]   # [R] original index
    flat = torch.nonzero(w.reshape(-1) > 0).squeeze(1)
    lb, rr, p = flat // (B * tt), (flat // tt) % B, flat % tt
    tile = lay.block_tile[blk[lb]]
    x = (tile % lay.TW) * t + p % t
    y = (tile // lay.TW) * t + p // t
    inside = (x < lay.W) & (y < lay.H)                                       # ragged border tiles
    pix = (y * lay.W + x)[inside]
    gauss = row_gauss[blk[lb] * B + rr][inside]
    wts = w.reshape(-1)[flat][inside]
    return PixelWeights(pix, gauss, wts, lay.H, lay.W)                       # front to back within each pixel
