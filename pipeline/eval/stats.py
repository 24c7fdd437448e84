"""Statistics of the evaluation over many houses: cluster bootstrap over houses and McNemar's exact test.

Goals within a house are not independent (one memory answers them all), so intervals resample
*houses* (the cluster bootstrap): draw H houses with replacement, pool their goals (sum of
successes / number of goals), repeat, and take the percentile interval. Paired differences
(LagMemo - VLMaps on the same goal) are treated the same way. McNemar's exact test compares two
methods on the same goals from the discordant pairs alone: under the null each discordant goal
is equally likely to favour either method, so the two-sided p is twice the binomial tail.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts.

    ``b``: goals method A solved and B did not; ``c``: the reverse.
    p = min(1, 2 * P(X <= min(b, c))), X ~ Binomial(b + c, 1/2); p = 1 when there is no discordant goal.
    """
    b, c = int(b), int(c)
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got {b}, {c}")
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(comb(n, k) for k in range(min(b, c) + 1)) / 2.0 ** n
    return float(min(1.0, 2.0 * tail))


def discordant(a: np.ndarray, b: np.ndarray) -> tuple[int, int]:
    """(A right and B wrong, A wrong and B right) over paired boolean outcomes ``a``, ``b`` [G]."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if a.shape != b.shape:
        raise ValueError(f"paired outcomes differ in shape: {a.shape} vs {b.shape}")
    return int((a & ~b).sum()), int((~a & b).sum())


@dataclass
class Interval:
    """Pooled value over goals and its cluster-bootstrap percentile interval."""

    value: float          # pooled mean over all goals (sum / count)
    lo: float
    hi: float
    n_goals: int
    n_houses: int

    def as_dict(self) -> dict:
        return {"value": self.value, "lo": self.lo, "hi": self.hi, "n_goals": self.n_goals, "n_houses": self.n_houses}


def bootstrap_pooled(values: np.ndarray, houses: np.ndarray, n_boot: int = 10_000, ci: float = 0.95,
                     seed: int = 0) -> Interval:
    """Pooled mean of per-goal ``values`` [G] (success 0/1, a probability, or a paired difference) with a
    ``ci`` percentile interval from ``n_boot`` resamples of the houses ``houses`` [G] (any hashable label)."""
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    houses = np.asarray(houses).reshape(-1)
    if values.shape != houses.shape:
        raise ValueError(f"values {values.shape} and houses {houses.shape} differ")
    if len(values) == 0:
        return Interval(float("nan"), float("nan"), float("nan"), 0, 0)
    if not 0 < ci < 1:
        raise ValueError(f"ci must be in (0, 1), got {ci}")
    _, inv = np.unique(houses, return_inverse=True)
    sums = np.bincount(inv, weights=values)                         # [H]
    counts = np.bincount(inv).astype(np.float64)                    # [H]
    h = len(sums)
    idx = np.random.default_rng(seed).integers(0, h, size=(int(n_boot), h))   # [B, H]
    pooled = sums[idx].sum(1) / counts[idx].sum(1)                  # [B]
    a = (1 - ci) / 2
    lo, hi = np.quantile(pooled, [a, 1 - a])
    return Interval(float(sums.sum() / counts.sum()), float(lo), float(hi), int(len(values)), int(h))
