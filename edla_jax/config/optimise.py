"""The optimisation tables of a config (``[objective]``, ``[constraints]``, ``[optimiser]``)
and the library objects they describe.

:func:`read_optimise_tables` validates the tables (one-line
:class:`~edla_jax.config.ConfigError` naming ``objective.<key>``, ...), and
:func:`optimisation_spec` turns them into the objects of :mod:`edla_jax.optimise`: the
objective terms, :class:`~edla_jax.optimise.Constraints`,
:class:`~edla_jax.optimise.FreeControls`, :class:`~edla_jax.optimise.Transcription` and
:class:`~edla_jax.optimise.SolverOptions` (degrees converted to radians).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, NamedTuple

from pydantic import Field, model_validator

from ..names import OBJECTIVE_KINDS
from .entry import Config, require_simple_environment
from .errors import ConfigError
from .schema import MAX_ITERATIONS, BadValue, Table, validate_model

if TYPE_CHECKING:
    from ..optimise import Constraints, FreeControls, ObjectiveTerm, SolverOptions, Transcription

__all__ = [
    "FINAL_KEYS",
    "ConstraintsConfig",
    "FinalConstraintsConfig",
    "ObjectiveConfig",
    "ObjectiveTermConfig",
    "OptimisationSpec",
    "OptimiseSetup",
    "OptimiserConfig",
    "optimisation_of",
    "optimisation_spec",
    "read_optimise_tables",
    "solver_options",
]

#: The terminal-condition keys of ``[constraints.final]``, in the equality rows' order.
FINAL_KEYS = ("altitude_m", "speed_mps", "flight_path_deg", "heading_deg", "latitude_deg", "longitude_deg")
_TARGET_KINDS = ("target", "target_downrange")


class ObjectiveTermConfig(Table):
    kind: Literal[OBJECTIVE_KINDS]  # type: ignore[valid-type]
    weight: float = Field(1.0, gt=0)
    latitude_deg: float | None = Field(None, ge=-90, le=90)
    longitude_deg: float | None = None
    downrange_m: float | None = Field(None, gt=0)
    scale_m: float = Field(10_000.0, gt=0)

    @model_validator(mode="after")
    def _needs(self):
        if self.kind == "target" and (self.latitude_deg is None or self.longitude_deg is None):
            missing = "latitude_deg" if self.latitude_deg is None else "longitude_deg"
            raise BadValue(missing, "a number (deg): kind = \"target\" needs latitude_deg and longitude_deg")
        if self.kind == "target_downrange" and self.downrange_m is None:
            raise BadValue("downrange_m", "a number > 0 (m): kind = \"target_downrange\" needs it")
        return self


class ObjectiveConfig(ObjectiveTermConfig):
    """``[objective]``: one term (``kind`` ...) or a weighted sum (``[[objective.terms]]``)."""

    kind: Literal[OBJECTIVE_KINDS] | None = None  # type: ignore[valid-type]
    terms: list[ObjectiveTermConfig] | None = None

    @model_validator(mode="after")
    def _one_form(self):
        if (self.kind is None) == (self.terms is None or len(self.terms) == 0):
            raise BadValue("kind", f"exactly one of kind (one of {', '.join(OBJECTIVE_KINDS)}) or [[objective.terms]]")
        return self

    def term_list(self) -> list[ObjectiveTermConfig]:
        if self.terms:
            return list(self.terms)
        data = self.model_dump(exclude={"terms"})
        return [ObjectiveTermConfig(**data)]


class FinalConstraintsConfig(Table):
    altitude_m: float | None = None
    speed_mps: float | None = Field(None, ge=0)
    flight_path_deg: float | None = Field(None, ge=-90, le=90)
    heading_deg: float | None = None
    latitude_deg: float | None = Field(None, ge=-90, le=90)
    longitude_deg: float | None = None


class ConstraintsConfig(Table):
    max_heat_rate_W_m2: float | None = Field(None, gt=0)
    max_heat_load_J_m2: float | None = Field(None, gt=0)
    max_load_factor_g: float | None = Field(None, gt=0)
    max_dynamic_pressure_Pa: float | None = Field(None, gt=0)
    max_alpha_rate_deg_s: float | None = Field(None, gt=0)
    max_bank_rate_deg_s: float | None = Field(None, gt=0)
    final: FinalConstraintsConfig = FinalConstraintsConfig()


class OptimiserConfig(Table):
    method: Literal["sqp", "lbfgs", "adam"] = "lbfgs"
    iterations: int = Field(500, gt=0, le=MAX_ITERATIONS)
    transcription: Literal["fixed_step", "adaptive"] = "fixed_step"
    steps: int = Field(400, ge=10, le=100_000)
    final_time_guess_s: float | None = Field(None, gt=0)
    inner_iterations: int = Field(60, gt=0, le=MAX_ITERATIONS)
    constraint_tolerance: float = Field(1e-4, gt=0)
    gradient_tolerance: float = Field(1e-7, gt=0)
    objective_tolerance: float = Field(1e-12, ge=0)
    penalty_initial: float = Field(10.0, gt=0)
    penalty_growth: float = Field(10.0, gt=1)
    penalty_max: float = Field(1e8, gt=0)
    learning_rate: float = Field(1e-2, gt=0)
    memory_size: int = Field(10, gt=0, le=1000)
    checkpoint_every: int = Field(25, gt=0, le=MAX_ITERATIONS)
    bounds: Literal["squash", "clip"] = "squash"
    dense_check: Literal["rk4", "adaptive"] = "rk4"
    dense_check_dt_s: float | None = Field(None, gt=0)


class OptimiseSetup(NamedTuple):
    objective: ObjectiveConfig
    constraints: ConstraintsConfig
    optimiser: OptimiserConfig


def read_optimise_tables(cfg: Config) -> OptimiseSetup:
    """Validate ``[objective]``, ``[constraints]`` and ``[optimiser]``; raises ConfigError."""
    if cfg.objective is None:
        raise ConfigError(cfg.source, "objective", "an [objective] table (kind = ...) for optimise")
    require_simple_environment(cfg, "optimise")
    objective = validate_model(ObjectiveConfig, cfg.objective, cfg.source, prefix="objective")
    constraints = validate_model(ConstraintsConfig, cfg.constraints or {}, cfg.source, prefix="constraints")
    optimiser = validate_model(OptimiserConfig, cfg.optimiser or {}, cfg.source, prefix="optimiser")
    c = cfg.controls
    free = c.alpha_deg.optimise or c.bank_deg.optimise
    if not free:
        raise ConfigError(cfg.source, "controls.bank_deg.optimise", "true for at least one schedule (bank_deg or alpha_deg)")
    final_given = [k for k in FINAL_KEYS if getattr(constraints.final, k) is not None]
    rates = (constraints.max_alpha_rate_deg_s, constraints.max_bank_rate_deg_s)
    for name, rate, schedule in zip(("alpha", "bank"), rates, (c.alpha_deg, c.bank_deg)):
        if rate is None:
            continue
        key = f"constraints.max_{name}_rate_deg_s"
        if c.independent != "time":
            raise ConfigError(cfg.source, key, "a rate limit only on schedules in time (controls.independent = \"time\")")
        if not schedule.optimise or len(schedule.values) < 2:
            raise ConfigError(cfg.source, key, f"a free schedule (controls.{name}_deg.optimise = true) of at least two nodes")
    if optimiser.transcription == "fixed_step" and not final_given:
        raise ConfigError(
            cfg.source, "constraints.final",
            "at least one terminal condition (altitude_m, speed_mps, ...): it defines the end of a fixed-step flight",
        )
    return OptimiseSetup(objective, constraints, optimiser)


def solver_options(opt: OptimiserConfig) -> SolverOptions:
    """The :class:`~edla_jax.optimise.SolverOptions` of an ``[optimiser]`` table."""
    from ..optimise import SolverOptions

    return SolverOptions(
        method=opt.method, inner_iterations=opt.inner_iterations, constraint_tolerance=opt.constraint_tolerance,
        gradient_tolerance=opt.gradient_tolerance, objective_tolerance=opt.objective_tolerance,
        penalty_initial=opt.penalty_initial, penalty_growth=opt.penalty_growth, penalty_max=opt.penalty_max,
        learning_rate=opt.learning_rate, memory_size=opt.memory_size,
    )


@dataclass(frozen=True)
class OptimisationSpec:
    """What a config's optimisation tables ask for, as library objects."""

    objective: tuple[ObjectiveTerm, ...]
    constraints: Constraints
    free: FreeControls
    transcription: Transcription
    options: SolverOptions
    iterations: int
    checkpoint_every: int


def _radians(value: float | None) -> float | None:
    return None if value is None else math.radians(value)


def optimisation_spec(cfg: Config, setup: OptimiseSetup | None = None) -> OptimisationSpec:
    """The library objects of a config's optimisation tables (validated first)."""
    from ..optimise import Constraints, FinalConditions, FreeControls, ObjectiveTerm, Transcription

    obj, cons, opt = read_optimise_tables(cfg) if setup is None else setup
    terms = tuple(
        ObjectiveTerm(
            kind=t.kind, weight=t.weight, latitude_rad=_radians(t.latitude_deg), longitude_rad=_radians(t.longitude_deg),
            downrange_m=t.downrange_m,
            # scale_m is the target kinds' scale; the other kinds' scales come from limits
            # or the initial guess.
            scale=t.scale_m if t.kind in _TARGET_KINDS else None,
        )
        for t in obj.term_list()
    )
    fin = cons.final
    final = FinalConditions(
        altitude_m=fin.altitude_m, speed_mps=fin.speed_mps, flight_path_rad=_radians(fin.flight_path_deg),
        heading_rad=_radians(fin.heading_deg), latitude_rad=_radians(fin.latitude_deg),
        longitude_rad=_radians(fin.longitude_deg),
    )
    constraints = Constraints(
        max_heat_rate_W_m2=cons.max_heat_rate_W_m2, max_heat_load_J_m2=cons.max_heat_load_J_m2,
        max_load_factor_g=cons.max_load_factor_g, max_dynamic_pressure_Pa=cons.max_dynamic_pressure_Pa,
        max_alpha_rate_rad_s=_radians(cons.max_alpha_rate_deg_s), max_bank_rate_rad_s=_radians(cons.max_bank_rate_deg_s),
        final=final,
    )
    c = cfg.controls
    free = FreeControls(alpha=bool(c.alpha_deg.optimise), bank=bool(c.bank_deg.optimise),
                        final_time=bool(c.optimise_final_time), bounds=opt.bounds)
    transcription = Transcription(kind=opt.transcription, steps=opt.steps, final_time_guess_s=opt.final_time_guess_s)
    return OptimisationSpec(terms, constraints, free, transcription, solver_options(opt), opt.iterations,
                            opt.checkpoint_every)


def optimisation_of(cfg: Config, setup: OptimiseSetup | None = None):
    """The :class:`~edla_jax.optimise.TrajectoryOptimisation` of a config and its
    :class:`~edla_jax.optimise.SolverOptions` (the problem its tables describe, built as
    :func:`edla_jax.jobs.run_optimise` builds it)."""
    from ..optimise import build_optimisation
    from .entry import build_problem

    spec = optimisation_spec(cfg, setup)
    problem = build_optimisation(build_problem(cfg), spec.objective, spec.constraints, spec.free, spec.transcription)
    return problem, spec.options
