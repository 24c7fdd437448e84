import torch
from hypothesis import given, settings, strategies as st

from pipeline.memory.kmeans import kmeans, nearest, update_centres


def two_clusters(n=200, seed=0):
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(n, 2, generator=g) * 0.3 + torch.tensor([0.0, 0.0])
    b = torch.randn(n, 2, generator=g) * 0.3 + torch.tensor([10.0, 10.0])
    return torch.cat([a, b]), torch.cat([torch.zeros(n, dtype=torch.long), torch.ones(n, dtype=torch.long)])


def _matches(res, x, truth):
    # every true cluster maps to exactly one found cluster, and the centres are the true means
    found = {int(res.assign[truth == c].unique().item()) for c in (0, 1)}
    assert len(found) == 2
    for c in (0, 1):
        (a,) = res.assign[truth == c].unique().tolist()
        assert torch.allclose(res.centres[a], x[truth == c].mean(0), atol=1e-5)


def test_two_separated_clusters_found():
    x, truth = two_clusters()
    res = kmeans(x, 2, iters=20, generator=torch.Generator().manual_seed(1))
    _matches(res, x, truth)
    assert res.counts.tolist() in ([200, 200],)


def test_empty_cluster_is_reseeded_and_clusters_found():
    x, truth = two_clusters()
    # second centre far from every point: it starts empty and must be re-seeded, not left at its place
    init = torch.tensor([[5.0, 5.0], [1000.0, -1000.0]])
    res = kmeans(x, 2, iters=20, init=init)
    assert res.reseeded >= 1
    _matches(res, x, truth)
    assert (res.counts > 0).all()


def test_three_centres_on_two_clusters_leave_none_empty_or_zero():
    x, _ = two_clusters()
    init = torch.tensor([[0.0, 0.0], [0.1, 0.0], [-500.0, 0.0]])
    res = kmeans(x, 3, iters=30, init=init)
    assert (res.counts > 0).all()
    # no centre is stale: each one is the mean of its points
    for c in range(3):
        assert torch.allclose(res.centres[c], x[res.assign == c].mean(0), atol=1e-5)


def test_centre_update_moves_centres():
    # the reference code's bug: a centre update that changes nothing. Here one step must move them.
    x = torch.tensor([[0.0], [1.0], [9.0], [10.0]])
    assign = torch.tensor([0, 0, 1, 1])
    c, counts = update_centres(x, assign, 2)
    assert torch.allclose(c, torch.tensor([[0.5], [9.5]]))
    assert counts.tolist() == [2, 2]
    res = kmeans(x, 2, iters=5, init=torch.tensor([[0.0], [1.0]]))
    assert sorted(res.centres.flatten().tolist()) == [0.5, 9.5]


@settings(max_examples=25, deadline=None)
@given(n=st.integers(5, 60), k=st.integers(1, 6), seed=st.integers(0, 10_000))
def test_kmeans_properties(n, k, seed):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 3, generator=g, dtype=torch.float64)
    res = kmeans(x, k, iters=50, generator=g)
    assert int(res.counts.sum()) == n
    assert int((res.counts > 0).sum()) == min(n, k)        # distinct points: no cluster left empty
    idx, _ = nearest(x, res.centres)
    inertia = ((x - res.centres[res.assign]) ** 2).sum()
    best = ((x - res.centres[idx]) ** 2).sum()
    assert inertia <= best + 1e-9 or torch.isclose(inertia, best)
