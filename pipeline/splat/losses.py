"""Image losses and metrics of the mapper: L1, SSIM (Gaussian window), PSNR.

Images are ``[H, W, C]`` (channels last, as :class:`pipeline.splat.RenderOutput`
returns them) or ``[H, W]`` float tensors with values in 0..1 for colour.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def l1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean absolute error; with ``mask`` ([H, W] bool) the mean over masked pixels (0 if none)."""
    diff = (pred - target).abs()
    if mask is None:
        return diff.mean()
    if diff.dim() == mask.dim() + 1:
        diff = diff.mean(dim=-1)  # [H, W] mean over channels
    m = mask.to(diff.dtype)
    return (diff * m).sum() / m.sum().clamp_min(1.0)


def gaussian_window(size: int = 11, sigma: float = 1.5, dtype=torch.float32, device=None) -> torch.Tensor:
    """Normalised 1-D Gaussian taps ``[size]`` centred on the middle tap."""
    if size < 1 or size % 2 == 0:
        raise ValueError(f"SSIM window size must be odd and positive, got {size}")
    x = torch.arange(size, dtype=torch.float64) - (size - 1) / 2.0
    g = torch.exp(-(x * x) / (2.0 * sigma * sigma))
    return (g / g.sum()).to(dtype=dtype, device=device)


def _to_nchw(img: torch.Tensor) -> torch.Tensor:
    if img.dim() == 2:
        return img[None, None]                      # [1, 1, H, W]
    if img.dim() == 3:
        return img.permute(2, 0, 1)[None]           # [1, C, H, W]
    raise ValueError(f"expected an [H, W] or [H, W, C] image, got shape {tuple(img.shape)}")


def ssim_map(
    x: torch.Tensor, y: torch.Tensor, window: int = 11, sigma: float = 1.5, data_range: float = 1.0
) -> torch.Tensor:
    """Per-pixel SSIM ``[H, W]`` (mean over channels) of two images ``[H, W(, C)]``.

    Local statistics use a separable Gaussian window (``window`` taps, std
    ``sigma`` pixels) with zero padding ("same" output size, as the usual 3DGS
    training code); population (biased) variances; ``C1 = (0.01 L)^2``,
    ``C2 = (0.03 L)^2`` with ``L = data_range``. Pixels closer than
    ``window // 2`` to the border see the zero padding.
    """
    if x.shape != y.shape:
        raise ValueError(f"SSIM of images with different shapes {tuple(x.shape)} vs {tuple(y.shape)}")
    a, b = _to_nchw(x), _to_nchw(y)                  # [1, C, H, W]
    c = a.shape[1]
    g = gaussian_window(window, sigma, dtype=a.dtype, device=a.device)
    # the five local statistics in one grouped convolution pair: [1, 5C, H, W]
    kh = g.view(1, 1, window, 1).expand(5 * c, 1, window, 1)
    kw = g.view(1, 1, 1, window).expand(5 * c, 1, 1, window)
    pad = window // 2
    t = torch.cat([a, b, a * a, b * b, a * b], 1)
    t = F.conv2d(F.conv2d(t, kh, padding=(pad, 0), groups=5 * c), kw, padding=(0, pad), groups=5 * c)
    mu_a, mu_b, e_aa, e_bb, e_ab = t.split(c, 1)
    var_a = e_aa - mu_a * mu_a
    var_b = e_bb - mu_b * mu_b
    cov = e_ab - mu_a * mu_b
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    num = (2 * mu_a * mu_b + c1) * (2 * cov + c2)
    den = (mu_a * mu_a + mu_b * mu_b + c1) * (var_a + var_b + c2)
    return (num / den)[0].mean(dim=0)                # [H, W]


def ssim(x: torch.Tensor, y: torch.Tensor, window: int = 11, sigma: float = 1.5, data_range: float = 1.0) -> torch.Tensor:
    """Mean SSIM over the image (see :func:`ssim_map`); 1 for identical images."""
    return ssim_map(x, y, window, sigma, data_range).mean()


def psnr(
    pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None, data_range: float = 1.0, max_db: float = 100.0
) -> torch.Tensor:
    """Peak signal-to-noise ratio in dB, ``10 log10(L^2 / MSE)``, capped at ``max_db`` for identical images.

    With ``mask`` ([H, W] bool) the MSE is over the masked pixels only (NaN if there are none).
    """
    err = (pred - target) ** 2
    if mask is None:
        mse = err.mean()
    else:
        if err.dim() == mask.dim() + 1:
            err = err.mean(dim=-1)
        if not bool(mask.any()):
            return torch.tensor(float("nan"), dtype=err.dtype, device=err.device)
        mse = err[mask].mean()
    floor = data_range**2 * 10.0 ** (-max_db / 10.0)
    return 10.0 * torch.log10(data_range**2 / mse.clamp_min(floor))


def psnr_from_mse(mse: float, data_range: float = 1.0, max_db: float = 100.0) -> float:
    """PSNR in dB of a scalar MSE (same cap as :func:`psnr`)."""
    floor = data_range**2 * 10.0 ** (-max_db / 10.0)
    return 10.0 * math.log10(data_range**2 / max(mse, floor))
