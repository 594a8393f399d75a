"""The ``[robust]`` table of a config and the robust problem it describes.

:func:`read_robust_spec` validates ``[robust]`` (one-line :class:`ConfigError` naming
``robust.<key>``) and, with its ``[dispersion]``, what a robust optimisation needs;
:func:`build_robust_problem` builds the :class:`~edla_jax.optimise.RobustOptimisation` of a
config (the dispersion's model with ``robust.seed``, the statistics as library objects).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

from pydantic import Field, model_validator

from ..names import DEFAULT_STATE_FORM, STATISTICS
from ..names import ROBUST_OUTCOMES as OUTCOMES
from .dispersion import parse_dispersion, read_dispersion_spec, success_codes_of
from .entry import Config, build_problem
from .errors import ConfigError
from .optimise import ObjectiveConfig, OptimiserConfig
from .schema import MAX_ITERATIONS, MAX_RK4_STEPS, MAX_SAMPLES, MAX_SEED, BadValue, Table, validate_model

if TYPE_CHECKING:
    from ..dispersion import DispersionModel
    from ..optimise import RobustConstraint, RobustObjective, RobustOptimisation, SolverOptions
    from ..simulation import ControlSchedules

__all__ = [
    "RobustConstraintConfig",
    "RobustObjectiveConfig",
    "RobustSpec",
    "StatisticConfig",
    "build_robust_problem",
    "model_with_seed",
    "read_robust_spec",
    "robust_dt_s",
    "robust_options",
    "robust_statistics",
    "target_deg",
]


class StatisticConfig(Table):
    outcome: Literal[OUTCOMES]  # type: ignore[valid-type]
    statistic: Literal[STATISTICS]  # type: ignore[valid-type]
    percentile: float | None = Field(None, gt=0, lt=100)
    threshold: float | None = None
    bandwidth: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _parameters(self):
        if self.statistic in ("quantile", "cvar") and self.percentile is None:
            raise BadValue("percentile", f"a number in (0, 100): statistic \"{self.statistic}\" needs it")
        if self.statistic == "exceedance" and self.threshold is None:
            raise BadValue("threshold", "a number (the outcome's unit): statistic \"exceedance\" is P(outcome > threshold)")
        if self.statistic not in ("quantile", "cvar") and self.percentile is not None:
            raise BadValue("percentile", f"no percentile for statistic \"{self.statistic}\"")
        if self.statistic != "exceedance" and self.threshold is not None:
            raise BadValue("threshold", f"no threshold for statistic \"{self.statistic}\" (only \"exceedance\")")
        return self


class RobustObjectiveConfig(StatisticConfig):
    scale: float | None = Field(None, gt=0)


class RobustConstraintConfig(StatisticConfig):
    limit: float = Field(gt=0)

    @model_validator(mode="after")
    def _probability(self):
        if self.statistic == "exceedance" and not self.limit < 1.0:
            raise BadValue("limit", "a probability in (0, 1) for statistic \"exceedance\"")
        if self.statistic == "exceedance" and not self.threshold > 0.0:
            raise BadValue("threshold", "a number > 0 for an exceedance constraint (it is imposed as q_(1-limit) / threshold - 1 <= 0)")
        return self


class RobustSpec(Table):
    samples: int = Field(gt=1, le=1_000_000)
    seed: int = Field(1, ge=0, le=MAX_SEED)
    validation_samples: int = Field(10_000, gt=1, le=MAX_SAMPLES)
    validation_seed: int = Field(2, ge=0, le=MAX_SEED)
    rk4_dt_s: float | None = Field(None, gt=0)
    state_form: Literal["spherical", "cartesian", "auto"] = DEFAULT_STATE_FORM
    bandwidth_factor: float = Field(1.0, gt=0)
    trust_radius_deg: float = Field(5.0, gt=0, le=180)
    # The SQP stops when three accepted iterations change the objective by less than
    # this (relative): a statistic of a few hundred samples has no meaning in its 8th
    # digit (optimiser.objective_tolerance suits a deterministic nominal problem).
    objective_tolerance: float = Field(1e-4, gt=0)
    nominal_first: bool = True
    iterations: int | None = Field(None, gt=0, le=MAX_ITERATIONS)
    target_latitude_deg: float | None = Field(None, ge=-90, le=90)
    target_longitude_deg: float | None = None
    objective: RobustObjectiveConfig
    constraints: list[RobustConstraintConfig] = Field(default_factory=list)

    @model_validator(mode="after")
    def _seeds(self):
        if self.validation_seed == self.seed:
            raise BadValue("validation_seed", f"a seed other than robust.seed = {self.seed} (validation needs fresh samples)")
        return self


def read_robust_spec(cfg: Config) -> RobustSpec:
    """Validate ``[robust]``; raises :class:`ConfigError` naming ``robust.<key>``."""
    if cfg.robust is None:
        raise ConfigError(cfg.source, "robust", "a [robust] table (samples, [robust.objective], ...)")
    spec = validate_model(RobustSpec, cfg.robust, cfg.source, prefix="robust")
    if cfg.dispersion is None:
        raise ConfigError(cfg.source, "dispersion", "a [dispersion] table: the distributions a robust optimisation samples")
    # Every table the run will read is checked now, not when its stage starts (the
    # dispersion's model, which needs JAX, after the tables that do not).
    read_dispersion_spec(cfg)
    rk4_steps = cfg.termination.max_time_s / robust_dt_s(cfg, spec)
    if spec.rk4_dt_s is not None and rk4_steps > MAX_RK4_STEPS:
        raise ConfigError(cfg.source, "robust.rk4_dt_s",
                          f"expected at most {MAX_RK4_STEPS} RK4 steps over termination.max_time_s = "
                          f"{cfg.termination.max_time_s:g} s, got {rk4_steps:.0f}")
    if cfg.objective is not None:
        validate_model(ObjectiveConfig, cfg.objective, cfg.source, prefix="objective")
    c = cfg.controls
    if not (c.alpha_deg.optimise or c.bank_deg.optimise):
        raise ConfigError(cfg.source, "controls.bank_deg.optimise", "true for at least one schedule (bank_deg or alpha_deg)")
    if c.independent != "time":
        raise ConfigError(cfg.source, "controls.independent", "\"time\" for a robust optimisation (nodes over a fixed time span)")
    uses_miss = spec.objective.outcome == "miss_distance_m" or any(k.outcome == "miss_distance_m" for k in spec.constraints)
    if uses_miss and target_deg(cfg, spec) is None:
        raise ConfigError(cfg.source, "robust.target_latitude_deg",
                          "a target (robust.target_latitude_deg and target_longitude_deg, or an [objective] of kind \"target\") for miss_distance_m")
    _robust_optimiser(cfg)
    parse_dispersion(cfg)
    return spec


def _robust_optimiser(cfg: Config) -> OptimiserConfig:
    """The validated ``[optimiser]`` of a robust optimisation."""
    opt = validate_model(OptimiserConfig, cfg.optimiser or {}, cfg.source, prefix="optimiser")
    if opt.method != "sqp":
        raise ConfigError(cfg.source, "optimiser.method",
                          "\"sqp\" for a robust optimisation (its Jacobian is forward mode through the samples' flights)")
    return opt


def target_deg(cfg: Config, spec: RobustSpec) -> tuple[float, float] | None:
    """The miss-distance target: ``robust.target_latitude_deg`` and ``target_longitude_deg``,
    else the ``[objective]``'s target (None without one)."""
    if spec.target_latitude_deg is not None and spec.target_longitude_deg is not None:
        return spec.target_latitude_deg, spec.target_longitude_deg
    if cfg.objective is None:
        return None
    objective = validate_model(ObjectiveConfig, cfg.objective, cfg.source, prefix="objective")
    for term in objective.term_list():
        if term.kind == "target":
            return term.latitude_deg, term.longitude_deg
    return None


def model_with_seed(cfg: Config, seed: int) -> DispersionModel:
    """The config's dispersion model drawn with ``seed``."""
    table = dict(cfg.dispersion)
    table["seed"] = int(seed)
    return parse_dispersion(cfg.model_copy(update={"dispersion": table}))[1]


def robust_dt_s(cfg: Config, spec: RobustSpec) -> float:
    """The RK4 step of the robust samples: ``robust.rk4_dt_s``, else ``dispersion.rk4_dt_s``."""
    if spec.rk4_dt_s is not None:
        return float(spec.rk4_dt_s)
    return float((cfg.dispersion or {}).get("rk4_dt_s", 1.0))


def robust_statistics(spec: RobustSpec) -> tuple[RobustObjective, tuple[RobustConstraint, ...]]:
    """The objective and the constraints of ``[robust]`` as library objects."""
    from ..optimise import RobustConstraint, RobustObjective

    o = spec.objective
    objective = RobustObjective(outcome=o.outcome, statistic=o.statistic, percentile=o.percentile,
                                threshold=o.threshold, bandwidth=o.bandwidth, scale=o.scale)
    constraints = tuple(
        RobustConstraint(outcome=c.outcome, statistic=c.statistic, percentile=c.percentile, threshold=c.threshold,
                         bandwidth=c.bandwidth, limit=c.limit)
        for c in spec.constraints
    )
    return objective, constraints


def robust_options(cfg: Config, spec: RobustSpec) -> tuple[SolverOptions, OptimiserConfig]:
    """The SQP options of a robust optimisation (and the validated ``[optimiser]`` table)."""
    opt = _robust_optimiser(cfg)
    from ..optimise import QP_RELAXATION_WEIGHT, SolverOptions

    # The SQP's step box: robust.trust_radius_deg on every node. A full QP step (a 1 rad
    # box) can jump from an infeasible nominal optimum into a region where many samples
    # skip out, whose statistics are not smooth (a sample's miss jumps when it changes
    # event), where the line search stalls. Inside the box the linearised constraints
    # often cannot be met from such a start: the relaxed QP takes over there.
    return SolverOptions(method="sqp", constraint_tolerance=opt.constraint_tolerance,
                         gradient_tolerance=opt.gradient_tolerance, objective_tolerance=spec.objective_tolerance,
                         trust_radius=math.radians(spec.trust_radius_deg),
                         qp_relaxation_weight=QP_RELAXATION_WEIGHT), opt


def build_robust_problem(cfg: Config, spec: RobustSpec | None = None, controls: ControlSchedules | None = None,
                         samples: int | None = None) -> RobustOptimisation:
    """The :class:`~edla_jax.optimise.RobustOptimisation` of a config: the dispersion's model
    with ``robust.seed``, its first ``samples`` (default ``robust.samples``) samples drawn
    once, the starting schedules ``controls`` (default the config's)."""
    import equinox as eqx

    from ..optimise import build_robust

    spec = read_robust_spec(cfg) if spec is None else spec
    dspec, _ = parse_dispersion(cfg)
    model = model_with_seed(cfg, spec.seed)
    problem = build_problem(cfg)
    if controls is not None:
        problem = eqx.tree_at(lambda p: p.controls, problem, controls)
    objective, constraints = robust_statistics(spec)
    target = target_deg(cfg, spec) or (0.0, 0.0)
    return build_robust(
        problem, model, objective, constraints,
        samples=int(spec.samples if samples is None else samples), rk4_dt_s=robust_dt_s(cfg, spec),
        target_rad=(math.radians(target[0]), math.radians(target[1])),
        free_alpha=bool(cfg.controls.alpha_deg.optimise), free_bank=bool(cfg.controls.bank_deg.optimise),
        success_codes=success_codes_of(cfg, dspec), state_form=spec.state_form,
        bandwidth_factor=spec.bandwidth_factor,
    )
