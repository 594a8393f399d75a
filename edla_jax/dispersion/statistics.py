"""Statistics of a dispersion: moments, percentiles, exceedance, footprint, stopping rule.

Host-side NumPy/SciPy on the per-sample outcomes of the successful samples only (the
failures are counted, never averaged in).

* Percentiles are the sample quantiles (``numpy.percentile``, linear interpolation).
  Their confidence interval is distribution-free: the order statistics
  ``x_(l), x_(u)`` with ``l, u`` the ``(1 -+ c)/2`` quantiles of Binomial(n, p)
  (e.g. Hahn & Meeker, *Statistical Intervals*, 1991, §5.2).
* Exceedance probabilities ``P(x > limit)`` use the exact Clopper–Pearson interval
  (Clopper & Pearson, Biometrika 26, 1934), which stays honest at 0 or n exceedances.
* The landing footprint is the ``k sigma`` ellipse of the sample covariance of
  (downrange, crossrange): semi-axes ``k sqrt(lambda_i)`` of its eigenvalues, the major
  axis' orientation measured from the downrange axis towards crossrange; for a bivariate
  normal it holds ``1 - exp(-k^2/2)`` of the samples (98.89 % for k = 3).
* Downrange and crossrange are measured on the sphere from the nominal entry point
  along, and normal to, the great circle of the nominal entry heading.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = [
    "PERCENTILES",
    "describe",
    "downrange_crossrange_m",
    "ellipse_outline_m",
    "exceedance",
    "footprint_ellipse",
    "lonlat_of_downrange_crossrange",
    "percentile_interval",
    "percentile_intervals",
    "percentile_stop_rule",
]

PERCENTILES = (0.13, 1.0, 50.0, 99.0, 99.87)


def describe(x: np.ndarray, percentiles=PERCENTILES) -> dict:
    """Mean, standard deviation (n - 1), min, max and percentiles of ``x`` (1-D)."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n == 0:
        return {"count": 0, "mean": None, "std": None, "min": None, "max": None, "percentiles": {}}
    q = np.percentile(x, percentiles)
    return {
        "count": int(n),
        "mean": float(np.mean(x)),
        "std": float(np.std(x, ddof=1)) if n > 1 else 0.0,
        "min": float(np.min(x)),
        "max": float(np.max(x)),
        "percentiles": {f"{p:g}": float(v) for p, v in zip(percentiles, q)},
    }


# A dispersion's columns share their sample count, so every column's intervals need the
# same few quantiles: each bisection is done once.
@functools.lru_cache(maxsize=256)
def binomial_quantile(q: float, n: int, p: float) -> int:
    """The smallest k in 0..n with P(K <= k) >= q for K ~ Binomial(n, p) (``scipy.stats.binom.ppf``).

    By bisection on ``scipy.special.bdtr`` (the binomial cdf): scipy.special imports much
    faster than scipy.stats, which a dispersion's command would otherwise pay for two
    functions.
    """
    from scipy.special import bdtr

    if q <= 0.0:
        return -1 if q < 0.0 else 0
    lo, hi = -1, n  # cdf(lo) < q <= cdf(hi) (cdf(-1) = 0, cdf(n) = 1)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if bdtr(mid, n, p) >= q:
            hi = mid
        else:
            lo = mid
    return hi


def percentile_interval(x: np.ndarray, percentile: float, confidence: float = 0.95) -> tuple[float, float, float]:
    """(estimate, lower, upper) of the ``percentile`` (0-100) of ``x``: the sample
    quantile and a distribution-free ``confidence`` interval from order statistics.
    The bounds are NaN where n is too small for an interval at that confidence."""
    return percentile_intervals(x, (percentile,), confidence)[0]


def percentile_intervals(x: np.ndarray, percentiles, confidence: float = 0.95) -> list[tuple[float, float, float]]:
    """:func:`percentile_interval` of each of ``percentiles``, with ``x`` sorted once."""
    x = np.sort(np.asarray(x, dtype=float))
    n = x.size
    if n == 0:
        return [(math.nan, math.nan, math.nan) for _ in percentiles]
    alpha = 1.0 - confidence
    out = []
    for percentile in percentiles:
        p = percentile / 100.0
        est = float(np.percentile(x, percentile))
        # P(x_(l) <= q_p <= x_(u)) >= confidence with l = B^-1(alpha/2), u = B^-1(1 - alpha/2) + 1
        # (1-based order statistics; B the Binomial(n, p) cdf).
        lo = binomial_quantile(alpha / 2.0, n, p)
        hi = binomial_quantile(1.0 - alpha / 2.0, n, p) + 1
        lower = float(x[lo - 1]) if lo >= 1 else math.nan
        upper = float(x[hi - 1]) if hi <= n else math.nan
        out.append((est, lower, upper))
    return out


def exceedance(x: np.ndarray, limit: float, confidence: float = 0.95) -> dict:
    """``P(x > limit)`` with its Clopper–Pearson ``confidence`` interval."""
    x = np.asarray(x, dtype=float)
    n = int(x.size)
    k = int(np.sum(x > limit))
    alpha = 1.0 - confidence
    if n == 0:
        return {"limit": float(limit), "count": 0, "samples": 0, "probability": None, "lower": None, "upper": None}
    from scipy.special import betaincinv  # the Beta quantile

    lower = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, alpha / 2.0))
    upper = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1.0 - alpha / 2.0))
    return {
        "limit": float(limit),
        "count": k,
        "samples": n,
        "probability": k / n,
        "lower": lower,
        "upper": upper,
        "confidence": confidence,
    }


def footprint_ellipse(downrange_m: np.ndarray, crossrange_m: np.ndarray, n_sigma: float = 3.0) -> dict:
    """The ``n_sigma`` ellipse of the (downrange, crossrange) sample covariance."""
    d = np.asarray(downrange_m, dtype=float)
    c = np.asarray(crossrange_m, dtype=float)
    if d.size < 3:
        return {"n_sigma": n_sigma, "centre_downrange_m": None, "centre_crossrange_m": None,
                "semi_major_m": None, "semi_minor_m": None, "orientation_deg": None, "inside_fraction": None}
    cov = np.cov(np.stack([d, c]))
    w, v = np.linalg.eigh(cov)
    major = v[:, 1]
    angle = math.degrees(math.atan2(major[1], major[0]))
    angle = (angle + 90.0) % 180.0 - 90.0  # an axis, not a direction: in [-90, 90)
    centre = np.array([d.mean(), c.mean()])
    # Fraction of the samples inside (Mahalanobis distance <= n_sigma): ~1 - exp(-k^2/2) if normal.
    rel = np.stack([d, c]) - centre[:, None]
    inv = np.linalg.pinv(cov)
    m2 = np.einsum("in,ij,jn->n", rel, inv, rel)
    return {
        "n_sigma": n_sigma,
        "centre_downrange_m": float(centre[0]),
        "centre_crossrange_m": float(centre[1]),
        "semi_major_m": float(n_sigma * math.sqrt(max(w[1], 0.0))),
        "semi_minor_m": float(n_sigma * math.sqrt(max(w[0], 0.0))),
        "orientation_deg": float(angle),
        "covariance_m2": cov.tolist(),
        "inside_fraction": float(np.mean(m2 <= n_sigma**2)),
        "inside_fraction_if_normal": float(1.0 - math.exp(-0.5 * n_sigma**2)),
    }


def _entry_axes(lon0_rad, lat0_rad, heading0_rad) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit vectors of the entry point ``r0``, of the entry heading there ``t0`` and of its
    right ``right`` (heading North: right = East), planet-fixed."""
    r0 = np.array([math.cos(lat0_rad) * math.cos(lon0_rad), math.cos(lat0_rad) * math.sin(lon0_rad), math.sin(lat0_rad)])
    east = np.array([-math.sin(lon0_rad), math.cos(lon0_rad), 0.0])
    north = np.cross(r0, east)
    t0 = math.cos(heading0_rad) * north + math.sin(heading0_rad) * east
    return r0, t0, np.cross(t0, r0)


def downrange_crossrange_m(lon0_rad, lat0_rad, heading0_rad, lon_rad, lat_rad, radius_m) -> tuple[np.ndarray, np.ndarray]:
    """Downrange (along the great circle through the entry point with the entry heading,
    measured from the entry point) and crossrange (positive to the right of that heading)
    of landing points, m on a sphere of ``radius_m``."""
    r0, t0, right = _entry_axes(float(lon0_rad), float(lat0_rad), float(heading0_rad))
    lon, lat = np.asarray(lon_rad, dtype=float), np.asarray(lat_rad, dtype=float)
    p = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1)
    down = np.arctan2(p @ t0, p @ r0)
    cross = np.arcsin(np.clip(p @ right, -1.0, 1.0))
    return radius_m * down, radius_m * cross


def lonlat_of_downrange_crossrange(lon0_rad, lat0_rad, heading0_rad, downrange_m, crossrange_m,
                                   radius_m) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`downrange_crossrange_m`: the longitude and latitude (rad) of
    the point ``downrange_m`` along the entry great circle and ``crossrange_m`` to its
    right, ``p = cos(c) (cos(d) r0 + sin(d) t0) + sin(c) right`` with ``d, c`` the two
    distances over ``radius_m``."""
    r0, t0, right = _entry_axes(float(lon0_rad), float(lat0_rad), float(heading0_rad))
    d = np.asarray(downrange_m, dtype=float)[..., None] / radius_m
    c = np.asarray(crossrange_m, dtype=float)[..., None] / radius_m
    p = np.cos(c) * (np.cos(d) * r0 + np.sin(d) * t0) + np.sin(c) * right
    return np.arctan2(p[..., 1], p[..., 0]), np.arcsin(np.clip(p[..., 2], -1.0, 1.0))


def ellipse_outline_m(footprint: dict, points: int = 73) -> tuple[np.ndarray, np.ndarray] | None:
    """``points`` (downrange, crossrange) points, m, around the ellipse of a
    :func:`footprint_ellipse` result, the last equal to the first; None for a footprint
    of too few samples."""
    if footprint.get("semi_major_m") is None:
        return None
    a, b = footprint["semi_major_m"], footprint["semi_minor_m"]
    theta = math.radians(footprint["orientation_deg"])  # the major axis, from downrange towards crossrange
    t = np.linspace(0.0, 2.0 * math.pi, points)
    t[-1] = 0.0
    d = footprint["centre_downrange_m"] + a * np.cos(t) * math.cos(theta) - b * np.sin(t) * math.sin(theta)
    c = footprint["centre_crossrange_m"] + a * np.cos(t) * math.sin(theta) + b * np.sin(t) * math.cos(theta)
    return d, c


def percentile_stop_rule(outcome: str, percentile: float, confidence: float, tolerance: float | None,
                         relative_tolerance: float | None, min_samples: int, columns_fn):
    """A stopping rule for :func:`edla_jax.dispersion.run_samples`: stop when the
    ``confidence`` interval of ``percentile`` of ``outcome`` (over the successful
    samples) is narrower than ``tolerance`` (absolute, the outcome's unit) or
    ``relative_tolerance`` times the estimate, and at least ``min_samples`` ran.

    ``columns_fn(outcomes) -> (columns, success mask)`` names the outcome columns."""
    def rule(inputs: dict, outcomes: dict):
        columns, ok = columns_fn(outcomes)
        values = columns[outcome][ok]
        est, lo, hi = percentile_interval(values, percentile, confidence)
        width = hi - lo
        allowed = tolerance if tolerance is not None else relative_tolerance * abs(est)
        n = int(next(iter(outcomes.values())).shape[0])
        halt = bool(n >= min_samples and math.isfinite(width) and width <= allowed)
        return halt, {"estimate": est, "lower": lo, "upper": hi, "width": width, "allowed": allowed}

    return rule
