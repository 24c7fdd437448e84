"""Statistics of the evaluation over many houses: the house is the unit.

Goals within a house are not independent (one memory answers them all), so every primary figure
works on per-house values:

* **primary test**: the exact sign-flip permutation test over the per-house gaps d_h (A - B, the
  house's mean success difference). Under H0 (no difference in any house, exchangeable paired
  outcomes) each d_h is as likely to be +|d_h| as -|d_h|; the two-sided p is the share of the
  2^H sign vectors whose |mean| reaches the observed |mean| (identity included, so p >= 2 / 2^H).
  Up to ``exact_max`` (20) houses every sign vector is enumerated; beyond, ``n_mc`` random ones
  with a fixed seed, p = (1 + hits) / (1 + n_mc).
* **interval**: a Student-t interval over the house means, mean_h +- t_{H-1} sd_h / sqrt(H). With
  H = 13-30 houses, each mean over 60 goals, the house means are close to normal (a CLT over
  goals), and the t quantile accounts for the sd estimated from few clusters, which the
  percentile cluster bootstrap does not: its resampling variance is (H - 1) / H of the unbiased one
  and its quantiles come from only H distinct values, so it under-covers with few houses
  (tests/eval/test_stats.py measures both). The bootstrap is kept beside it as a secondary figure.
* **goal-level secondary**: McNemar's exact test on the discordant goals. It treats goals as
  independent, which they are not (they cluster by house), so its p is optimistic; reported with
  that caveat only.
* **sizing**: :func:`houses_for_power`, the number of houses for a paired t test over house gaps
  (the permutation test's large-sample equivalent) to reach the power for a gap ``delta`` given
  the per-house sd of the gap (noncentral t; ``method="normal"`` for the z approximation).
* **run-to-run noise**: :func:`variance_components` splits per-house success over several runs
  (codebook seeds) into the seed variance (within a house) and the house-to-house variance.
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


def house_means(values: np.ndarray, houses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(house labels [H], mean of ``values`` per house [H]) in sorted label order."""
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    houses = np.asarray(houses).reshape(-1)
    if values.shape != houses.shape:
        raise ValueError(f"values {values.shape} and houses {houses.shape} differ")
    labels, inv = np.unique(houses, return_inverse=True)
    return labels, np.bincount(inv, weights=values, minlength=len(labels)) / np.bincount(inv, minlength=len(labels))


def sign_flip_test(gaps: np.ndarray, exact_max: int = 20, n_mc: int = 100_000, seed: int = 0) -> dict:
    """Two-sided sign-flip permutation test of mean(gaps) = 0 over per-house gaps [H] (see module doc).

    Returns {p, n_houses, exact, n_positive, n_negative, n_zero, mean}. ``exact``: every one of the
    2^H sign vectors enumerated (H <= ``exact_max``), else ``n_mc`` Monte Carlo vectors (``seed``)."""
    d = np.asarray(gaps, dtype=np.float64).reshape(-1)
    H = len(d)
    out = {"n_houses": H, "n_positive": int((d > 0).sum()), "n_negative": int((d < 0).sum()),
           "n_zero": int((d == 0).sum()), "mean": float(d.mean()) if H else float("nan")}
    if H == 0:
        return {**out, "p": 1.0, "exact": True}
    obs = abs(d.sum())
    tol = 1e-12 * max(1.0, float(np.abs(d).sum()))
    if H <= int(exact_max):
        signs = ((np.arange(2 ** H)[:, None] >> np.arange(H)[None]) & 1) * 2 - 1      # [2^H, H]
        hits = int((np.abs(signs @ d) >= obs - tol).sum())
        return {**out, "p": hits / 2 ** H, "exact": True}
    rng = np.random.default_rng(seed)
    hits = 0
    for i in range(0, int(n_mc), 10_000):
        s = rng.integers(0, 2, size=(min(10_000, int(n_mc) - i), H)) * 2 - 1
        hits += int((np.abs(s @ d) >= obs - tol).sum())
    return {**out, "p": (1 + hits) / (1 + int(n_mc)), "exact": False}


def t_interval(house_values: np.ndarray, ci: float = 0.95) -> tuple[float, float, float]:
    """(mean, lo, hi): Student-t interval over per-house values [H] (NaN bounds for H < 2)."""
    from scipy import stats as st

    x = np.asarray(house_values, dtype=np.float64).reshape(-1)
    if not 0 < ci < 1:
        raise ValueError(f"ci must be in (0, 1), got {ci}")
    if len(x) == 0:
        return float("nan"), float("nan"), float("nan")
    m = float(x.mean())
    if len(x) < 2:
        return m, float("nan"), float("nan")
    half = float(st.t.ppf(0.5 + ci / 2, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))
    return m, m - half, m + half


def house_interval(values: np.ndarray, houses: np.ndarray, ci: float = 0.95) -> Interval:
    """Mean over houses of the per-house mean of ``values`` [G], with its :func:`t_interval`."""
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    labels, means = house_means(values, houses)
    m, lo, hi = t_interval(means, ci)
    return Interval(m, lo, hi, int(len(values)), int(len(labels)))


def houses_for_power(sd: float, delta: float, alpha: float = 0.05, power: float = 0.8,
                     method: str = "t", n_max: int = 10_000) -> int:
    """Smallest number of houses H for which a two-sided paired test at level ``alpha`` over the per-house
    gaps (sd ``sd`` between houses) detects a true mean gap ``delta`` with probability >= ``power``.

    ``method="t"``: exact power of the one-sample t test, noncentral t with df = H - 1 and noncentrality
    delta sqrt(H) / sd (H >= 2). ``method="normal"``: ceil(((z_{1-alpha/2} + z_power) sd / delta)^2)."""
    from scipy import stats as st

    if not (sd > 0 and delta > 0 and 0 < alpha < 1 and 0 < power < 1):
        raise ValueError(f"need sd > 0, delta > 0, alpha and power in (0, 1); got {sd}, {delta}, {alpha}, {power}")
    if method == "normal":
        return int(np.ceil(((st.norm.ppf(1 - alpha / 2) + st.norm.ppf(power)) * sd / delta) ** 2))
    if method != "t":
        raise ValueError(f"method must be 't' or 'normal', got {method!r}")
    for n in range(2, int(n_max) + 1):
        df, nc = n - 1, delta * np.sqrt(n) / sd
        crit = st.t.ppf(1 - alpha / 2, df)
        if 1 - st.nct.cdf(crit, df, nc) + st.nct.cdf(-crit, df, nc) >= power:
            return n
    raise ValueError(f"more than {n_max} houses needed for sd {sd}, delta {delta}")


def variance_components(values: np.ndarray, houses: np.ndarray, runs: np.ndarray) -> dict:
    """Seed (run-to-run) and house-to-house spread of per-(house, run) mean success.

    ``values`` [G] per-goal outcomes of one method, ``houses`` [G], ``runs`` [G] (e.g. the codebook-seed
    override). Returns {n_houses, runs_per_house, sd_seed: sqrt of the mean within-house variance of the
    house's run means (ddof 1; NaN with one run), sd_house: sd over houses of the run-averaged house means
    (ddof 1), sd_house_of_means_from_seed: sd_seed / sqrt(runs), the part of sd_house that seed noise alone
    would explain}."""
    df = _frame(values, houses, runs)
    hr = df.groupby(["house", "run"])["v"].mean().reset_index()
    k = hr.groupby("house")["run"].nunique()
    within = hr.groupby("house")["v"].var(ddof=1)
    hm = hr.groupby("house")["v"].mean()
    sd_seed = float(np.sqrt(within.mean())) if (k >= 2).any() else float("nan")
    runs_per = int(k.min()) if len(k) else 0
    return {"n_houses": int(len(hm)), "runs_per_house": runs_per, "sd_seed": sd_seed,
            "sd_house": float(hm.std(ddof=1)) if len(hm) > 1 else float("nan"),
            "sd_house_of_means_from_seed": sd_seed / np.sqrt(runs_per) if runs_per >= 2 else float("nan")}


def _frame(values, houses, runs):
    import pandas as pd

    return pd.DataFrame({"v": np.asarray(values, np.float64).reshape(-1), "house": np.asarray(houses).reshape(-1),
                         "run": np.asarray(runs).reshape(-1)})
