"""Shared rasteriser types, constants and projection (imported by the dispatcher and every backend).

Imports run one way: :mod:`pipeline.splat.rasterize` (dispatcher) -> backends (``dense``, ``tiles``,
``numba_backend``, ``gsplat_backend``) -> this module. The compositing semantics every backend
implements are stated in :mod:`pipeline.splat.rasterize`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from pipeline.camera import Intrinsics, invert_rigid
from pipeline.errors import UserError

EPS2D = 0.3            # low-pass dilation added to the diagonal of the 2D covariance [px^2]
ALPHA_MAX = 0.99       # per-Gaussian alpha clamp
ALPHA_MIN = 1.0 / 255  # contributions below this are skipped
T_MIN = 1e-4           # compositing stops before transmittance would fall to this
FOV_CLAMP = 1.3        # Jacobian evaluated at most 1.3x the half field of view off-axis


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    ``viewmat`` [4, 4] world-to-camera transform, OpenCV RDF (x right, y down, z forward);
    ``K`` [3, 3] pixel intrinsics (pixel centres at integer coordinates); ``width``/``height``
    in pixels; ``near`` the near plane in metres (Gaussians with ``z <= near`` are culled).
    """

    viewmat: torch.Tensor  # [4, 4]
    K: torch.Tensor        # [3, 3]
    width: int
    height: int
    near: float = 0.01

    @classmethod
    def from_c2w(cls, c2w, intrinsics: Intrinsics, near: float = 0.01, dtype=torch.float32, device=None) -> "Camera":
        """Camera from an OpenCV RDF camera-to-world [4, 4] matrix (numpy or torch) and :class:`Intrinsics`."""
        c2w = c2w.detach().cpu().double().numpy() if isinstance(c2w, torch.Tensor) else np.asarray(c2w, dtype=np.float64)
        if c2w.shape != (4, 4) or not np.isfinite(c2w).all():
            raise UserError(f"Camera.from_c2w: c2w must be a finite 4x4 matrix, got shape {c2w.shape}")
        viewmat = torch.as_tensor(invert_rigid(c2w), dtype=dtype, device=device)
        K = torch.as_tensor(intrinsics.K, dtype=dtype, device=device)
        return cls(viewmat, K, int(intrinsics.width), int(intrinsics.height), float(near))

    @property
    def intrinsics(self) -> Intrinsics:
        k = self.K.detach().cpu().double()
        return Intrinsics(self.width, self.height, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]))

    def to(self, device=None, dtype=None) -> "Camera":
        return Camera(self.viewmat.to(device=device, dtype=dtype), self.K.to(device=device, dtype=dtype),
                      self.width, self.height, self.near)


class PixelWeights(NamedTuple):
    """Sparse compositing weights of one render (``render(..., return_weights=True)``).

    One row per (pixel, Gaussian) contribution with non-zero weight: ``pixel`` [M] int64 raster index
    ``v * W + u``, ``gaussian`` [M] int64 (index into the ``means`` passed to :func:`render`), ``weight``
    [M] (``w_i = T_i alpha_i``, detached). The contributions of one pixel always appear front to back,
    but rows need not be grouped by pixel (the torch backend emits them tile-wise; :meth:`sorted`
    groups them). The weights of a pixel sum to its silhouette; any per-Gaussian quantity ``q`` renders
    as ``scatter_add(pixel, w * q[gaussian])`` (see :func:`splat_labels` and :meth:`topk`).
    """

    pixel: torch.Tensor
    gaussian: torch.Tensor
    weight: torch.Tensor
    height: int
    width: int

    def sorted(self) -> "PixelWeights":
        """The same rows grouped by pixel (stable: front to back within a pixel)."""
        order = torch.argsort(self.pixel, stable=True)
        return PixelWeights(self.pixel[order], self.gaussian[order], self.weight[order], self.height, self.width)

    def topk(self, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The ``k`` largest-weight contributions per pixel: (index [H, W, k] int64, -1 = none; weight [H, W, k])."""
        P = self.height * self.width
        counts = torch.bincount(self.pixel, minlength=P)
        starts = torch.cumsum(counts, 0) - counts
        # sort by (pixel, -weight): weights are in [0, 1], so pixel - weight/2 orders within a pixel
        order = torch.argsort(self.pixel.double() * 2.0 - self.weight.double(), stable=True)
        rank = torch.arange(len(order), device=self.pixel.device) - starts[self.pixel[order]]
        keep = rank < k
        o, r = order[keep], rank[keep]
        idx = torch.full((P, k), -1, dtype=torch.int64, device=self.pixel.device)
        wts = torch.zeros((P, k), dtype=self.weight.dtype, device=self.pixel.device)
        idx[self.pixel[o], r] = self.gaussian[o]
        wts[self.pixel[o], r] = self.weight[o]
        return idx.view(self.height, self.width, k), wts.view(self.height, self.width, k)


@dataclass
class RenderOutput:
    """Result of :func:`render`.

    ``color`` [H, W, 3]; ``depth`` [H, W] alpha-weighted z-depth in metres (``sum w_i z_i``, not
    normalised); ``alpha`` [H, W] accumulated opacity (silhouette) in 0..1; ``features`` [H, W, C] or
    None; ``visible`` [N] bool, Gaussians in front of the near plane whose footprint touches the
    image; ``weights`` the sparse per-pixel weights when ``return_weights=True`` else None.
    """

    color: torch.Tensor
    depth: torch.Tensor
    alpha: torch.Tensor
    features: torch.Tensor | None = None
    visible: torch.Tensor | None = None
    weights: PixelWeights | None = None

    @classmethod
    def from_channels(cls, img: torch.Tensor, has_features: bool, visible: torch.Tensor,
                      weights: PixelWeights | None = None) -> "RenderOutput":
        """Split composited channels ``img`` [H, W, K + 1] = (rgb 3, depth 1, features C, alpha 1)."""
        K = img.shape[-1] - 1
        return cls(color=img[..., :3], depth=img[..., 3], alpha=img[..., K],
                   features=img[..., 4:K] if has_features else None, visible=visible, weights=weights)


class Projected(NamedTuple):
    """Per-Gaussian screen-space quantities (all differentiable except ``valid``)."""

    means2d: torch.Tensor  # [N, 2] pixel coordinates (u, v)
    conic: torch.Tensor    # [N, 3] inverse 2D covariance (a, b, c): d^T Sigma^-1 d = a dx^2 + 2 b dx dy + c dy^2
    cov2d: torch.Tensor    # [N, 3] 2D covariance (xx, xy, yy) incl. the dilation [px^2]
    depth: torch.Tensor    # [N] camera z [m]
    valid: torch.Tensor    # [N] bool, z > near


def project_gaussians(means: torch.Tensor, radius: torch.Tensor, camera: Camera) -> Projected:
    """Project isotropic Gaussians: pinhole centre, EWA 2D covariance (+ dilation), near-plane test."""
    R = camera.viewmat[:3, :3].to(means)
    t = camera.viewmat[:3, 3].to(means)
    p = means @ R.T + t                                   # [N, 3] camera frame
    x, y, z = p.unbind(-1)
    valid = z > camera.near
    zs = torch.where(valid, z, torch.ones_like(z))        # safe divisor for culled Gaussians
    K = camera.K.to(means)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    u = fx * x / zs + cx
    v = fy * y / zs + cy
    # Jacobian at the clamped direction (3DGS / gsplat): 1.3x the half field of view beyond the borders
    tan_x, tan_y = 0.5 * camera.width / fx, 0.5 * camera.height / fy
    # (image edges at -0.5 and W - 0.5 in the integer-centre convention, as gsplat's 0 and W)
    lim_xp = (camera.width - 0.5 - cx) / fx + (FOV_CLAMP - 1) * tan_x
    lim_xn = (cx + 0.5) / fx + (FOV_CLAMP - 1) * tan_x
    lim_yp = (camera.height - 0.5 - cy) / fy + (FOV_CLAMP - 1) * tan_y
    lim_yn = (cy + 0.5) / fy + (FOV_CLAMP - 1) * tan_y
    tx = torch.minimum(torch.maximum(x / zs, -lim_xn), lim_xp)   # x'/z
    ty = torch.minimum(torch.maximum(y / zs, -lim_yn), lim_yp)   # y'/z
    # J J^T for J = [[fx/z, 0, -fx tx/z], [0, fy/z, -fy ty/z]]; Sigma3 = r^2 I is rotation invariant
    r2z2 = (radius / zs) ** 2
    cxx = r2z2 * fx * fx * (1 + tx * tx) + EPS2D
    cxy = r2z2 * fx * fy * tx * ty
    cyy = r2z2 * fy * fy * (1 + ty * ty) + EPS2D
    det = cxx * cyy - cxy * cxy
    conic = torch.stack([cyy / det, -cxy / det, cxx / det], -1)
    return Projected(torch.stack([u, v], -1), conic, torch.stack([cxx, cxy, cyy], -1), z, valid)


def footprint_extent(proj: Projected, opacity: torch.Tensor) -> torch.Tensor:
    """Half-size in pixels [N] of the box that holds every pixel a Gaussian can contribute to.

    A pixel is skipped when ``o exp(-0.5 m^2) < 1/255`` (``m`` the Mahalanobis distance), so the
    footprint is the ellipse ``m^2 <= 2 ln(255 o)`` (``m <= 3.33``, about the 3-sigma ellipse); its
    bounding half-size is ``m_max sqrt(lambda_max(Sigma2))``. Zero where ``o < 1/255`` or culled.
    """
    cov = proj.cov2d.detach()
    mid = 0.5 * (cov[:, 0] + cov[:, 2])
    lam = mid + torch.sqrt((0.5 * (cov[:, 0] - cov[:, 2])) ** 2 + cov[:, 1] ** 2)
    m2 = 2.0 * torch.log(opacity.detach().clamp_min(1e-30) / ALPHA_MIN)
    ext = torch.sqrt(m2.clamp_min(0) * lam)
    return torch.where(proj.valid & (m2 >= 0), ext, torch.zeros_like(ext))


def on_screen(proj: Projected, extent: torch.Tensor, camera: Camera) -> torch.Tensor:
    """[N] bool: in front of the near plane, opacity above 1/255 and footprint box touching the image."""
    u, v = proj.means2d.detach().unbind(-1)
    return (proj.valid & (extent > 0) & (u + extent >= 0) & (u - extent <= camera.width - 1)
            & (v + extent >= 0) & (v - extent <= camera.height - 1))


def splat_labels(weights: PixelWeights, labels: torch.Tensor, num_labels: int) -> torch.Tensor:
    """Render one-hot label channels from sparse weights without building [N, num_labels].

    ``labels`` [N] int (-1 = no label, ignored). Returns [H, W, num_labels]: channel ``k`` is the
    silhouette of the Gaussians labelled ``k`` (identical to rendering one-hot ``features``).
    """
    lab = labels.to(weights.pixel.device).long()[weights.gaussian]   # [M]
    keep = lab >= 0
    P = weights.height * weights.width
    out = torch.zeros(P * num_labels, dtype=weights.weight.dtype, device=weights.pixel.device)
    out.index_add_(0, weights.pixel[keep] * num_labels + lab[keep], weights.weight[keep])
    return out.view(weights.height, weights.width, num_labels)
