"""gsplat backend plumbing, checked on CPU against a stand-in that follows gsplat's documented conventions.

The real comparison on a GPU is ``scripts/compare_gsplat.py``; here a fake ``gsplat`` module
implements ``rasterization`` with gsplat's conventions (pixel centres at +0.5, colours [C, H, W, D+1]
with the accumulated depth last for render_mode "RGB+D", alphas [C, H, W, 1]) on top of the dense
reference, so argument mapping mistakes (principal point shift, channel order, scales) are caught.
"""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest
import torch

from pipeline.camera import Intrinsics
from pipeline.splat import Camera, gsplat_backend, render
from pipeline.splat.dense import render_dense


def _fake_rasterization(means, quats, scales, opacities, colors, viewmats, Ks, width, height, near_plane=0.01,
                        eps2d=0.3, sh_degree=None, packed=True, tile_size=16, render_mode="RGB",
                        rasterize_mode="classic", backgrounds=None, **_):
    assert render_mode == "RGB+D" and rasterize_mode == "classic" and sh_degree is None and eps2d == 0.3
    assert torch.equal(quats, torch.tensor([[1.0, 0, 0, 0]]).expand_as(quats))          # identity (wxyz)
    assert torch.equal(scales[:, 0], scales[:, 1]) and torch.equal(scales[:, 1], scales[:, 2])
    K = Ks[0].clone()
    K[0, 2] -= 0.5                                                                       # gsplat centres at +0.5
    K[1, 2] -= 0.5
    cam = Camera(viewmats[0], K, width, height, near_plane)
    out = render_dense(means, torch.zeros_like(means), scales[:, 0], opacities, cam, features=colors)
    img = torch.cat([out.features, out.depth[..., None]], -1)[None]
    return img, out.alpha[None, ..., None], {}


@pytest.fixture
def fake_gsplat(monkeypatch):
    mod = types.ModuleType("gsplat")
    mod.rasterization = _fake_rasterization
    monkeypatch.setitem(sys.modules, "gsplat", mod)
    return mod


def test_gsplat_backend_plumbing_matches_torch(fake_gsplat):
    intr = Intrinsics.from_hfov(21, 15, 80.0)
    cam = Camera.from_c2w(np.eye(4), intr)
    g = np.random.default_rng(0)
    n = 40
    z = g.uniform(1.5, 3.0, n)
    means = torch.tensor(np.stack([g.uniform(-0.8, 0.8, n) * z, g.uniform(-0.6, 0.6, n) * z, z], 1), dtype=torch.float32)
    rgb = torch.rand(n, 3, generator=torch.Generator().manual_seed(0))
    radius = torch.full((n,), 0.05)
    opacity = torch.full((n,), 0.6)
    feats = torch.randn(n, 2, generator=torch.Generator().manual_seed(1))
    a = gsplat_backend.render_gsplat(means, rgb, radius, opacity, cam, features=feats)
    b = render(means, rgb, radius, opacity, cam, features=feats, backend="torch")
    for name in ("color", "depth", "alpha", "features"):
        torch.testing.assert_close(getattr(a, name), getattr(b, name), rtol=1e-5, atol=1e-5)
    assert torch.equal(a.visible, b.visible)


def test_gsplat_unavailable_on_cpu():
    assert not gsplat_backend.available() or torch.cuda.is_available()
    from pipeline.splat import select_backend
    assert select_backend("auto", torch.device("cpu")) == "numba"          # the compiled CPU default
