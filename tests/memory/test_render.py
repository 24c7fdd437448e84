import pytest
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


def test_uncached_view_is_rendered_on_demand_and_not_kept(two_blobs):
    inputs, blob, _ = two_blobs
    gs, (v0, v1) = inputs.gaussians, inputs.views[:2]
    cache = WeightCache(gs, [v0], "dense", min_weight=0.0)
    alone = WeightCache(gs, [v1], "dense", min_weight=0.0)
    feats = torch.randn(gs.n, 3, generator=torch.Generator().manual_seed(0))
    a_img, a_alpha = cache(v1, feats)
    b_img, b_alpha = alone(v1, feats)
    assert torch.allclose(a_img, b_img) and torch.equal(a_alpha, b_alpha)
    labels = torch.from_numpy(blob)
    assert torch.equal(cache.label_channels(v1, labels, 2), alone.label_channels(v1, labels, 2))
    assert len(cache.weights) == 1 and cache.nbytes == WeightCache(gs, [v0], "dense").nbytes
    # the cached view is untouched by the streamed one
    assert torch.allclose(cache(v0, feats)[0], FeatureRenderer(gs, "dense")(v0, feats)[0], atol=1e-5)


def test_label_pairs_are_the_thresholded_label_channels(two_blobs):
    inputs, blob, _ = two_blobs
    gs, view = inputs.gaussians, inputs.views[1]
    labels = torch.from_numpy(blob * 3 + (torch.arange(gs.n) % 3).numpy())   # 6 labels, mixed within a blob
    labels[::5] = -1
    cache = WeightCache(gs, [view], "dense", min_weight=0.0)
    for thr in (0.05, 0.3, 0.6):
        dense = cache.label_channels(view, labels, 6).reshape(-1, 6) > thr
        pix, lab = cache.label_pairs(view, labels, 6, thr)
        got = torch.zeros_like(dense)
        got[pix, lab] = True
        assert torch.equal(got, dense) and dense.any()
        key = pix * 6 + lab                                        # ascending (pixel, label), no duplicates
        assert bool((key[1:] > key[:-1]).all())
        ref_pix, ref_lab = WeightCache.label_pairs_reference(cache.weights[0], labels, 6, thr)
        assert torch.equal(pix, ref_pix) and torch.equal(lab, ref_lab)


@pytest.mark.parametrize("backend", ["dense", "torch", "numba"])
def test_compiled_sparse_splat_matches_the_torch_reference(two_blobs, backend):
    """WeightCache's compiled splat (numba, rows grouped by pixel) = the index_add reference: values and
    gradients, for the row order of every rasteriser backend (torch emits rows tile by tile), and
    bit-identical for 1 and 2 threads."""
    inputs, _, _ = two_blobs
    gs, view = inputs.gaussians, inputs.views[2]
    cache = WeightCache(gs, [view], backend, min_weight=0.0)
    w = cache.weights[0]
    assert bool((w.pixel[1:] >= w.pixel[:-1]).all()) and int(w.indptr[-1]) == len(w.pixel)
    feats = torch.randn(gs.n, 5, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    upstream = torch.randn(*w.alpha.shape, 5, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    results = []
    n_threads = torch.get_num_threads()
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            f = feats.clone().requires_grad_(True)
            img, _ = cache(view, f)
            (img * upstream).sum().backward()
            results.append((img.detach(), f.grad))
    finally:
        torch.set_num_threads(n_threads)
    f = feats.clone().requires_grad_(True)
    ref = WeightCache.splat_reference(w, f).view(*w.alpha.shape, 5)
    (ref * upstream).sum().backward()
    assert float(ref.detach().abs().max()) > 0.1                                   # the blobs are in view
    torch.testing.assert_close(results[0][0], ref.detach(), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(results[0][1], f.grad, rtol=1e-12, atol=1e-12)
    assert torch.equal(results[0][0], results[1][0]) and torch.equal(results[0][1], results[1][1])
