"""Dispersion statistics against closed forms and known distributions (NumPy only)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from edla_jax.dispersion.statistics import (
    describe,
    downrange_crossrange_m,
    exceedance,
    footprint_ellipse,
    percentile_interval,
)
from edla_jax.plots.dispersion import ellipse_points, running_statistics


def test_describe_matches_numpy():
    x = np.random.default_rng(0).normal(3.0, 2.0, 1000)
    d = describe(x)
    assert d["mean"] == pytest.approx(x.mean()) and d["std"] == pytest.approx(x.std(ddof=1))
    assert d["percentiles"]["99.87"] == pytest.approx(np.percentile(x, 99.87))
    assert describe(np.array([]))["count"] == 0


def test_percentile_interval_covers_the_true_quantile_at_its_confidence():
    """Coverage over 2000 repetitions of n = 500 normal samples: an exact distribution-free
    95 % interval covers at least 95 % (binomial order statistics are conservative);
    the count of covers is Binomial(2000, >=0.95), 5 standard deviations below 0.95 is 0.925."""
    rng = np.random.default_rng(1)
    for p in (50.0, 99.0):
        true = stats.norm.ppf(p / 100)
        covered = 0
        for _ in range(2000):
            _, lo, hi = percentile_interval(rng.normal(size=500), p, 0.95)
            covered += lo <= true <= hi
        assert covered / 2000 >= 0.925, (p, covered)


def test_percentile_interval_is_nan_where_n_is_too_small():
    _, lo, hi = percentile_interval(np.arange(100.0), 99.87, 0.95)
    assert math.isnan(hi) and not math.isnan(lo)


def test_exceedance_clopper_pearson_closed_forms():
    # k = 0 of n: upper bound 1 - (alpha/2)^(1/n); k = n: lower bound (alpha/2)^(1/n).
    x = np.zeros(100)
    e = exceedance(x, 1.0, 0.95)
    assert e["probability"] == 0.0 and e["lower"] == 0.0
    assert e["upper"] == pytest.approx(1 - 0.025 ** (1 / 100), rel=1e-10)
    e = exceedance(x + 2.0, 1.0, 0.95)
    assert e["probability"] == 1.0 and e["lower"] == pytest.approx(0.025 ** (1 / 100), rel=1e-10)
    # An interior case against scipy's own binomtest interval (the same exact method).
    x = np.r_[np.zeros(90), np.ones(10) * 5]
    e = exceedance(x, 1.0, 0.95)
    ci = stats.binomtest(10, 100).proportion_ci(0.95, method="exact")
    assert (e["lower"], e["upper"]) == pytest.approx((ci.low, ci.high), rel=1e-10)


def test_footprint_ellipse_of_a_known_covariance():
    rng = np.random.default_rng(2)
    angle = math.radians(30.0)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    cov = rot @ np.diag([4000.0**2, 1000.0**2]) @ rot.T
    pts = rng.multivariate_normal([1.0e6, -2.0e4], cov, size=200_000)
    e = footprint_ellipse(pts[:, 0], pts[:, 1], 3.0)
    # Sample std error ~ 1/sqrt(2n) = 0.16 %: 1 % is six of them.
    assert e["semi_major_m"] == pytest.approx(12000.0, rel=0.01)
    assert e["semi_minor_m"] == pytest.approx(3000.0, rel=0.01)
    assert e["orientation_deg"] == pytest.approx(30.0, abs=0.5)
    assert e["centre_downrange_m"] == pytest.approx(1.0e6, abs=50.0)
    # A bivariate normal has 1 - exp(-9/2) = 98.89 % inside the 3-sigma ellipse.
    assert e["inside_fraction"] == pytest.approx(1 - math.exp(-4.5), abs=0.002)
    boundary = ellipse_points(e, 50)
    rel = boundary - [e["centre_downrange_m"], e["centre_crossrange_m"]]
    m2 = np.einsum("ni,ij,nj->n", rel, np.linalg.inv(np.asarray(e["covariance_m2"])), rel)
    np.testing.assert_allclose(m2, 9.0, rtol=1e-9)


def test_downrange_crossrange_on_the_sphere():
    R = 6371e3
    lon0, lat0 = math.radians(10.0), math.radians(0.0)
    # Heading East along the equator: a point 5 deg east is 5 deg downrange, no crossrange;
    # a point 1 deg south of it is to the right of the heading (positive crossrange).
    d, c = downrange_crossrange_m(lon0, lat0, math.radians(90.0), np.radians([15.0, 15.0]), np.radians([0.0, -1.0]), R)
    assert d[0] == pytest.approx(R * math.radians(5.0), rel=1e-12) and abs(c[0]) < 1e-6
    assert c[1] == pytest.approx(R * math.radians(1.0), rel=1e-9) and c[1] > 0
    # Heading North from (10 E, 0): a point at 20 N, 10 E is 20 deg downrange.
    d, c = downrange_crossrange_m(lon0, lat0, 0.0, np.radians([10.0]), np.radians([20.0]), R)
    assert d[0] == pytest.approx(R * math.radians(20.0), rel=1e-12) and abs(c[0]) < 1e-6


def test_running_statistics_end_at_the_full_sample_statistics():
    x = np.random.default_rng(3).normal(size=5000)
    conv = running_statistics(x)
    assert conv["n"][-1] == 5000
    assert conv["mean"][-1] == pytest.approx(x.mean())
    assert conv["percentiles"]["99"][-1] == pytest.approx(np.percentile(x, 99))


def test_binomial_quantile_is_scipy_stats_binom_ppf():
    """The bisection on scipy.special.bdtr gives scipy.stats' binomial quantile exactly,
    including the tails the percentile intervals use."""
    from scipy import stats

    from edla_jax.dispersion.statistics import binomial_quantile

    rng = np.random.default_rng(1)
    for _ in range(400):
        n = int(rng.integers(1, 300_000))
        p = float(rng.choice([0.0013, 0.01, 0.5, 0.99, 0.9987, rng.uniform()]))
        q = float(rng.choice([0.025, 0.975, 0.0005, 0.9995, rng.uniform()]))
        assert binomial_quantile(q, n, p) == int(stats.binom.ppf(q, n, p)), (q, n, p)



def test_percentile_intervals_are_the_order_statistics_of_scipys_binomial_quantiles():
    """Several percentiles from one sort (the binomial quantiles shared between columns
    of one sample count): each interval is the pair of order statistics x_(l), x_(u) with
    l, u from scipy.stats.binom.ppf, exactly."""
    from edla_jax.dispersion import percentile_intervals
    from edla_jax.dispersion.statistics import PERCENTILES

    for seed, n in ((3, 4001), (4, 4001), (5, 250)):  # a repeated n reads the cached quantiles
        x = np.random.default_rng(seed).normal(size=n)
        xs = np.sort(x)
        for p, (est, lo, hi) in zip(PERCENTILES, percentile_intervals(x, PERCENTILES, 0.95)):
            assert est == np.percentile(x, p)
            l = int(stats.binom.ppf(0.025, n, p / 100.0))
            u = int(stats.binom.ppf(0.975, n, p / 100.0)) + 1
            assert (lo == xs[l - 1]) if l >= 1 else math.isnan(lo), (n, p)
            assert (hi == xs[u - 1]) if u <= n else math.isnan(hi), (n, p)
            np.testing.assert_array_equal((est, lo, hi), percentile_interval(x, p, 0.95))  # NaN equals NaN here
    assert all(math.isnan(v) for row in percentile_intervals(np.array([]), (50.0, 99.0)) for v in row)
