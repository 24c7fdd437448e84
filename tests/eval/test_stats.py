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


# --- house-level statistics ----------------------------------------------------------------------
from pipeline.eval.stats import (houses_for_power, house_interval, house_means, sign_flip_test, t_interval,  # noqa: E402
                                 variance_components)


def test_sign_flip_by_hand():
    # 3 houses, all ahead: of the 8 sign vectors only all-plus and all-minus reach |sum| = 6 -> p = 2/8
    r = sign_flip_test(np.array([1.0, 2.0, 3.0]))
    assert r["p"] == pytest.approx(2 / 8) and r["exact"] and r["n_positive"] == 3
    # gaps 1, 1, -1: |sum| = 1; every vector has |sum| in {1, 3}, so p = 1
    assert sign_flip_test(np.array([1.0, 1.0, -1.0]))["p"] == pytest.approx(1.0)
    # gaps 3, 1, 1: sums 5 (x2 signs) and 3 (+-(3, 1, -1), +-(3, -1, 1)) reach >= 5 -> 2 / 8
    assert sign_flip_test(np.array([3.0, 1.0, 1.0]))["p"] == pytest.approx(2 / 8)
    # gaps 1, 1, 1, -1 (|sum| 2): the 6 of 16 vectors with two plus signs sum to 0, the other 10 reach 2
    assert sign_flip_test(np.array([1.0, 1, 1, -1]))["p"] == pytest.approx(10 / 16)
    assert sign_flip_test(np.array([3.0, 1, 1, 1]))["p"] == pytest.approx(2 / 16)
    # a zero gap flips to itself: two houses (0, 2) -> sums +-2 always reach 2 -> p = 1
    assert sign_flip_test(np.array([0.0, 2.0]))["p"] == 1.0 and sign_flip_test(np.zeros(0))["p"] == 1.0


def test_sign_flip_monte_carlo_agrees_with_exact():
    d = np.random.default_rng(0).normal(0.3, 1, 14)
    exact = sign_flip_test(d)["p"]
    mc = sign_flip_test(d, exact_max=5, n_mc=40_000, seed=3)
    assert not mc["exact"] and abs(mc["p"] - exact) < 0.01
    assert sign_flip_test(d, exact_max=5, n_mc=2000, seed=3)["p"] == sign_flip_test(d, exact_max=5, n_mc=2000, seed=3)["p"]


@given(st.lists(st.floats(-1, 1, allow_nan=False), min_size=1, max_size=10))
@settings(max_examples=50, deadline=None)
def test_sign_flip_properties(g):
    d = np.array(g)
    r = sign_flip_test(d)
    assert 2 / 2 ** len(d) - 1e-12 <= r["p"] <= 1.0 or np.all(d == 0)
    assert r["p"] == pytest.approx(sign_flip_test(-d)["p"])                 # symmetric in the sign
    assert r["p"] == pytest.approx(sign_flip_test(d[::-1])["p"])            # order-free


def test_t_interval_by_hand():
    # houses 0.4, 0.6: mean 0.5, sd 0.1414, t_{1, .975} = 12.706 -> half width 12.706 * 0.1 = 1.2706
    m, lo, hi = t_interval(np.array([0.4, 0.6]))
    assert m == pytest.approx(0.5) and hi - m == pytest.approx(12.7062 * 0.1, rel=1e-4) and m - lo == pytest.approx(hi - m)
    assert np.isnan(t_interval(np.array([0.5]))[1])
    iv = house_interval(np.array([1.0, 0, 0, 0, 1, 1]), np.array([0, 0, 0, 0, 1, 1]))
    assert iv.value == pytest.approx((0.25 + 1.0) / 2) and (iv.n_goals, iv.n_houses) == (6, 2)   # mean of house means


def test_t_interval_covers_and_the_percentile_bootstrap_undercovers_with_few_houses():
    rng = np.random.default_rng(7)
    H, sims, truth = 6, 1500, 0.5
    hit_t = hit_b = 0
    for s in range(sims):
        means = rng.normal(truth, 0.1, H)                                   # per-house success
        _, lo, hi = t_interval(means, 0.95)
        hit_t += lo <= truth <= hi
        b = bootstrap_pooled(means, np.arange(H), n_boot=400, seed=s)
        hit_b += b.lo <= truth <= b.hi
    assert 0.93 <= hit_t / sims <= 0.97                                     # nominal 95 %
    assert hit_b / sims < 0.91                                              # the percentile bootstrap: ~88 % at H = 6


def test_houses_for_power_known_cases():
    # Cohen's tables, paired / one-sample t, alpha 0.05 two-sided, power 0.8: d = 1 -> 10, d = 0.5 -> 34
    assert houses_for_power(1.0, 1.0) == 10 and houses_for_power(2.0, 1.0) == 34
    # z approximation: ((1.96 + 0.8416) * 8.7 / 5)^2 = 23.76 -> 24 houses (the estimate)
    assert houses_for_power(8.7, 5.0, method="normal") == 24
    assert houses_for_power(8.7, 5.0) == 26                                 # the t version needs two more
    assert houses_for_power(8.7, 5.0, power=0.9) > 26 and houses_for_power(4.0, 5.0) < 26
    with pytest.raises(ValueError):
        houses_for_power(0.0, 5.0)


def test_variance_components_by_hand():
    # house A: runs 0.5, 0.7 (var 0.02), house B: runs 0.1, 0.1 (var 0): sd_seed = sqrt(0.01) = 0.1;
    # house means 0.6, 0.1 -> sd_house = 0.3536
    v = np.array([1, 0, 1, 1, 0, 1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0], float)
    # 10 goals per (house, run): A run0 = first 10 ... build explicitly instead
    vals, houses, runs = [], [], []
    for h, rates in (("A", (0.5, 0.7)), ("B", (0.1, 0.1))):
        for r, rate in enumerate(rates):
            k = int(round(rate * 10))
            vals += [1.0] * k + [0.0] * (10 - k)
            houses += [h] * 10
            runs += [f"seed={r}"] * 10
    vc = variance_components(np.array(vals), np.array(houses), np.array(runs))
    assert vc["sd_seed"] == pytest.approx(0.1) and vc["sd_house"] == pytest.approx(np.std([0.6, 0.1], ddof=1))
    assert vc["runs_per_house"] == 2 and vc["n_houses"] == 2
    assert np.isnan(variance_components(v, np.repeat(["A", "B"], 10), np.zeros(20))["sd_seed"])
    labels, means = house_means(np.array(vals), np.array(houses))
    assert list(labels) == ["A", "B"] and means == pytest.approx([0.6, 0.1])
