"""Statistics of the report against published values, brute-force references and hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from magslam_warp.report import stats


def _wilson_bisect(k: int, n: int, z: float) -> tuple[float, float]:
    """Wilson limits by solving the score equation (p_hat - p)^2 = z^2 p (1 - p) / n numerically."""
    phat = k / n
    f = lambda p: (phat - p) ** 2 - z * z * p * (1 - p) / n  # noqa: E731

    def root(lo, hi):
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if (f(lo) > 0) == (f(mid) > 0):
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    low = 0.0 if k == 0 else root(0.0, phat)
    high = 1.0 if k == n else root(phat, 1.0)
    return low, high


# --- Wilson ------------------------------------------------------------------------------------
def test_wilson_known_value():
    low, high = stats.wilson_interval(81, 263)
    assert low == pytest.approx(0.2553, abs=5e-5)
    assert high == pytest.approx(0.3662, abs=5e-5)


@pytest.mark.parametrize("k,n", [(0, 1), (0, 10), (10, 10), (3, 7), (81, 263), (499, 1000), (1, 2)])
def test_wilson_matches_score_equation(k, n):
    z = stats.normal_quantile(0.95)
    assert stats.wilson_interval(k, n) == pytest.approx(_wilson_bisect(k, n, z), abs=1e-9)


def test_wilson_edges_and_confidence():
    low, high = stats.wilson_interval(0, 20)
    assert low == 0.0 and high == pytest.approx(1.96 ** 2 / (20 + 1.96 ** 2), rel=1e-3)
    low, high = stats.wilson_interval(20, 20)
    assert high == 1.0 and low == pytest.approx(20 / (20 + 1.96 ** 2), rel=1e-3)
    assert stats.wilson_interval(0, 0) == (0.0, 1.0)
    w90 = stats.wilson_interval(30, 100, 0.90)
    w99 = stats.wilson_interval(30, 100, 0.99)
    assert w99[0] < w90[0] < 0.3 < w90[1] < w99[1]
    assert stats.normal_quantile(0.95) == pytest.approx(1.959964, abs=1e-6)
    with pytest.raises(ValueError):
        stats.wilson_interval(5, 4)


def test_wilson_coverage_is_near_nominal():
    """Seeded Monte Carlo: 95% Wilson intervals cover p = 0.3 with n = 50 in 93-97% of samples."""
    rng = np.random.default_rng(7)
    draws = rng.binomial(50, 0.3, size=4000)
    cover = np.mean([lo <= 0.3 <= hi for lo, hi in (stats.wilson_interval(k, 50) for k in draws)])
    assert 0.93 <= cover <= 0.97


# --- McNemar -----------------------------------------------------------------------------------
def test_mcnemar_known_values():
    assert stats.mcnemar_exact(1, 9) == 0.021484375
    assert stats.mcnemar_exact(9, 1) == 0.021484375
    assert stats.mcnemar_exact(0, 0) == 1.0
    assert stats.mcnemar_exact(5, 5) == 1.0
    assert stats.mcnemar_exact(0, 6) == pytest.approx(2 / 64)
    assert stats.mcnemar_exact(0, 1) == 1.0


@pytest.mark.parametrize("b,c", [(3, 11), (0, 25), (12, 14), (40, 70)])
def test_mcnemar_brute_force(b, c):
    """Two-sided binomial test = P(outcome at most as likely as observed) under Binomial(n, 1/2)."""
    n = b + c
    pmf = np.array([math.comb(n, i) for i in range(n + 1)], dtype=float) / 2.0 ** n
    expected = min(1.0, pmf[pmf <= pmf[b] * (1 + 1e-12)].sum())
    assert stats.mcnemar_exact(b, c) == pytest.approx(expected, rel=1e-9)


def test_mcnemar_large_counts_stay_finite():
    p = stats.mcnemar_exact(1500, 1700)
    assert 0.0 < p < 0.05


# --- paired difference ---------------------------------------------------------------------------
def test_newcombe_published_example():
    """Fagerland, Lydersen & Laake (Cavo et al. 2012 data): -0.0621 (95% CI -0.1186 to -0.0046)."""
    theta, low, high = stats.newcombe_paired_ci(59, 6, 16, 80)
    assert theta == pytest.approx(-0.0621, abs=5e-5)
    assert low == pytest.approx(-0.1186, abs=5e-5)
    assert high == pytest.approx(-0.0046, abs=5e-5)


def test_newcombe_by_hand_without_correlation():
    """Small table whose phi is corrected to 0: the limits reduce to the square-and-add of two Wilsons."""
    a, b, c, d = 2, 3, 1, 4      # ad - bc = 5 = n/2, so phi = 0
    n = 10
    l1, u1 = stats.wilson_interval(5, n)
    l2, u2 = stats.wilson_interval(3, n)
    theta, low, high = stats.newcombe_paired_ci(a, b, c, d)
    assert theta == pytest.approx(0.2)
    assert low == pytest.approx(0.2 - math.hypot(0.5 - l1, u2 - 0.3))
    assert high == pytest.approx(0.2 + math.hypot(u1 - 0.5, 0.3 - l2))


def test_newcombe_agrees_with_wald_for_large_n():
    theta, low, high = stats.newcombe_paired_ci(900, 300, 200, 600)
    _, wlow, whigh = stats.wald_paired_ci(900, 300, 200, 600)
    assert theta == pytest.approx(0.05)
    assert low == pytest.approx(wlow, abs=2e-3) and high == pytest.approx(whigh, abs=2e-3)


def test_paired_comparison_edge_cases():
    # no discordant pairs
    r = stats.paired_comparison([1, 1, 0, 0], [1, 1, 0, 0])
    assert (r.b, r.c, r.p_value, r.difference) == (0, 0, 1.0, 0.0)
    assert r.low < 0 < r.high
    # all discordant one way: the new condition wins every pair
    r = stats.paired_comparison([0] * 8, [1] * 8)
    assert (r.n, r.b, r.c) == (8, 0, 8)
    assert r.p_value == pytest.approx(2 / 256)
    assert r.difference == 1.0 and r.high == 1.0 and 0.5 < r.low < 1.0
    # n = 0
    r = stats.paired_comparison([], [])
    assert r.n == 0 and r.p_value == 1.0 and math.isnan(r.difference) and math.isnan(r.low)
    with pytest.raises(ValueError):
        stats.paired_comparison([1, 0], [1])


def test_paired_comparison_orientation():
    base = [1, 0, 0, 0, 1, 0, 1, 0, 0, 0]
    new = [1, 1, 1, 1, 0, 1, 1, 1, 0, 1]
    r = stats.paired_comparison(base, new)
    assert (r.both, r.b, r.c, r.neither) == (2, 1, 6, 1)
    assert r.difference == pytest.approx(0.8 - 0.3)
    assert r.p_value == pytest.approx(stats.mcnemar_exact(1, 6))
    assert r.low < r.difference < r.high


# --- medians -----------------------------------------------------------------------------------
def test_median_iqr():
    assert all(math.isnan(v) for v in stats.median_iqr([]))
    assert all(math.isnan(v) for v in stats.median_iqr([None, float("nan")]))
    assert stats.median_iqr([4, None, 1, 3, 2, float("nan")]) == (2.5, 1.75, 3.25)
    assert stats.median_iqr(np.array([5.0])) == (5.0, 5.0, 5.0)


# --- Kaplan-Meier ------------------------------------------------------------------------------
def test_kaplan_meier_hand_example():
    """Times 1, 2, 2+, 3, 4+, 5 (+ = censored). By hand:
    t=1: 6 at risk, 1 event  -> S = 5/6
    t=2: 5 at risk, 1 event (the censoring at 2 is still at risk) -> S = 5/6 * 4/5 = 2/3
    t=3: 3 at risk, 1 event  -> S = 2/3 * 2/3 = 4/9
    t=5: 1 at risk, 1 event  -> S = 0
    Greenwood at t=3: S^2 (1/30 + 1/20 + 1/6) = (16/81) (1/4) = 4/81.
    """
    km = stats.kaplan_meier([1, 2, 2, 3, 4, 5], [1, 1, 0, 1, 0, 1], band="plain")
    np.testing.assert_array_equal(km.time, [1, 2, 3, 5])
    np.testing.assert_allclose(km.survival, [5 / 6, 2 / 3, 4 / 9, 0.0])
    np.testing.assert_array_equal(km.at_risk, [6, 5, 3, 1])
    np.testing.assert_array_equal(km.censored_times, [2, 4])
    sd3 = math.sqrt(4 / 81)
    z = stats.normal_quantile(0.95)
    assert km.low[2] == pytest.approx(4 / 9 - z * sd3)
    assert km.high[2] == pytest.approx(4 / 9 + z * sd3)
    sd1 = (5 / 6) * math.sqrt(1 / 30)
    assert km.high[0] == pytest.approx(min(1.0, 5 / 6 + z * sd1))
    assert math.isnan(km.low[3])
    assert km.median == 3.0
    np.testing.assert_allclose(km.at([0, 1, 2.5, 4, 10]), [1, 5 / 6, 2 / 3, 4 / 9, 0])


def test_kaplan_meier_loglog_band_inside_unit_interval():
    km = stats.kaplan_meier([1, 2, 2, 3, 4, 5], [1, 1, 0, 1, 0, 1])
    assert km.band == "loglog"
    s = km.survival[:3]
    assert np.all((km.low[:3] > 0) & (km.low[:3] < s) & (km.high[:3] > s) & (km.high[:3] < 1))
    # log-log limits by hand at t = 1: sd_ll = sqrt(1/30) / |log(5/6)|
    sd_ll = math.sqrt(1 / 30) / abs(math.log(5 / 6))
    z = stats.normal_quantile(0.95)
    assert km.low[0] == pytest.approx((5 / 6) ** math.exp(z * sd_ll))
    assert km.high[0] == pytest.approx((5 / 6) ** math.exp(-z * sd_ll))


def test_kaplan_meier_censored_runs_are_kept_not_dropped():
    """Censoring at the budget keeps those runs in the risk set, so S stays above the naive value."""
    times = [3, 5, 60, 60, 60]
    km = stats.kaplan_meier(times, [1, 1, 0, 0, 0])
    np.testing.assert_allclose(km.survival, [0.8, 0.6])
    assert math.isnan(km.median)            # 60% never relocalized: no median
    dropped = stats.kaplan_meier([3, 5], [1, 1])
    assert dropped.median == 3.0            # what dropping the censored runs would wrongly claim


def test_kaplan_meier_empty_and_all_censored():
    km = stats.kaplan_meier([], [])
    assert km.n == 0 and km.time.size == 0 and math.isnan(km.median)
    np.testing.assert_array_equal(km.at([0, 5]), [1, 1])
    km = stats.kaplan_meier([10, 10], [0, 0])
    assert km.event_count == 0 and math.isnan(km.median) and km.censored_times.tolist() == [10, 10]
    km = stats.kaplan_meier([2, 2, 2], [1, 1, 1])
    np.testing.assert_array_equal(km.survival, [0.0])
    assert km.median == 2.0
    with pytest.raises(ValueError):
        stats.kaplan_meier([1, np.inf], [1, 0])


def test_logrank_hand_example():
    """Groups (1, 2, 3) vs (4, 5, 6), all events: O_a = 3, E_a = 1/2 + 2/5 + 1/4 = 1.15,
    V = 1/4 + 6/25 + 3/16 = 0.6775, chi2 = 1.85^2 / 0.6775."""
    chi2, p = stats.logrank_test([1, 2, 3], [1, 1, 1], [4, 5, 6], [1, 1, 1])
    assert chi2 == pytest.approx(1.85 ** 2 / 0.6775)
    assert p == pytest.approx(math.erfc(math.sqrt(chi2 / 2)))
    assert stats.logrank_test([1, 2], [1, 1], [1, 2], [1, 1]) == pytest.approx((0.0, 1.0))
    assert stats.logrank_test([5], [0], [5], [0]) == (0.0, 1.0)


def test_pointwise_band():
    curves = [([0, 1, 2], [1.0, 2.0, 3.0]), ([0, 2], [3.0, 5.0]), ([0, 1, 2, 3], [2.0, np.nan, 4.0, 9.0])]
    it, med, q25, q75, count = stats.pointwise_band(curves)
    np.testing.assert_array_equal(it, [0, 1, 2, 3])
    np.testing.assert_array_equal(count, [3, 1, 3, 1])
    np.testing.assert_allclose(med, [2.0, 2.0, 4.0, 9.0])
    np.testing.assert_allclose(q25, [1.5, 2.0, 3.5, 9.0])
    it, *_ = stats.pointwise_band(curves, min_count=2)
    np.testing.assert_array_equal(it, [0, 2])
    assert stats.pointwise_band([])[0].size == 0
