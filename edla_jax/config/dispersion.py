"""The ``[dispersion]`` table of a config and the Monte Carlo it describes.

:func:`parse_dispersion` validates the table (pydantic, one-line
:class:`~edla_jax.config.ConfigError` naming ``dispersion.<key>``) and builds the
:class:`~edla_jax.dispersion.DispersionModel` from it and the nominal config: the
distributions of :mod:`edla_jax.dispersion.distributions` about the nominal values as the
file gives them (in the config's ``initial.frame``, at its altitude or radius).
"""

from __future__ import annotations

import os
import re
from typing import TYPE_CHECKING, Literal

import numpy as np

from pydantic import Field, model_validator

from ..names import DISPERSIBLE_KEYS, DISPERSION_NODE_KEY, OUTCOME_LIMITS, OUTCOME_NAMES, STATUS_NAMES
from .entry import Config, build_problem, build_termination, require_simple_environment
from .errors import ConfigError
from .schema import MAX_BATCH_SIZE, MAX_RK4_STEPS, MAX_SAMPLES, MAX_SEED, Table, validate_model

if TYPE_CHECKING:
    from ..dispersion import Dispersion, DispersionModel, PercentileStop
    from ..simulation import EntryProblem

__all__ = [
    "DIFFRAX_BYTES_PER_SAVED_POINT",
    "SAMPLE_ROW_BASE_BYTES",
    "DensityConfig",
    "DispersionSpec",
    "MultivariateConfig",
    "StopConfig",
    "VaryConfig",
    "check_dispersion_memory",
    "config_nominal_inputs",
    "dispersion_memory_bytes",
    "dispersion_of",
    "limits_of",
    "model_of",
    "parse_dispersion",
    "read_dispersion_spec",
    "stop_rule_of",
    "success_codes_of",
]


class VaryConfig(Table):
    distribution: Literal["normal", "truncated_normal", "uniform", "lognormal"]
    mean: float | None = None
    std: float | None = Field(None, ge=0)
    relative_std: float | None = Field(None, ge=0)
    low: float | None = None
    high: float | None = None
    half_width: float | None = Field(None, ge=0)
    relative_half_width: float | None = Field(None, ge=0)
    median: float | None = Field(None, gt=0)
    sigma: float | None = Field(None, ge=0)

    @model_validator(mode="after")
    def _parameters(self):
        allowed = {
            "normal": {"mean", "std", "relative_std"},
            "truncated_normal": {"mean", "std", "relative_std", "low", "high"},
            "uniform": {"low", "high", "half_width", "relative_half_width"},
            "lognormal": {"median", "sigma"},
        }[self.distribution]
        given = {k for k in type(self).model_fields if k != "distribution" and getattr(self, k) is not None}
        for key in sorted(given - allowed):
            raise ValueError(f"'{key}' is not a parameter of distribution '{self.distribution}' (expected {sorted(allowed)})")
        if self.distribution in ("normal", "truncated_normal") and (self.std is None) == (self.relative_std is None):
            raise ValueError(f"distribution '{self.distribution}' needs exactly one of std or relative_std")
        if self.distribution == "truncated_normal" and (self.low is None or self.high is None):
            raise ValueError("distribution 'truncated_normal' needs low and high")
        if self.distribution == "uniform":
            bounds = self.low is not None or self.high is not None
            widths = (self.half_width is not None) + (self.relative_half_width is not None)
            if bounds and (self.low is None or self.high is None or widths):
                raise ValueError("distribution 'uniform' needs low and high, or one of half_width / relative_half_width")
            if not bounds and widths != 1:
                raise ValueError("distribution 'uniform' needs low and high, or one of half_width / relative_half_width")
        if self.low is not None and self.high is not None and not self.low < self.high:
            raise ValueError(f"expected low < high (got low {self.low}, high {self.high})")
        if self.distribution == "lognormal" and self.sigma is None:
            raise ValueError("distribution 'lognormal' needs sigma (the standard deviation of the log)")
        return self


class MultivariateConfig(Table):
    keys: list[str] = Field(min_length=2)
    std: list[float] | None = None
    correlation: list[list[float]] | None = None
    covariance: list[list[float]] | None = None

    @model_validator(mode="after")
    def _matrix(self):
        n = len(self.keys)
        if len(set(self.keys)) != n:
            raise ValueError("keys must be different")
        if (self.covariance is None) == (self.std is None and self.correlation is None):
            raise ValueError("give covariance, or std and correlation")
        if self.covariance is None and (self.std is None or self.correlation is None):
            raise ValueError("give both std and correlation (or covariance)")
        if self.std is not None and (len(self.std) != n or any(s < 0 for s in self.std)):
            raise ValueError(f"std must be {n} non-negative numbers, one per key")
        matrix = self.covariance if self.covariance is not None else self.correlation
        if len(matrix) != n or any(len(row) != n for row in matrix):
            raise ValueError(f"expected a {n} x {n} matrix")
        m = np.asarray(matrix, dtype=float)
        if not np.allclose(m, m.T, rtol=0.0, atol=1e-12):
            raise ValueError("the matrix must be symmetric")
        if self.correlation is not None and not np.allclose(np.diag(m), 1.0):
            raise ValueError("a correlation matrix has ones on its diagonal")
        if np.linalg.eigvalsh(m).min() < -1e-12 * max(1.0, float(np.abs(m).max())):
            raise ValueError("the matrix must be positive semi-definite")
        return self


class DensityConfig(Table):
    sigma: float = Field(gt=0, le=2.0)
    correlation_length_m: float = Field(gt=0)
    bottom_m: float = 0.0
    top_m: float | None = Field(None, gt=0)


class WindPerturbationConfig(Table):
    sigma_mps: float = Field(gt=0, le=200.0)
    correlation_length_m: float = Field(gt=0)
    bottom_m: float = 0.0
    top_m: float | None = Field(None, gt=0)


class StopConfig(Table):
    outcome: str = "peak_heat_rate_W_m2"
    percentile: float = Field(99.87, gt=0, lt=100)
    tolerance: float | None = Field(None, gt=0)
    relative_tolerance: float | None = Field(None, gt=0)
    confidence: float = Field(0.95, gt=0, lt=1)
    min_samples: int = Field(1000, gt=0, le=MAX_SAMPLES)

    @model_validator(mode="after")
    def _tol(self):
        if (self.tolerance is None) == (self.relative_tolerance is None):
            raise ValueError("give exactly one of tolerance (in the outcome's unit) or relative_tolerance")
        return self


class DispersionSpec(Table):
    samples: int = Field(gt=0, le=MAX_SAMPLES)
    batch_size: int = Field(10_000, gt=0, le=MAX_BATCH_SIZE)
    seed: int = Field(0, ge=0, le=MAX_SEED)
    integrator: Literal["auto", "diffrax", "rk4"] = "auto"
    rk4_dt_s: float = Field(1.0, gt=0)
    auto_landing_tolerance_m: float = Field(100.0, gt=0)
    auto_peak_tolerance: float = Field(0.005, gt=0)
    envelope_levels: int = Field(40, ge=2, le=400)
    success: list[Literal[STATUS_NAMES]] | None = Field(None, min_length=1)
    confidence: float = Field(0.95, gt=0, lt=1)
    vary: dict[str, VaryConfig] = Field(default_factory=dict)
    multivariate: list[MultivariateConfig] = Field(default_factory=list)
    density: DensityConfig | None = None
    wind: WindPerturbationConfig | None = None
    stop: StopConfig | None = None
    limits: dict[str, float] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _anything(self):
        if not self.vary and not self.multivariate and self.density is None and self.wind is None:
            raise ValueError("nothing is dispersed: give [dispersion.vary], [[dispersion.multivariate]], "
                             "[dispersion.density] or [dispersion.wind]")
        for key in self.limits:
            if key not in OUTCOME_LIMITS:
                raise ValueError(f"unknown limit '{key}' (expected one of {sorted(OUTCOME_LIMITS)})")
        return self


def _distribution(entry: VaryConfig):
    from ..dispersion import LogNormal, Normal, TruncatedNormal, Uniform

    d = entry.distribution
    if d == "normal":
        return Normal(std=entry.std, relative_std=entry.relative_std, mean=entry.mean)
    if d == "truncated_normal":
        return TruncatedNormal(low=entry.low, high=entry.high, std=entry.std, relative_std=entry.relative_std,
                               mean=entry.mean)
    if d == "uniform":
        return Uniform(low=entry.low, high=entry.high, half_width=entry.half_width,
                       relative_half_width=entry.relative_half_width)
    return LogNormal(sigma=entry.sigma, median=entry.median)


def dispersion_of(spec: DispersionSpec) -> Dispersion:
    """The :class:`~edla_jax.dispersion.Dispersion` of a validated ``[dispersion]`` table."""
    from ..dispersion import DensityPerturbation, Dispersion, MultivariateNormal, WindPerturbation

    density = None
    if spec.density is not None:
        d = spec.density
        density = DensityPerturbation(sigma=d.sigma, correlation_length_m=d.correlation_length_m, bottom_m=d.bottom_m,
                                      top_m=d.top_m)
    groups = []
    for g in spec.multivariate:
        groups.append(MultivariateNormal(
            keys=tuple(g.keys), covariance=None if g.covariance is None else tuple(map(tuple, g.covariance)),
            std=None if g.std is None else tuple(g.std),
            correlation=None if g.correlation is None else tuple(map(tuple, g.correlation)),
        ))
    wind = None
    if spec.wind is not None:
        w = spec.wind
        wind = WindPerturbation(sigma_mps=w.sigma_mps, correlation_length_m=w.correlation_length_m,
                                bottom_m=w.bottom_m, top_m=w.top_m)
    return Dispersion(vary={k: _distribution(v) for k, v in spec.vary.items()}, multivariate=tuple(groups),
                      density=density, seed=spec.seed, wind=wind)


def config_nominal_inputs(cfg: Config) -> dict[str, float]:
    """The nominal values the file gives for the inputs whose value it states in another
    form than the problem holds (the entry state in its frame, the control nodes in
    degrees, the density scale), so that a sample of zero spread is the config's own."""
    i = cfg.initial
    values = {f"initial.{k}": float(getattr(i, k)) for k in
              ("longitude_deg", "latitude_deg", "speed_mps", "flight_path_deg", "heading_deg")}
    if i.radius_m is not None:
        values["initial.radius_m"] = float(i.radius_m)
    else:
        values["initial.altitude_m"] = float(i.altitude_m)
    for name in ("bank_deg", "alpha_deg"):
        for k, v in enumerate(getattr(cfg.controls, name).values):
            values[f"controls.{name}.values[{k}]"] = float(v)
    values["atmosphere.density_scale"] = float(cfg.atmosphere.density_scale)
    return values


def model_of(cfg: Config, dispersion: Dispersion, problem: EntryProblem | None = None) -> DispersionModel:
    """The :class:`~edla_jax.dispersion.DispersionModel` of ``dispersion`` about the config's
    problem; raises :class:`ConfigError` naming ``dispersion.<key>``."""
    from ..dispersion import DispersionKeyError, build_dispersion_model

    problem = build_problem(cfg) if problem is None else problem
    try:
        return build_dispersion_model(
            problem, dispersion, entry_frame=cfg.initial.frame,
            entry_position="radius" if cfg.initial.radius_m is not None else "altitude",
            nominal=config_nominal_inputs(cfg),
            initial_mass_follows_vehicle=cfg.initial.mass_kg is None,
        )
    except DispersionKeyError as err:
        where = (f"dispersion.{err.key}" if err.key.startswith(("density.", "wind."))
                 else f"dispersion.vary.{err.key}")
        raise ConfigError(cfg.source, where, err.expected) from None


def read_dispersion_spec(cfg: Config) -> DispersionSpec:
    """Validate ``cfg.dispersion`` as far as it can be without building its model (no JAX);
    raises :class:`ConfigError` (naming ``dispersion.<key>``) on bad input."""
    source = cfg.source
    if cfg.dispersion is None:
        raise ConfigError(source, "dispersion", "a [dispersion] table (samples, [dispersion.vary], ...)")
    # A guided dispersion flies its own fixed-step loop, in still air.
    require_simple_environment(cfg, "dispersion" if cfg.guidance is None else "a guided dispersion",
                               winds=cfg.guidance is None)
    spec = validate_model(DispersionSpec, cfg.dispersion, source, prefix="dispersion")
    if spec.wind is not None and cfg.guidance is not None:
        raise ConfigError(source, "dispersion.wind", "no wind perturbation with [guidance]: a guided dispersion "
                          "flies still air")
    # A step written without an integrator key would otherwise be silently replaced by
    # the automatic choice.
    if spec.integrator == "auto" and "rk4_dt_s" in cfg.dispersion and cfg.guidance is None:
        raise ConfigError(source, "dispersion.rk4_dt_s",
                          "rk4_dt_s with integrator = \"rk4\" (integrator = \"auto\", the default, chooses its "
                          "own step; see auto_landing_tolerance_m and auto_peak_tolerance)")
    rk4_steps = cfg.termination.max_time_s / spec.rk4_dt_s
    if rk4_steps > MAX_RK4_STEPS:
        raise ConfigError(source, "dispersion.rk4_dt_s",
                          f"expected at most {MAX_RK4_STEPS} RK4 steps over termination.max_time_s = "
                          f"{cfg.termination.max_time_s:g} s (rk4_dt_s >= {cfg.termination.max_time_s / MAX_RK4_STEPS:g}), "
                          f"got {rk4_steps:.0f}")
    grouped = [k for g in spec.multivariate for k in g.keys]
    if len(set(grouped)) != len(grouped):
        raise ConfigError(source, "dispersion.multivariate", "each key in at most one multivariate group")
    both = sorted(set(grouped) & set(spec.vary))
    if both:
        raise ConfigError(source, f"dispersion.vary.{both[0]}", "a key either in [dispersion.vary] or in a multivariate group, not both")
    for key in (*spec.vary, *grouped):  # as the model checks them, before it is built
        node = re.match(DISPERSION_NODE_KEY, key)
        if node is not None:
            count = len(getattr(cfg.controls, node.group(1)).values)
            if int(node.group(2)) >= count:
                raise ConfigError(source, f"dispersion.vary.{key}",
                                  f"a node index below {count} (controls.{node.group(1)}.values has {count})")
        elif key not in DISPERSIBLE_KEYS:
            raise ConfigError(source, f"dispersion.vary.{key}", "a dispersible input: one of "
                              + ", ".join(DISPERSIBLE_KEYS) + ", controls.bank_deg.values[i], controls.alpha_deg.values[i]")
    return spec


def parse_dispersion(cfg: Config) -> tuple[DispersionSpec, DispersionModel]:
    """Validate ``cfg.dispersion`` and build its :class:`~edla_jax.dispersion.DispersionModel`;
    raises :class:`ConfigError` (naming ``dispersion.<key>``) on bad input."""
    source = cfg.source
    spec = read_dispersion_spec(cfg)
    try:
        dispersion = dispersion_of(spec)
    except ValueError as err:
        raise ConfigError(source, "dispersion", str(err)) from None
    model = model_of(cfg, dispersion)
    check_dispersion_memory(cfg, spec, model)
    return spec, model


#: Bytes per saved grid point of one adaptive (``integrator = "diffrax"``) flight in a
#: batch: the time, the 8 states and the flight-condition fields, 24 float64 values
#: (an upper estimate; XLA's temporaries of the solve come on top).
DIFFRAX_BYTES_PER_SAVED_POINT = 24 * 8
#: Bytes per sample row kept on the host for the whole run, beyond its inputs, density
#: nodes, wind nodes and envelope levels: the outcomes and bookkeeping, 32 float64 values.
SAMPLE_ROW_BASE_BYTES = 32 * 8


def _machine_memory_bytes() -> int | None:
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return None


def _saved_points(cfg: Config, spec: DispersionSpec) -> int | None:
    """Saved points per flight of an adaptive (diffrax) batch, or None for a batch that
    keeps only its states (fixed-step or guided)."""
    # "auto" counts as the fixed-step path it normally chooses; a run that falls back
    # to the adaptive solver checks its memory again then.
    if spec.integrator == "diffrax" and cfg.guidance is None:
        return int(cfg.termination.max_time_s / cfg.simulation.save_dt_s) + 1
    return None


def dispersion_memory_bytes(cfg: Config, spec: DispersionSpec, model: DispersionModel) -> tuple[int, int]:
    """The memory a dispersion needs, bytes: ``(one batch of flights, the run's sample
    rows on the host)``. A batch of the adaptive integrator carries every sample's saved
    grid (``termination.max_time_s / simulation.save_dt_s`` points,
    :data:`DIFFRAX_BYTES_PER_SAVED_POINT` each); the fixed-step and guided batches keep
    only their states (counted as one row each). Every sample's row (inputs, perturbation
    nodes, envelope levels, outcomes) stays on the host until the summary is written."""
    wind_nodes = 0 if model.wind is None else 2 * model.wind.num_nodes
    row = 8 * (len(model.keys) + model.num_density_nodes + wind_nodes + spec.envelope_levels) + SAMPLE_ROW_BASE_BYTES
    points = _saved_points(cfg, spec)
    batch = spec.batch_size * (row if points is None else points * DIFFRAX_BYTES_PER_SAVED_POINT)
    return batch, spec.samples * row


def check_dispersion_memory(cfg: Config, spec: DispersionSpec, model: DispersionModel,
                            limit_bytes: int | None = None) -> None:
    """Refuse a dispersion whose batch, or whose sample rows, would need more than
    ``limit_bytes`` (default: half this machine's memory, room for XLA's temporaries and
    the rest), with the estimate in the message (:class:`ConfigError` naming
    ``dispersion.batch_size`` or ``dispersion.samples``)."""
    machine = _machine_memory_bytes()
    limit = limit_bytes if limit_bytes is not None else (None if machine is None else machine // 2)
    if limit is None:
        return
    batch, rows = dispersion_memory_bytes(cfg, spec, model)
    where = (f"half this machine's {machine / 2**30:.1f} GiB" if limit_bytes is None
             else f"the limit of {limit / 2**30:.3g} GiB")
    if batch > limit:
        points = _saved_points(cfg, spec)
        how = (f"{spec.batch_size} flights" if points is None else
               f"{spec.batch_size} flights x {points} saved points (termination.max_time_s / simulation.save_dt_s)")
        raise ConfigError(cfg.source, "dispersion.batch_size",
                          f"a batch whose flights fit in memory: {how} need about {batch / 2**30:.3g} GiB, above {where} "
                          f"(use a smaller batch_size, a coarser simulation.save_dt_s or integrator = \"rk4\")")
    if rows > limit:
        raise ConfigError(cfg.source, "dispersion.samples",
                          f"a sample count whose rows fit in memory: {spec.samples} samples need about "
                          f"{rows / 2**30:.3g} GiB, above {where} (run fewer samples, or several runs with other seeds)")


def success_codes_of(cfg: Config, spec: DispersionSpec) -> tuple[int, ...]:
    """The status codes that count as a successful sample (``dispersion.success``, or the
    default of :func:`~edla_jax.dispersion.success_statuses`)."""
    from ..dispersion import success_statuses

    return success_statuses(build_termination(cfg), None if spec.success is None else tuple(spec.success))


def limits_of(cfg: Config, spec: DispersionSpec) -> dict[str, float]:
    """The outcome limits: ``[constraints]`` limit keys, overridden by ``[dispersion.limits]``."""
    table = dict(cfg.constraints or {})
    out = {k: float(table[k]) for k in OUTCOME_LIMITS if isinstance(table.get(k), (int, float)) and not isinstance(table.get(k), bool)}
    out.update({k: float(v) for k, v in spec.limits.items()})
    return out


def stop_rule_of(cfg: Config, spec: DispersionSpec) -> PercentileStop | None:
    """The adaptive stopping rule of ``[dispersion.stop]`` (None without one)."""
    from ..dispersion import PercentileStop

    s = spec.stop
    if s is None:
        return None
    if s.outcome not in OUTCOME_NAMES:
        raise ConfigError(cfg.source, "dispersion.stop.outcome", f"one of {list(OUTCOME_NAMES)}, got {s.outcome!r}")
    return PercentileStop(outcome=s.outcome, percentile=s.percentile, tolerance=s.tolerance,
                          relative_tolerance=s.relative_tolerance, confidence=s.confidence, min_samples=s.min_samples)
