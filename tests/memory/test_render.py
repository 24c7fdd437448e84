import torch

from pipeline.memory.render import FeatureRenderer, WeightCache


def test_weight_cache_matches_rasteriser_values_and_gradients(two_blobs):
    inputs, _, _ = two_blobs
    gs, view = inputs.gaussians, inputs.views[2]
    g = torch.Generator().manual_seed(3)
    feats = torch.randn(gs.n, 4, generator=g)
    ref = FeatureRenderer(gs, "dense")
    cache = WeightCache(gs, [view], "dense", min_weight=0.0)
    f1 = feats.clone().requires_grad_(True)
    f2 = feats.clone().requires_grad_(True)
    a_img, a_alpha = ref(view, f1)
    b_img, b_alpha = cache(view, f2)
    assert torch.allclose(a_img, b_img, atol=1e-5)
    assert torch.allclose(a_alpha, b_alpha, atol=1e-6)
    w = torch.randn(a_img.shape, generator=g)
    (a_img * w).sum().backward()
    (b_img * w).sum().backward()
    assert torch.allclose(f1.grad, f2.grad, atol=1e-4)
    assert f2.grad.abs().sum() > 0


def test_label_channels_equal_one_hot_render(two_blobs):
    inputs, blob, _ = two_blobs
    gs, view = inputs.gaussians, inputs.views[0]
    labels = torch.from_numpy(blob).clone()
    labels[::7] = -1                                     # some Gaussians without a label
    onehot = torch.zeros(gs.n, 2)
    ok = labels >= 0
    onehot[ok.nonzero().flatten(), labels[ok]] = 1
    cache = WeightCache(gs, [view], "dense", min_weight=0.0)
    img, _ = FeatureRenderer(gs, "dense")(view, onehot)
    assert torch.allclose(cache.label_channels(view, labels, 2), img, atol=1e-5)
