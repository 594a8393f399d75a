"""Differentiable statistics of a sample of outcomes (common random numbers).

Every function takes the outcomes ``x`` (N,) of a *fixed* set of dispersed samples (the
same random numbers at every evaluation: common random numbers) and returns a scalar
that is a smooth, or at least continuous and almost-everywhere differentiable, function
of ``x``. Composed with the flight of each sample, the statistic is then a
differentiable function of the control nodes and of the vehicle parameters
(:class:`edla_jax.optimise.RobustOptimisation`), which is what a gradient-based robust optimiser needs. The
empirical percentile and the empirical exceedance fraction are piecewise constant in
the controls (an order statistic jumps from one sample to the next, a count jumps by
1/N): their gradient is zero or undefined, hence the smoothed forms here.

* :func:`mean`, :func:`std` (the ``1/(N-1)`` sample standard deviation);
* :func:`smooth_quantile`: the ``q`` quantile of the kernel-smoothed empirical
  distribution function ``F_tau(t) = mean(sigmoid((t - x_i)/tau))`` (logistic kernel of
  scale ``tau``), i.e. the root of ``F_tau(t) = q``; C-infinity in ``x``. Its derivative
  follows from the implicit function theorem, ``dt/dx_i = w_i / sum w``, ``w_i =
  sigmoid'((t - x_i)/tau)``: a kernel-weighted average of the samples' derivatives near
  the quantile (Azzalini 1981, *Biometrika* 68, for the estimator; its bias is
  O(tau^2), and a bandwidth ``tau ~ sigma N^(-1/3)`` minimises its mean squared error);
* :func:`cvar`: the conditional value at risk (expected shortfall) at level ``q``, the
  mean of the worst ``(1 - q) N`` samples with a fractional weight on the boundary one
  (Rockafellar & Uryasev 2000, *J. Risk* 2): continuous and piecewise linear in ``x``,
  an upper bound of the ``q`` quantile;
* :func:`smooth_exceedance`: ``P(x > limit)`` as ``mean(sigmoid((x - limit)/tau))``, the
  same kernel as the quantile (``P = 1 - F_tau(limit)``).

``tau`` (in the outcome's unit) is a fixed parameter, not a function of ``x``: a
bandwidth recomputed from the sample at every evaluation would make the statistic's
derivative include the bandwidth's, and moving the bandwidth moves the statistic's bias
during an optimisation. :func:`default_bandwidth` gives the usual choice from one sample
(the starting point's), to be frozen.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import Array

from ..names import STATISTICS  # the configs check it without JAX

__all__ = ["STATISTICS", "cvar", "default_bandwidth", "mean", "smooth_exceedance", "smooth_quantile", "statistic", "std"]


# Bisection iterations of the smoothed quantile: the bracket [min x - 40 tau, max x +
# 40 tau] shrinks by 2^-100, far below a float64 ulp of any outcome scale.
_BISECTIONS = 100


def mean(x: Array) -> Array:
    """Sample mean."""
    return jnp.mean(x)


def std(x: Array) -> Array:
    """Sample standard deviation with the ``N - 1`` (Bessel) denominator. Its gradient
    ``(x_i - mean)/((N-1) std)`` is finite unless every sample is equal."""
    n = x.shape[0]
    d = x - jnp.mean(x)
    return jnp.sqrt(jnp.sum(d * d) / max(n - 1, 1))


def _smoothed_cdf(t, x, tau):
    return jnp.mean(jax.nn.sigmoid((t - x) / tau))


@jax.custom_jvp
def _quantile_root(x: Array, q: Array, tau: Array) -> Array:
    # F_tau is strictly increasing in t: bisection on a bracket that holds the root for
    # any q in (0, 1) with sigmoid(+-40) = 1 - 4e-18 (q within 1e-17 of 0 or 1 would need
    # a wider one, and is refused by the callers' range checks).
    lo = jnp.min(x) - 40.0 * tau
    hi = jnp.max(x) + 40.0 * tau

    def body(_, bracket):
        a, b = bracket
        m = 0.5 * (a + b)
        below = _smoothed_cdf(m, x, tau) < q
        return jnp.where(below, m, a), jnp.where(below, b, m)

    a, b = jax.lax.fori_loop(0, _BISECTIONS, body, (lo, hi))
    return 0.5 * (a + b)


@_quantile_root.defjvp
def _quantile_root_jvp(primals, tangents):
    # Implicit function theorem on G(t, x, q, tau) = F_tau(t; x) - q = 0:
    # dt = -(dG/dx . dx + dG/dq dq + dG/dtau dtau) / (dG/dt).
    x, q, tau = primals
    dx, dq, dtau = tangents
    t = _quantile_root(x, q, tau)
    u = (t - x) / tau
    s = jax.nn.sigmoid(u)
    w = s * (1.0 - s)  # sigmoid'(u)
    n = x.shape[0]
    dG_dt = jnp.sum(w) / (n * tau)
    dG_dx = -w / (n * tau)
    dG_dtau = -jnp.sum(w * u) / (n * tau)
    dt = -(jnp.dot(dG_dx, dx) - dq + dG_dtau * dtau) / dG_dt
    return t, dt


def smooth_quantile(x: Array, q: float, tau: float | Array) -> Array:
    """The ``q`` quantile (0 < q < 1) of the logistic-kernel-smoothed empirical
    distribution of ``x`` with kernel scale ``tau`` (> 0, the outcome's unit): the root
    ``t`` of ``mean(sigmoid((t - x_i)/tau)) = q``. Exact derivatives with respect to
    ``x``, ``q`` and ``tau`` by implicit differentiation (forward and reverse mode).
    As ``tau -> 0`` it tends to the empirical quantile."""
    x = jnp.asarray(x, dtype=float)
    return _quantile_root(x, jnp.asarray(q, dtype=float), jnp.asarray(tau, dtype=float))


def cvar(x: Array, q: float) -> Array:
    """Conditional value at risk at level ``q`` (0 <= q < 1): the mean of the upper
    ``(1 - q)`` tail of the sample, ``(sum of the k largest + (m - k) x_(k+1)) / m`` with
    ``m = (1 - q) N`` and ``k = floor(m)`` (the discrete Rockafellar–Uryasev form).
    Continuous, piecewise linear in ``x``; its gradient weights the tail samples by
    ``1/m`` (and the boundary sample by ``(m - k)/m``)."""
    x = jnp.asarray(x, dtype=float)
    n = x.shape[0]
    m = (1.0 - float(q)) * n
    if not m > 0.0:
        raise ValueError(f"cvar needs q < 1 (got {q})")
    k = min(int(math.floor(m + 1e-12)), n)
    # Weights on the descending order statistics: 1 for the k largest, the fraction for
    # the next one.
    w = [1.0] * k + ([m - k] if k < n and m - k > 1e-12 else [])
    w = jnp.asarray(w + [0.0] * (n - len(w)), dtype=float)
    desc = -jnp.sort(-x)
    return jnp.dot(w, desc) / m


def smooth_exceedance(x: Array, limit: float | Array, tau: float | Array) -> Array:
    """``P(x > limit)`` smoothed with the logistic kernel of scale ``tau``:
    ``mean(sigmoid((x_i - limit)/tau))`` (one minus the smoothed distribution function of
    :func:`smooth_quantile` at ``limit``). Tends to the fraction of samples above the
    limit as ``tau -> 0``."""
    x = jnp.asarray(x, dtype=float)
    return jnp.mean(jax.nn.sigmoid((x - limit) / tau))


def default_bandwidth(x, factor: float = 1.0) -> float:
    """A logistic-kernel scale for :func:`smooth_quantile` / :func:`smooth_exceedance`
    from one sample (NumPy or JAX array): ``factor * s * N^(-1/3) * sqrt(3)/pi`` with
    ``s = min(std, IQR/1.349)`` (a robust spread: Silverman's choice), the ``N^(-1/3)``
    rate that minimises the smoothed distribution function's mean squared error
    (Azzalini 1981), and ``sqrt(3)/pi`` turning a standard deviation into the logistic
    kernel's scale. Meant to be computed once and frozen. Returns a Python float > 0."""
    import numpy as np

    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    if a.size < 2:
        return 1.0
    s = float(np.std(a, ddof=1))
    iqr = float(np.subtract(*np.percentile(a, [75.0, 25.0])))
    spread = min(s, iqr / 1.349) if iqr > 0 else s
    if not spread > 0:
        spread = max(abs(float(np.mean(a))) * 1e-3, 1e-12)
    return float(factor * spread * a.size ** (-1.0 / 3.0) * math.sqrt(3.0) / math.pi)


def statistic(kind: str, x: Array, *, percentile: float | None = None, threshold: float | None = None,
              tau: float | None = None) -> Array:
    """One statistic by name (:data:`STATISTICS`): ``mean``, ``std``, ``quantile``
    (``percentile`` in (0, 100), ``tau``), ``cvar`` (``percentile`` the level, in [0,
    100)), ``exceedance`` (``threshold``, ``tau``; a probability)."""
    if kind == "mean":
        return mean(x)
    if kind == "std":
        return std(x)
    if kind == "quantile":
        return smooth_quantile(x, percentile / 100.0, tau)
    if kind == "cvar":
        return cvar(x, percentile / 100.0)
    if kind == "exceedance":
        return smooth_exceedance(x, threshold, tau)
    raise ValueError(f"unknown statistic {kind!r} (expected one of {STATISTICS})")
