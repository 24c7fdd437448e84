"""Bootstrap over houses and McNemar's exact test on hand-made paired outcomes with known answers."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.stats import binomtest

from pipeline.eval.stats import bootstrap_pooled, discordant, mcnemar_exact


def test_mcnemar_exact_by_hand():
    # 6 discordant goals all favouring A: p = 2 * (1/2)^6
    assert mcnemar_exact(6, 0) == pytest.approx(2 / 64)
    assert mcnemar_exact(0, 6) == pytest.approx(2 / 64)
    # b = 3, c = 1: P(X <= 1 | n = 4) = (1 + 4) / 16, two-sided 10 / 16
    assert mcnemar_exact(3, 1) == pytest.approx(10 / 16)
    # balanced discordance and no discordance: p = 1 (capped)
    assert mcnemar_exact(1, 1) == 1.0 and mcnemar_exact(0, 0) == 1.0
    # b = 8, c = 2: (1 + 10 + 45) / 1024 * 2
    assert mcnemar_exact(8, 2) == pytest.approx(112 / 1024)
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)


@given(st.integers(0, 60), st.integers(0, 60))
@settings(max_examples=60, deadline=None)
def test_mcnemar_matches_scipy_binomial_and_is_symmetric(b, c):
    p = mcnemar_exact(b, c)
    assert p == mcnemar_exact(c, b)
    if b + c:
        assert p == pytest.approx(binomtest(b, b + c, 0.5).pvalue, rel=1e-9, abs=1e-12)


def test_discordant_counts_paired_outcomes():
    a = np.array([1, 1, 0, 0, 1, 0], bool)
    b = np.array([1, 0, 1, 0, 0, 0], bool)
    assert discordant(a, b) == (2, 1)
    with pytest.raises(ValueError):
        discordant(a, b[:3])


def test_bootstrap_two_houses_known_distribution():
    # house 0 solves none of its 10 goals, house 1 all: resampled pooled rate is 0, 0.5 or 1 with
    # probability 1/4, 1/2, 1/4, so the 95 % interval is [0, 1] and the point is 0.5
    v = np.r_[np.zeros(10), np.ones(10)]
    h = np.r_[np.zeros(10), np.ones(10)]
    iv = bootstrap_pooled(v, h, n_boot=4000, ci=0.95, seed=1)
    assert iv.value == 0.5 and iv.lo == 0.0 and iv.hi == 1.0
    assert (iv.n_goals, iv.n_houses) == (20, 2)
    # a 40 % interval of the same distribution is the middle outcome only
    iv40 = bootstrap_pooled(v, h, n_boot=4000, ci=0.4, seed=1)
    assert iv40.lo == iv40.hi == 0.5


def test_bootstrap_pools_goals_not_house_means():
    # house A: 1 of 1 goals, house B: 0 of 3: pooled = 1/4 (not the mean of rates, 1/2)
    iv = bootstrap_pooled(np.array([1.0, 0, 0, 0]), np.array(["A", "B", "B", "B"]), n_boot=200)
    assert iv.value == pytest.approx(0.25)


def test_identical_houses_give_a_zero_width_interval():
    v = np.tile([1.0, 0.0, 1.0, 1.0], 5)
    h = np.repeat(np.arange(5), 4)
    iv = bootstrap_pooled(v, h, n_boot=500)
    assert iv.value == iv.lo == iv.hi == 0.75


@given(st.lists(st.tuples(st.integers(1, 20), st.floats(0, 1)), min_size=1, max_size=12), st.integers(0, 5))
@settings(max_examples=40, deadline=None)
def test_bootstrap_interval_properties(houses, seed):
    rng = np.random.default_rng(seed)
    v, h = [], []
    for i, (n, rate) in enumerate(houses):
        v += list((rng.random(n) < rate).astype(float))
        h += [i] * n
    v, h = np.array(v), np.array(h)
    iv = bootstrap_pooled(v, h, n_boot=300, seed=seed)
    rates = [v[h == i].mean() for i in range(len(houses))]
    assert min(rates) - 1e-12 <= iv.lo <= iv.hi <= max(rates) + 1e-12
    assert iv.value == pytest.approx(v.mean())
    assert iv.n_houses == len(houses) and iv.n_goals == len(v)
