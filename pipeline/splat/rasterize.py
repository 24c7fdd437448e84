"""Rasteriser dispatcher: :func:`render` (input checks, backend choice, background).

Types, constants and the projection live in :mod:`pipeline.splat.core`; imports run one way,
this module -> backends (``dense``, ``tiles``, ``numba_backend``, ``numba32_backend``, ``gsplat_backend``) -> ``core``.

Semantics shared by every backend (``dense`` reference, ``torch`` tiled, ``numba`` compiled CPU, ``gsplat`` CUDA)
------------------------------------------------------------------------------------------------------------------
Gaussians are isotropic: centre ``means`` [N, 3] (world frame, metres), standard deviation
``radius`` [N] (metres, already activated), ``opacity`` [N] in 0..1, colour ``rgb`` [N, 3]
and optional feature channels ``features`` [N, C].

1. Projection. The centre is moved into the OpenCV RDF camera frame with ``camera.viewmat``
   (world-to-camera), ``p = R m + t``, and projected with the pinhole model,
   ``u = fx x / z + cx``, ``v = fy y / z + cy``. Pixel ``(u, v)`` has its centre at the integer
   coordinates ``(u, v)`` (``pipeline.camera`` convention, ``cx = (W - 1) / 2`` for a centred camera).
2. 2D covariance (EWA splatting, as 3DGS): ``Sigma2 = r^2 J J^T + 0.3 I`` with the perspective
   Jacobian ``J = [[fx/z, 0, -fx x'/z^2], [0, fy/z, -fy y'/z^2]]`` where ``x' = z clamp(x/z)``,
   ``y' = z clamp(y/z)`` are clamped to 1.3x the half field of view (as 3DGS/gsplat do, so that
   Gaussians far outside the image do not blow up). ``0.3 px^2`` is the low-pass dilation
   (:data:`pipeline.splat.core.EPS2D`).
3. Culling. Gaussians with ``z <= camera.near`` are dropped (no contribution, zero gradient).
4. Compositing, per pixel, front to back in order of increasing centre depth ``z``::

       alpha_i = min(0.99, o_i exp(-0.5 d_i^T Sigma2_i^-1 d_i)),   d_i = pixel - (u_i, v_i)
       contributions with alpha_i < 1/255 are skipped (alpha_i := 0)
       T_i = prod_{j < i} (1 - alpha_j)
       stop before the first i with T_i (1 - alpha_i) <= 1e-4 (it and all later ones are dropped)
       w_i = T_i alpha_i

   Outputs: ``color = sum_i w_i c_i (+ (1 - alpha) bg)``, ``depth = sum_i w_i z_i`` (alpha-weighted
   z-depth *not* normalised by alpha, as SplaTAM uses it; divide by ``alpha`` for the expected
   depth), ``alpha = sum_i w_i = 1 - T_final`` (the silhouette), ``features = sum_i w_i f_i``.

Everything is differentiable with respect to ``means``, ``rgb``, ``radius``, ``opacity`` and
``features`` (the clamp at 0.99, the 1/255 skip and the early stop are treated as constant masks,
exactly like the CUDA kernels of 3DGS).
"""

from __future__ import annotations

import torch

from pipeline.errors import UserError
from pipeline.splat import gsplat_backend, numba32_backend, numba_backend
from pipeline.splat.core import Camera, RenderOutput
from pipeline.splat.dense import render_dense
from pipeline.splat.tiles import render_tiles

BACKENDS = ("auto", "dense", "torch", "numba", "numba32", "gsplat")


def _check_inputs(means, rgb, radius, opacity, camera, features, bg) -> None:
    n = means.shape[0] if means.ndim == 2 else -1
    if means.ndim != 2 or means.shape[1] != 3:
        raise UserError(f"render: means must be [N, 3], got {tuple(means.shape)}")
    if rgb.shape != (n, 3):
        raise UserError(f"render: rgb must be [N, 3] = [{n}, 3], got {tuple(rgb.shape)}")
    if radius.shape != (n,) or opacity.shape != (n,):
        raise UserError(f"render: radius and opacity must be [N] = [{n}], got {tuple(radius.shape)} and {tuple(opacity.shape)}")
    if features is not None and (features.ndim != 2 or features.shape[0] != n):
        raise UserError(f"render: features must be [N, C] with N = {n}, got {tuple(features.shape)}")
    if not isinstance(camera, Camera):
        raise UserError(f"render: camera must be pipeline.splat.Camera, got {type(camera).__name__}")
    if camera.viewmat.shape != (4, 4) or camera.K.shape != (3, 3) or camera.width <= 0 or camera.height <= 0:
        raise UserError(f"render: bad camera (viewmat {tuple(camera.viewmat.shape)}, K {tuple(camera.K.shape)}, "
                        f"{camera.width}x{camera.height}); build it with Camera.from_c2w")
    if bg is not None and bg.shape[-1] != 3:
        raise UserError(f"render: bg must be [3] (or broadcastable [H, W, 3]), got {tuple(bg.shape)}")


def select_backend(backend: str, device: torch.device) -> str:
    """Resolve ``auto``: ``gsplat`` on CUDA when the package imports, ``torch`` on other CUDA
    machines, ``numba`` (compiled CPU kernels) on CPU."""
    if backend not in BACKENDS:
        raise UserError(f"render: unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")
    if backend != "auto":
        if backend == "gsplat" and (device.type != "cuda" or not gsplat_backend.available()):
            raise UserError("render: backend 'gsplat' needs CUDA tensors and the gsplat package; use backend=numba on CPU")
        if backend in ("numba", "numba32") and device.type != "cpu":
            raise UserError(f"render: backend {backend!r} runs on CPU tensors only, got device {device}; use backend=torch or gsplat")
        return backend
    if device.type == "cuda":
        return "gsplat" if gsplat_backend.available() else "torch"
    return "numba"


def render(
    means: torch.Tensor,
    rgb: torch.Tensor,
    radius: torch.Tensor,
    opacity: torch.Tensor,
    camera: Camera,
    features: torch.Tensor | None = None,
    backend: str = "auto",
    bg: torch.Tensor | None = None,
    return_weights: bool = False,
    **backend_kwargs,
) -> RenderOutput:
    """Render isotropic Gaussians into colour, depth, silhouette and feature images in one pass.

    Args:
        means: [N, 3] centres, world frame, metres.
        rgb: [N, 3] colours (any range; 0..1 in the pipeline).
        radius: [N] isotropic standard deviation in metres (activated, > 0).
        opacity: [N] opacity in 0..1 (activated).
        camera: :class:`Camera` (world-to-camera RDF ``viewmat``, ``K``, size, near plane).
        features: optional [N, C] channels composited with the same weights as colour.
        backend: ``auto`` (``gsplat`` on CUDA when installed, ``numba`` on CPU), ``dense`` (O(N x pixels)
            reference), ``torch`` (tiled, pure PyTorch, CPU or GPU), ``numba`` (compiled tiled CPU
            float64 kernels, :mod:`pipeline.splat.numba_backend`), ``numba32`` (the same in float32
            SIMD lanes, :mod:`pipeline.splat.numba32_backend`), ``gsplat`` (CUDA).
        bg: optional [3] background colour added as ``(1 - alpha) bg`` to ``color`` only.
        return_weights: also return the sparse per-pixel weights (:class:`PixelWeights`; ``dense``,
            ``torch``, ``numba`` and ``numba32`` backends), e.g. for top-k contributors per pixel or one-hot label silhouettes
            through :func:`splat_labels` without an [N, labels] feature tensor.
        backend_kwargs: backend-specific options (``torch``: ``tile_size`` = 4, ``block`` = 32,
            ``max_per_tile`` = 4096; ``numba``: ``tile_size`` = 8;
            ``dense``: ``chunk_pixels``; ``gsplat``: ``tile_size``, ``packed``).

    Returns:
        :class:`RenderOutput` with ``color`` [H, W, 3], ``depth`` [H, W], ``alpha`` [H, W],
        ``features`` [H, W, C] or None. See the module docstring for the exact compositing rule.
    """
    _check_inputs(means, rgb, radius, opacity, camera, features, bg)
    name = select_backend(backend, means.device)
    fn = {"dense": render_dense, "torch": render_tiles, "numba": numba_backend.render_numba,
          "numba32": numba32_backend.render_numba32, "gsplat": gsplat_backend.render_gsplat}[name]
    out = fn(means, rgb, radius, opacity, camera, features=features, return_weights=return_weights, **backend_kwargs)
    if bg is not None:
        out.color = out.color + (1.0 - out.alpha)[..., None] * bg.to(out.color)
    return out
