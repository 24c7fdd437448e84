import math

import torch
import torch.nn.functional as F
from hypothesis import given, settings, strategies as st

from pipeline.memory.features import (cohesion_loss, learn_instance_features, mask_means, separation_loss,
                                      subsample_per_group)
from pipeline.memory.render import WeightCache


def test_mask_means_and_cohesion_by_hand():
    feat = torch.tensor([[0.0, 0.0], [2.0, 0.0], [5.0, 5.0]])
    lab = torch.tensor([0, 0, 2])
    mu, counts = mask_means(feat, lab, 3)
    assert torch.allclose(mu, torch.tensor([[1.0, 0.0], [0.0, 0.0], [5.0, 5.0]]))
    assert counts.tolist() == [2, 0, 1]
    # distances to own mean: 1, 1, 0 -> mean 2/3
    assert math.isclose(float(cohesion_loss(feat, lab, mu)), 2 / 3, rel_tol=1e-6)


def test_separation_loss_by_hand():
    mu = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    assert math.isclose(float(separation_loss(mu, eps=0.1)), 1 / 1.1, rel_tol=1e-6)
    # three means: pair distances^2 1 (closest, weight 1), 4 (weight 0.5^0.5), 9 (farthest, weight 0.5)
    mu = torch.tensor([[0.0], [1.0], [3.0]])
    w = torch.tensor([1.0, 0.5 ** 0.5, 0.5])
    inv = torch.tensor([1 / 1.1, 1 / 4.1, 1 / 9.1])
    expect = float((w * inv).sum() / w.sum())
    assert math.isclose(float(separation_loss(mu, eps=0.1, rank_decay=0.5)), expect, rel_tol=1e-6)
    assert float(separation_loss(mu[:1])) == 0.0


def test_separation_gradient_pushes_means_apart():
    mu = torch.tensor([[0.0, 0.0], [0.5, 0.0]], requires_grad=True)
    separation_loss(mu).backward()
    assert mu.grad[0, 0] > 0 and mu.grad[1, 0] < 0          # descent moves them apart


@settings(max_examples=30, deadline=None)
@given(labels=st.lists(st.integers(0, 4), min_size=0, max_size=80), cap=st.integers(0, 6), seed=st.integers(0, 99))
def test_subsample_per_group_caps_each_label(labels, cap, seed):
    lab = torch.tensor(labels, dtype=torch.long)
    idx = subsample_per_group(lab, cap, torch.Generator().manual_seed(seed))
    assert len(set(idx.tolist())) == len(idx)               # no duplicates
    for v in range(5):
        n_in = int((lab == v).sum())
        n_out = int((lab[idx] == v).sum())
        assert n_out == (n_in if cap == 0 else min(n_in, cap))


def test_training_separates_the_two_blobs(two_blobs, make_config):
    inputs, blob, _ = two_blobs
    cfg = make_config()
    cache = WeightCache(inputs.gaussians, inputs.views, "dense")
    raw, hist = learn_instance_features(cache, inputs.gaussians.n, inputs.views, cfg.features, cfg.dim,
                                        torch.Generator().manual_seed(0))
    assert hist[-1]["cohesion"] < hist[0]["cohesion"]
    f = F.normalize(raw, dim=1)
    # visible Gaussians (weight in some view) of each blob agree with each other and differ across blobs
    seen = torch.zeros(inputs.gaussians.n, dtype=torch.bool)
    for w in cache.weights:
        seen[w.gaussian.long()[w.weight > 0.05]] = True
    b = torch.from_numpy(blob)
    m0 = F.normalize(f[seen & (b == 0)].mean(0), dim=0)
    m1 = F.normalize(f[seen & (b == 1)].mean(0), dim=0)
    assert float(m0 @ m1) < 0.5
    assert float((f[seen & (b == 0)] @ m0).mean()) > 0.8
