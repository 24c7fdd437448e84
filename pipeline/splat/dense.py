"""Dense reference rasteriser: every Gaussian against every pixel, O(N x pixels), plain autograd.

Written for clarity, not speed; it defines the semantics the fast backends are tested against
(see :mod:`pipeline.splat.rasterize`). Pixels are processed in chunks under activation
checkpointing so that memory stays bounded (``chunk_pixels`` x N per intermediate).
"""

from __future__ import annotations

import torch
from torch.utils.checkpoint import checkpoint

from pipeline.splat.core import (ALPHA_MAX, ALPHA_MIN, T_MIN, Camera, PixelWeights, RenderOutput,
                                      footprint_extent, on_screen, project_gaussians)


def _composite_chunk(pix, means2d, conic, opacity, attrs):
    """pix [P, 2] pixel centres; Gaussians sorted front to back. Returns (attrs image [P, K], alpha [P], w [P, N])."""
    d = pix[:, None, :] - means2d[None, :, :]                        # [P, N, 2]
    a, b, c = conic[:, 0], conic[:, 1], conic[:, 2]                  # [N]
    m2 = a * d[..., 0] ** 2 + 2 * b * d[..., 0] * d[..., 1] + c * d[..., 1] ** 2   # [P, N]
    alpha = torch.clamp(opacity * torch.exp(-0.5 * m2), max=ALPHA_MAX)
    alpha = torch.where(alpha >= ALPHA_MIN, alpha, torch.zeros_like(alpha))
    one_minus = 1.0 - alpha
    T = torch.cumprod(torch.cat([torch.ones_like(one_minus[:, :1]), one_minus[:, :-1]], 1), 1)   # [P, N] before i
    keep = (T * one_minus).detach() > T_MIN                            # stop before T would reach 1e-4
    w = torch.where(keep, T * alpha, torch.zeros_like(alpha))         # [P, N]
    return w @ attrs, w.sum(1), w


def render_dense(means, rgb, radius, opacity, camera: Camera, features=None, return_weights=False,
                 chunk_pixels: int = 1024) -> RenderOutput:
    """Reference render; same arguments and output as :func:`pipeline.splat.render`."""
    H, W = camera.height, camera.width
    proj = project_gaussians(means, radius, camera)
    ext = footprint_extent(proj, opacity)
    visible = on_screen(proj, ext, camera)
    idx = torch.nonzero(proj.valid).squeeze(1)
    idx = idx[torch.argsort(proj.depth.detach()[idx], stable=True)]  # front to back
    parts = [rgb, proj.depth[:, None]] + ([features] if features is not None else [])
    attrs = torch.cat([p.to(means.dtype) for p in parts], 1)[idx]    # [n, 4 + C]
    m2d, con, op = proj.means2d[idx], proj.conic[idx], opacity[idx]
    vv, uu = torch.meshgrid(torch.arange(H, dtype=means.dtype, device=means.device),
                            torch.arange(W, dtype=means.dtype, device=means.device), indexing="ij")
    pix = torch.stack([uu.reshape(-1), vv.reshape(-1)], -1)          # [P, 2] (u, v)
    outs, alphas, pw = [], [], []
    grad = torch.is_grad_enabled() and any(t.requires_grad for t in (m2d, con, op, attrs))
    for s in range(0, H * W, chunk_pixels):
        chunk = pix[s:s + chunk_pixels]
        if grad and not return_weights:
            o, al = checkpoint(lambda *x: _composite_chunk(*x)[:2], chunk, m2d, con, op, attrs, use_reentrant=False)
        else:
            o, al, w = _composite_chunk(chunk, m2d, con, op, attrs)
            if return_weights:
                nz = torch.nonzero(w.detach())
                pw.append((nz[:, 0] + s, idx[nz[:, 1]], w.detach()[nz[:, 0], nz[:, 1]]))
        outs.append(o)
        alphas.append(al)
    img = torch.cat(outs, 0) if outs else attrs.new_zeros(0, attrs.shape[1])
    alpha = torch.cat(alphas, 0)
    per_pixel = None
    if return_weights:
        per_pixel = PixelWeights(torch.cat([p[0] for p in pw]), torch.cat([p[1] for p in pw]),
                               torch.cat([p[2] for p in pw]), H, W)
    return RenderOutput(
        color=img[:, :3].reshape(H, W, 3),
        depth=img[:, 3].reshape(H, W),
        alpha=alpha.reshape(H, W),
        features=img[:, 4:].reshape(H, W, -1) if features is not None else None,
        visible=visible,
        weights=per_pixel,
    )
