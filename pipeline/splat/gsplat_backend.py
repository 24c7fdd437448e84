"""CUDA backend through gsplat's ``rasterization`` (imported lazily; this module imports without gsplat).

Mapping onto gsplat (v1.x API ``gsplat.rasterization(means, quats, scales, opacities, colors,
viewmats, Ks, width, height, near_plane, eps2d, backgrounds, render_mode, rasterize_mode, ...)``):

* isotropic Gaussians: ``scales = radius`` repeated 3x, identity quaternions (wxyz = 1, 0, 0, 0);
* ``colors = [rgb, features]`` as plain channels (``sh_degree=None``), ``render_mode="RGB+D"``, whose last
  channel is the accumulated z-depth ``sum w_i z_i`` (the same un-normalised depth as the torch
  backends), ``rasterize_mode="classic"``, ``eps2d=0.3`` (the low-pass dilation);
* pixel centres: gsplat puts pixel ``(i, j)`` at ``(i + 0.5, j + 0.5)`` while the pipeline puts it at
  ``(i, j)``, so the principal point is shifted by +0.5 px before calling gsplat;
* ``near_plane = camera.near``; the background is added by :func:`pipeline.splat.render`.

Known differences from the torch backends: gsplat's kernels clamp alpha at 0.999 instead of 0.99
(only Gaussians with ``o exp(-m^2/2) > 0.99`` differ), compute in float32 only, and do not provide
``return_weights``. ``scripts/compare_gsplat.py`` measures the agreement on a GPU.
"""

from __future__ import annotations

import importlib.util

import torch

from pipeline.errors import UserError
from pipeline.splat.core import Camera, RenderOutput, footprint_extent, on_screen, project_gaussians


def available() -> bool:
    """True when the gsplat package is importable and CUDA is present."""
    return torch.cuda.is_available() and importlib.util.find_spec("gsplat") is not None


def render_gsplat(means, rgb, radius, opacity, camera: Camera, features=None, return_weights=False,
                  tile_size: int = 16, packed: bool = False) -> RenderOutput:
    """gsplat render; same arguments and output as :func:`pipeline.splat.render` (float32, CUDA)."""
    if return_weights:
        raise UserError("render: return_weights is not supported by backend 'gsplat'; use backend=torch")
    # (render() only selects this backend for CUDA tensors; the function itself is device-agnostic)
    from gsplat import rasterization

    dt = means.dtype
    f32 = lambda x: x.float()  # noqa: E731
    n = means.shape[0]
    H, W = camera.height, camera.width
    colors = rgb if features is None else torch.cat([rgb, features.to(rgb.dtype)], 1)   # [N, 3 + C]
    K = camera.K.to(means.device).float().clone()
    K[0, 2] += 0.5                                                           # integer-centre -> gsplat's +0.5 centres
    K[1, 2] += 0.5
    quats = torch.zeros(n, 4, device=means.device)
    quats[:, 0] = 1.0
    if n == 0:
        zero = means.new_zeros(H, W)
        feats = means.new_zeros(H, W, features.shape[1]) if features is not None else None
        return RenderOutput(means.new_zeros(H, W, 3), zero, zero.clone(), feats,
                            torch.zeros(0, dtype=torch.bool, device=means.device))
    img, alphas, _meta = rasterization(
        f32(means), quats, f32(radius)[:, None].expand(n, 3), f32(opacity), f32(colors),
        camera.viewmat.to(means.device).float()[None], K[None], W, H,
        near_plane=float(camera.near), eps2d=0.3, sh_degree=None, packed=packed, tile_size=tile_size,
        render_mode="RGB+D", rasterize_mode="classic",
    )
    img, alpha = img[0].to(dt), alphas[0, ..., 0].to(dt)                     # [H, W, 3 + C + 1], [H, W]
    with torch.no_grad():
        proj = project_gaussians(means.detach(), radius.detach(), camera.to(device=means.device))
        visible = on_screen(proj, footprint_extent(proj, opacity.detach()), camera)
    return RenderOutput(
        color=img[..., :3],
        depth=img[..., -1],
        alpha=alpha,
        features=img[..., 3:-1] if features is not None else None,
        visible=visible,
    )
