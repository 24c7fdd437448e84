"""k-means in plain PyTorch (k-means++ seeding, Lloyd iterations, empty-cluster re-seeding).

Written from the textbook description. Two details matter for the codebook:

* the centre update really moves the centres (mean of the assigned points,
  via ``index_add_``), it is not a no-op on a copy;
* a cluster that ends up empty is re-seeded at the point that is currently
  worst explained (largest distance to its centre), taken out of the cluster
  it belonged to, so no centre is left at zero or at a stale place.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class KMeansResult:
    centres: torch.Tensor   # [k, D]
    assign: torch.Tensor    # [N] int64 in 0..k-1
    counts: torch.Tensor    # [k] int64 points per cluster (0 only when N < k distinct points)
    iters: int              # Lloyd iterations run
    reseeded: int           # empty clusters re-seeded over the run


def sq_dists(x: torch.Tensor, c: torch.Tensor, chunk: int = 65536) -> torch.Tensor:
    """Squared Euclidean distances [N, k] between points x [N, D] and centres c [k, D]."""
    out = torch.empty(x.shape[0], c.shape[0], dtype=x.dtype, device=x.device)
    cc = (c * c).sum(1)                                           # [k]
    for s in range(0, x.shape[0], chunk):
        xs = x[s:s + chunk]
        out[s:s + chunk] = ((xs * xs).sum(1, keepdim=True) - 2 * xs @ c.T + cc).clamp_min_(0)
    return out


def nearest(x: torch.Tensor, c: torch.Tensor, chunk: int = 65536) -> tuple[torch.Tensor, torch.Tensor]:
    """(index [N] of the nearest centre, squared distance [N] to it)."""
    idx = torch.empty(x.shape[0], dtype=torch.long, device=x.device)
    d = torch.empty(x.shape[0], dtype=x.dtype, device=x.device)
    for s in range(0, x.shape[0], chunk):
        dist = sq_dists(x[s:s + chunk], c)
        d[s:s + chunk], idx[s:s + chunk] = dist.min(1)
    return idx, d


def kmeans_pp_init(x: torch.Tensor, k: int, generator: torch.Generator, sample: int = 20000) -> torch.Tensor:
    """k-means++ seeding on (a random subsample of at most ``sample`` of) x [N, D] -> [k, D]."""
    n = x.shape[0]
    if n > sample:
        x = x[torch.randperm(n, generator=generator)[:sample]]
        n = sample
    first = int(torch.randint(n, (1,), generator=generator))
    centres = [x[first]]
    d2 = ((x - x[first]) ** 2).sum(1)                              # [n]
    for _ in range(1, k):
        total = d2.sum()
        if total <= 0:                                             # fewer distinct points than k
            i = int(torch.randint(n, (1,), generator=generator))
        else:
            i = int(torch.multinomial(d2 / total, 1, generator=generator))
        centres.append(x[i])
        d2 = torch.minimum(d2, ((x - x[i]) ** 2).sum(1))
    return torch.stack(centres)


def update_centres(x: torch.Tensor, assign: torch.Tensor, k: int,
                   weights: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(weighted mean of the points of each cluster [k, D], counts [k]); empty clusters give zero rows."""
    w = torch.ones(x.shape[0], dtype=x.dtype, device=x.device) if weights is None else weights.to(x.dtype)
    sums = torch.zeros(k, x.shape[1], dtype=x.dtype, device=x.device).index_add_(0, assign, x * w[:, None])
    wsum = torch.zeros(k, dtype=x.dtype, device=x.device).index_add_(0, assign, w)
    counts = torch.bincount(assign, minlength=k)
    return sums / wsum.clamp_min(1e-12)[:, None], counts


def reseed_empty(x: torch.Tensor, centres: torch.Tensor, assign: torch.Tensor, dist: torch.Tensor,
                 counts: torch.Tensor) -> int:
    """Move every empty centre onto the worst-explained point of a cluster with >= 2 points (in place).

    Returns the number of centres re-seeded. Points are re-seeded in decreasing order of their
    distance to their current centre; each re-seeded point is moved to its new cluster so the
    next empty cluster takes a different point.
    """
    empty = torch.nonzero(counts == 0).flatten().tolist()
    if not empty:
        return 0
    order = torch.argsort(dist, descending=True)
    done, j = 0, 0
    for e in empty:
        while j < len(order) and counts[assign[order[j]]] < 2:
            j += 1
        if j >= len(order):
            break                                                  # fewer distinct points than clusters
        p = int(order[j])
        counts[assign[p]] -= 1
        assign[p] = e
        counts[e] = 1
        centres[e] = x[p]
        dist[p] = 0
        done += 1
        j += 1
    return done


def kmeans(x: torch.Tensor, k: int, iters: int = 30, generator: torch.Generator | None = None,
           init: torch.Tensor | None = None, weights: torch.Tensor | None = None,
           tol: float = 0.0) -> KMeansResult:
    """Lloyd's k-means on x [N, D].

    ``init`` [k, D] overrides k-means++ seeding. ``weights`` [N] (>= 0) give a weighted centre
    update. Stops when no assignment changes (or the centre shift is below ``tol``) or after
    ``iters`` iterations. Deterministic given ``generator``.
    """
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError(f"kmeans needs a non-empty [N, D] tensor, got shape {tuple(x.shape)}")
    if k < 1:
        raise ValueError(f"kmeans needs k >= 1, got {k}")
    g = generator if generator is not None else torch.Generator().manual_seed(0)
    centres = (kmeans_pp_init(x, k, g) if init is None else init.to(x.dtype).clone())  # [k, D]
    if centres.shape != (k, x.shape[1]):
        raise ValueError(f"kmeans init must be [{k}, {x.shape[1]}], got {tuple(centres.shape)}")
    assign, dist = nearest(x, centres)
    counts = torch.bincount(assign, minlength=k)
    reseeded = reseed_empty(x, centres, assign, dist, counts)
    it = 0
    for it in range(1, iters + 1):
        new_centres, counts = update_centres(x, assign, k, weights)
        # an empty cluster keeps its (re-seeded) centre until a point joins it
        new_centres = torch.where((counts > 0)[:, None], new_centres, centres)
        shift = (new_centres - centres).abs().max()
        centres = new_centres
        new_assign, dist = nearest(x, centres)
        counts = torch.bincount(new_assign, minlength=k)
        changed = bool((new_assign != assign).any())
        assign = new_assign
        r = reseed_empty(x, centres, assign, dist, counts)
        reseeded += r
        if (not changed and r == 0) or (tol > 0 and shift <= tol and r == 0):
            break
    # final centres consistent with the final assignment
    final, counts = update_centres(x, assign, k, weights)
    centres = torch.where((counts > 0)[:, None], final, centres)
    return KMeansResult(centres, assign, counts, it, reseeded)
