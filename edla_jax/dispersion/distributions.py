"""What a Monte Carlo disperses, as objects a user builds in code.

A :class:`Dispersion` maps input names to distributions, with optional correlated groups
(:class:`MultivariateNormal`) and an altitude-correlated density perturbation
(:class:`DensityPerturbation`). Input names say what is dispersed and in which unit, as the
config keys do: ``"initial.flight_path_deg"``, ``"vehicle.mass_kg"``,
``"vehicle.aero.drag_scale"`` (:data:`edla_jax.dispersion.DISPERSIBLE_KEYS`).

The distributions are the usual ones (the lecture notes do not treat dispersions):
``Normal`` (mean defaults to the nominal; ``std`` or ``relative_std``), ``TruncatedNormal``
(the same, cut to ``[low, high]``), ``Uniform`` (``low``/``high``, or
``half_width``/``relative_half_width`` about the nominal), ``LogNormal`` (``median``
defaults to the nominal; ``sigma`` the standard deviation of the log). Every constructor
checks its arguments and raises ``ValueError`` naming the one that is wrong.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..models import check_number

__all__ = [
    "DISTRIBUTIONS",
    "DensityPerturbation",
    "Dispersion",
    "DistributionKind",
    "LogNormal",
    "MultivariateNormal",
    "Normal",
    "TruncatedNormal",
    "Uniform",
]


class DistributionKind:
    """How :class:`~edla_jax.dispersion.DispersionModel` draws an input."""

    normal = 0  # loc + scale z
    truncated_normal = 1  # loc + scale z, z cut to [lo, hi] in standard units
    uniform = 2  # loc + scale u, u in [0, 1)
    lognormal = 3  # loc exp(scale z)
    multivariate = -1  # drawn by its group


def _one_of(names: str, *values) -> None:
    if sum(v is not None for v in values) != 1:
        raise ValueError(f"{names}: give exactly one")


def _check_normal_spread(spec) -> None:
    """The ``std`` / ``relative_std`` / ``mean`` fields of a normal or truncated normal."""
    _one_of("std, relative_std", spec.std, spec.relative_std)
    check_number("std", spec.std, non_negative=True)
    check_number("relative_std", spec.relative_std, non_negative=True)
    check_number("mean", spec.mean)


def _normal_mean_std(spec, nominal: float) -> tuple[float, float]:
    """The mean (default: the nominal value) and standard deviation of a normal spec."""
    mean = nominal if spec.mean is None else spec.mean
    return mean, spec.std if spec.std is not None else spec.relative_std * abs(mean)


@dataclass(frozen=True)
class Normal:
    """Normal about ``mean`` (default: the nominal value) with ``std`` or ``relative_std``
    (a fraction of ``|mean|``)."""

    std: float | None = None
    relative_std: float | None = None
    mean: float | None = None

    def __post_init__(self):
        _check_normal_spread(self)

    def parameters(self, nominal: float) -> tuple[int, float, float, float, float]:
        """(kind, loc, scale, lo, hi) of the draw, for a nominal value."""
        mean, std = _normal_mean_std(self, nominal)
        return DistributionKind.normal, mean, std, -math.inf, math.inf


@dataclass(frozen=True)
class TruncatedNormal:
    """A :class:`Normal` cut to ``[low, high]``."""

    low: float
    high: float
    std: float | None = None
    relative_std: float | None = None
    mean: float | None = None

    def __post_init__(self):
        check_number("low", self.low, optional=False)
        check_number("high", self.high, optional=False)
        if not self.low < self.high:
            raise ValueError(f"low, high: expected low < high (got low {self.low}, high {self.high})")
        _check_normal_spread(self)

    def parameters(self, nominal: float) -> tuple[int, float, float, float, float]:
        mean, std = _normal_mean_std(self, nominal)
        if std == 0.0:
            raise ValueError("std: a truncated normal needs std > 0")
        if not self.low < mean + 8 * std or not self.high > mean - 8 * std:
            raise ValueError("low, high: the truncation interval [low, high] lies more than 8 std from the mean")
        return DistributionKind.truncated_normal, mean, std, (self.low - mean) / std, (self.high - mean) / std


@dataclass(frozen=True)
class Uniform:
    """Uniform on ``[low, high)``, or on ``nominal -+ half_width`` (``relative_half_width``: a
    fraction of ``|nominal|``)."""

    low: float | None = None
    high: float | None = None
    half_width: float | None = None
    relative_half_width: float | None = None

    def __post_init__(self):
        for name in ("low", "high"):
            check_number(name, getattr(self, name))
        check_number("half_width", self.half_width, non_negative=True)
        check_number("relative_half_width", self.relative_half_width, non_negative=True)
        bounds = self.low is not None or self.high is not None
        widths = (self.half_width is not None) + (self.relative_half_width is not None)
        if bounds and (self.low is None or self.high is None or widths):
            raise ValueError("low, high: give low and high, or one of half_width / relative_half_width")
        if not bounds and widths != 1:
            raise ValueError("half_width, relative_half_width: give low and high, or exactly one of these")
        if bounds and not self.low < self.high:
            raise ValueError(f"low, high: expected low < high (got low {self.low}, high {self.high})")

    def parameters(self, nominal: float) -> tuple[int, float, float, float, float]:
        if self.low is not None:
            low, high = self.low, self.high
        else:
            half = self.half_width if self.half_width is not None else self.relative_half_width * abs(nominal)
            low, high = nominal - half, nominal + half
        return DistributionKind.uniform, low, high - low, -math.inf, math.inf


@dataclass(frozen=True)
class LogNormal:
    """Log-normal about ``median`` (default: the nominal value): ``log(x)`` is normal with
    standard deviation ``sigma``."""

    sigma: float
    median: float | None = None

    def __post_init__(self):
        check_number("sigma", self.sigma, non_negative=True, optional=False)
        check_number("median", self.median, positive=True)

    def parameters(self, nominal: float) -> tuple[int, float, float, float, float]:
        median = nominal if self.median is None else self.median
        if median <= 0:
            raise ValueError("median: a lognormal needs a positive median (the nominal value is not)")
        return DistributionKind.lognormal, median, self.sigma, -math.inf, math.inf


DISTRIBUTIONS = {"normal": Normal, "truncated_normal": TruncatedNormal, "uniform": Uniform, "lognormal": LogNormal}


@dataclass(frozen=True)
class MultivariateNormal:
    """A multivariate normal about the nominal values of ``keys``, with ``covariance``
    (n x n) or ``std`` (n) and ``correlation`` (n x n)."""

    keys: tuple[str, ...]
    covariance: tuple[tuple[float, ...], ...] | None = None
    std: tuple[float, ...] | None = None
    correlation: tuple[tuple[float, ...], ...] | None = None

    def __post_init__(self):
        object.__setattr__(self, "keys", tuple(self.keys))
        n = len(self.keys)
        if n < 2:
            raise ValueError("keys: a multivariate group needs at least two keys")
        if len(set(self.keys)) != n:
            raise ValueError("keys: must be different")
        if (self.covariance is None) == (self.std is None and self.correlation is None):
            raise ValueError("covariance, std, correlation: give covariance, or std and correlation")
        if self.covariance is None and (self.std is None or self.correlation is None):
            raise ValueError("std, correlation: give both (or covariance)")
        if self.std is not None:
            std = np.asarray(self.std, dtype=float)
            if std.shape != (n,) or not np.all(np.isfinite(std)) or np.any(std < 0):
                raise ValueError(f"std: expected {n} finite non-negative numbers, one per key")
        name = "covariance" if self.covariance is not None else "correlation"
        m = np.asarray(self.covariance if self.covariance is not None else self.correlation, dtype=float)
        if m.shape != (n, n) or not np.all(np.isfinite(m)):
            raise ValueError(f"{name}: expected a {n} x {n} matrix of finite numbers")
        if not np.allclose(m, m.T, rtol=0.0, atol=1e-12):
            raise ValueError(f"{name}: the matrix must be symmetric")
        if self.correlation is not None and not np.allclose(np.diag(m), 1.0):
            raise ValueError("correlation: a correlation matrix has ones on its diagonal")
        if np.linalg.eigvalsh(m).min() < -1e-12 * max(1.0, float(np.abs(m).max())):
            raise ValueError(f"{name}: the matrix must be positive semi-definite")

    def covariance_matrix(self) -> np.ndarray:
        """The (n, n) covariance."""
        if self.covariance is not None:
            return np.asarray(self.covariance, dtype=float)
        s = np.asarray(self.std, dtype=float)
        return np.asarray(self.correlation, dtype=float) * np.outer(s, s)


def _check_profile_grid(spec) -> None:
    """The correlation length and node grid of a profile perturbation."""
    check_number("correlation_length_m", spec.correlation_length_m, positive=True, optional=False)
    check_number("bottom_m", spec.bottom_m, optional=False)
    check_number("top_m", spec.top_m, positive=True)
    if spec.top_m is not None and spec.top_m <= spec.bottom_m:
        raise ValueError(f"top_m: expected a value above bottom_m = {spec.bottom_m}")


@dataclass(frozen=True)
class DensityPerturbation:
    """An altitude-correlated log-density perturbation (:class:`~edla_jax.models.PerturbedAtmosphere`):
    standard deviation ``sigma`` of ``log rho`` at every altitude, squared-exponential
    correlation of length ``correlation_length_m``, on a grid from ``bottom_m`` to ``top_m``
    (default: 10 km above the entry altitude)."""

    sigma: float
    correlation_length_m: float
    bottom_m: float = 0.0
    top_m: float | None = None

    def __post_init__(self):
        check_number("sigma", self.sigma, positive=True, optional=False)
        if self.sigma > 2.0:
            raise ValueError(f"sigma: expected at most 2 (a log-density standard deviation), got {self.sigma}")
        _check_profile_grid(self)


@dataclass(frozen=True)
class WindPerturbation:
    """An altitude-correlated wind perturbation (:class:`~edla_jax.models.PerturbedWind`):
    East and North components, independent, each of standard deviation ``sigma_mps`` at
    every altitude with the squared-exponential correlation of length
    ``correlation_length_m``, on a grid from ``bottom_m`` to ``top_m`` (default: 10 km
    above the entry altitude), added to the nominal wind (or to still air)."""

    sigma_mps: float
    correlation_length_m: float
    bottom_m: float = 0.0
    top_m: float | None = None

    def __post_init__(self):
        check_number("sigma_mps", self.sigma_mps, positive=True, optional=False)
        if self.sigma_mps > 200.0:
            raise ValueError(f"sigma_mps: expected at most 200 m/s (a wind's standard deviation), got {self.sigma_mps}")
        _check_profile_grid(self)


@dataclass(frozen=True)
class Dispersion:
    """What a Monte Carlo disperses.

    Attributes:
        vary: input name -> distribution (:class:`Normal`, :class:`TruncatedNormal`,
            :class:`Uniform`, :class:`LogNormal`).
        multivariate: correlated groups (each key in at most one group, and not in ``vary``).
        density: the altitude-correlated density perturbation, or None.
        wind: the altitude-correlated wind perturbation, or None.
        seed: sample ``i``'s random numbers are ``fold_in(key(seed), i)``.
    """

    vary: Mapping[str, Normal | TruncatedNormal | Uniform | LogNormal] = field(default_factory=dict)
    multivariate: Sequence[MultivariateNormal] = ()
    density: DensityPerturbation | None = None
    seed: int = 0
    wind: WindPerturbation | None = None

    def __post_init__(self):
        object.__setattr__(self, "vary", dict(self.vary))
        object.__setattr__(self, "multivariate", tuple(self.multivariate))
        for key, dist in self.vary.items():
            if not isinstance(dist, tuple(DISTRIBUTIONS.values())):
                raise TypeError(f"vary[{key!r}]: expected one of {[c.__name__ for c in DISTRIBUTIONS.values()]}")
        if not self.vary and not self.multivariate and self.density is None and self.wind is None:
            raise ValueError("vary, multivariate, density, wind: nothing is dispersed")
        grouped = [k for g in self.multivariate for k in g.keys]
        if len(set(grouped)) != len(grouped):
            raise ValueError("multivariate: each key in at most one multivariate group")
        both = sorted(set(grouped) & set(self.vary))
        if both:
            raise ValueError(f"vary[{both[0]!r}]: a key either in vary or in a multivariate group, not both")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: expected an integer >= 0, got {self.seed!r}")

    @property
    def keys(self) -> tuple[str, ...]:
        """Every dispersed input, sorted (the order of the sample's values)."""
        return tuple(sorted({*self.vary, *(k for g in self.multivariate for k in g.keys)}))
