import numpy as np
import torch

from pipeline.memory.codebook import quantise_st


def test_straight_through_gradient_reaches_raw_features():
    raw = torch.tensor([[0.1, 0.9], [0.8, 0.2], [0.7, 0.3]], requires_grad=True)
    centres = torch.tensor([[0.0, 1.0], [1.0, 0.0]], requires_grad=True)
    assign = torch.tensor([0, 1, 1])
    q = quantise_st(raw, centres, assign)
    assert torch.allclose(q.detach(), centres.detach()[assign], atol=1e-6)   # forward value: the centres
    w = torch.tensor([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    (q * w).sum().backward()
    assert torch.equal(raw.grad, w)                            # identity gradient to the raw features
    assert torch.equal(centres.grad, torch.tensor([[1.0, 2.0], [8.0, 10.0]]))


def test_straight_through_through_normalisation_and_rendering(two_blobs):
    # the gradient also reaches raw features through F.normalize and the cached rasteriser weights
    from pipeline.memory.render import WeightCache
    inputs, _, _ = two_blobs
    cache = WeightCache(inputs.gaussians, inputs.views[:1], "dense")
    raw = torch.randn(inputs.gaussians.n, 3, requires_grad=True)
    centres = torch.randn(2, 3, requires_grad=True)
    assign = torch.arange(inputs.gaussians.n) % 2
    q = quantise_st(torch.nn.functional.normalize(raw, dim=1), centres, assign)
    img, _ = cache(inputs.views[0], q)
    img.sum().backward()
    assert raw.grad is not None and raw.grad.abs().sum() > 0
    assert centres.grad.abs().sum() > 0


def test_entries_do_not_mix_blobs(two_blobs, two_blob_memory):
    _, blob, _ = two_blobs
    entry = two_blob_memory.features["entry"]
    coarse = two_blob_memory.features["coarse"]
    for e in np.unique(entry[entry >= 0]):
        assert len(np.unique(blob[entry == e])) == 1, f"entry {e} spans both blobs"
    # the coarse level (feature + position) splits the two blobs apart
    c0, c1 = set(coarse[blob == 0]) - {-1}, set(coarse[blob == 1]) - {-1}
    assert c0 and c1 and c0.isdisjoint(c1)


def test_unseen_gaussians_get_no_entry(two_blobs, two_blob_memory):
    from pipeline.memory.render import WeightCache
    inputs, _, _ = two_blobs
    seen = WeightCache(inputs.gaussians, inputs.views, "dense").seen_weight.numpy()
    entry = two_blob_memory.features["entry"]
    assert (seen < 0.05).any()                        # blob interiors are hidden in every view
    assert (entry[seen < 0.05] == -1).all() and (entry[seen >= 0.05] >= 0).all()
