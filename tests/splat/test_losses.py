"""L1, SSIM (11x11 Gaussian window) and PSNR of the mapper."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from skimage.metrics import structural_similarity

from pipeline.splat.losses import gaussian_window, l1, psnr, psnr_from_mse, ssim, ssim_map


def _img(seed, h=24, w=32, c=3):
    g = torch.Generator().manual_seed(seed)
    return torch.rand((h, w, c), generator=g, dtype=torch.float64)


def test_gaussian_window_is_normalised_and_symmetric():
    g = gaussian_window(11, 1.5, dtype=torch.float64)
    assert g.shape == (11,)
    assert torch.isclose(g.sum(), torch.tensor(1.0, dtype=torch.float64))
    assert torch.allclose(g, g.flip(0))
    # ratio of neighbouring taps is exp(-(2k+1) / (2 sigma^2)) for the centre and its neighbour
    assert math.isclose(float(g[6] / g[5]), math.exp(-1 / (2 * 1.5**2)), rel_tol=1e-12)
    with pytest.raises(ValueError):
        gaussian_window(10, 1.5)


@given(st.integers(0, 10_000))
@settings(max_examples=20, deadline=None)
def test_ssim_of_image_with_itself_is_one(seed):
    x = _img(seed)
    assert torch.isclose(ssim(x, x), torch.tensor(1.0, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(ssim_map(x, x), torch.ones(24, 32, dtype=torch.float64), atol=1e-12)


@pytest.mark.parametrize("a,b", [(0.2, 0.7), (0.5, 0.5), (0.9, 0.1), (0.0, 1.0)])
def test_ssim_constant_images_hand_case(a, b):
    # constant images: sigma = cov = 0 away from the border, so SSIM = (2ab + C1) / (a^2 + b^2 + C1)
    x = torch.full((30, 30, 3), a, dtype=torch.float64)
    y = torch.full((30, 30, 3), b, dtype=torch.float64)
    c1 = 0.01**2
    expect = (2 * a * b + c1) / (a * a + b * b + c1)
    interior = ssim_map(x, y)[5:-5, 5:-5]
    assert torch.allclose(interior, torch.full_like(interior, expect), atol=1e-12)


def test_ssim_matches_hand_computed_pixel():
    # one pixel computed by hand with explicit 11x11 Gaussian weights (population statistics)
    x, y = _img(1, 21, 21, 1)[..., 0], _img(2, 21, 21, 1)[..., 0]
    g = gaussian_window(11, 1.5, dtype=torch.float64)
    w = torch.outer(g, g)                   # [11, 11], sums to 1
    px, py = x[5:16, 5:16], y[5:16, 5:16]   # the window around pixel (10, 10)
    mx, my = (w * px).sum(), (w * py).sum()
    vx, vy = (w * px * px).sum() - mx**2, (w * py * py).sum() - my**2
    cxy = (w * px * py).sum() - mx * my
    c1, c2 = 0.01**2, 0.03**2
    expect = (2 * mx * my + c1) * (2 * cxy + c2) / ((mx**2 + my**2 + c1) * (vx + vy + c2))
    assert torch.isclose(ssim_map(x, y)[10, 10], expect, atol=1e-12)


def test_ssim_matches_skimage_on_the_interior():
    x, y = _img(3, 40, 48), _img(4, 40, 48)
    y = 0.6 * x + 0.4 * y  # correlated, so SSIM is far from 0
    ref = structural_similarity(x.numpy(), y.numpy(), gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
                                data_range=1.0, channel_axis=2, full=True)[1]
    ours = ssim_map(x, y)
    # skimage's map is the per-channel map; ours averages channels. Compare away from the border.
    assert np.allclose(ours[5:-5, 5:-5].numpy(), ref.mean(axis=2)[5:-5, 5:-5], atol=1e-10)


def test_ssim_decreases_with_noise_and_has_gradient():
    x = _img(5)
    noise = _img(6) - 0.5
    vals = [float(ssim(x, (x + s * noise).clamp(0, 1))) for s in (0.0, 0.05, 0.2, 0.5)]
    assert vals[0] == pytest.approx(1.0) and all(a > b for a, b in zip(vals, vals[1:]))
    y = (x + 0.1 * noise).clamp(0, 1).requires_grad_(True)
    (1 - ssim(y, x)).backward()
    assert torch.isfinite(y.grad).all() and y.grad.abs().sum() > 0


def test_l1_with_and_without_mask():
    a = torch.zeros(2, 2, 3)
    b = torch.tensor([[1.0, 2.0], [3.0, 4.0]])[..., None].expand(2, 2, 3)
    assert float(l1(a, b)) == pytest.approx(2.5)
    mask = torch.tensor([[True, False], [False, True]])
    assert float(l1(a, b, mask)) == pytest.approx(2.5)
    assert float(l1(a, b, torch.tensor([[False, True], [False, False]]))) == pytest.approx(2.0)
    assert float(l1(a, b, torch.zeros(2, 2, dtype=torch.bool))) == 0.0
    # [H, W] images
    assert float(l1(torch.zeros(2, 2), torch.ones(2, 2) * 3, mask)) == pytest.approx(3.0)


def test_psnr_hand_cases():
    x = torch.zeros(4, 4, 3)
    assert float(psnr(x, x + 0.1)) == pytest.approx(20.0, abs=1e-4)    # MSE 0.01 -> 20 dB
    assert float(psnr(x, x + 0.01)) == pytest.approx(40.0, abs=1e-3)
    assert float(psnr(x, x)) == pytest.approx(100.0)                     # capped
    assert psnr_from_mse(0.001) == pytest.approx(30.0)
    # masked: MSE over the masked pixels only
    y = x.clone()
    y[0, 0] = 1.0                                        # one wrong pixel, error 1 in all channels
    mask = torch.zeros(4, 4, dtype=torch.bool)
    mask[0, :2] = True                                   # 2 pixels, one of them wrong: MSE 0.5
    assert float(psnr(y, x, mask)) == pytest.approx(10 * math.log10(2.0), abs=1e-5)
    assert float(psnr(y, x)) == pytest.approx(10 * math.log10(16.0), abs=1e-5)
    assert math.isnan(float(psnr(y, x, torch.zeros(4, 4, dtype=torch.bool))))
    assert psnr_from_mse(0.0) == pytest.approx(100.0)
