"""The ``[guidance]`` table of an entry config and the closed loop it describes.

:func:`parse_guidance` validates the table (pydantic, one-line
:class:`~edla_jax.config.ConfigError` naming ``guidance.<key>``) against the config it
sits in; :func:`guidance_of` builds the :class:`~edla_jax.guidance.GuidedSimulation`
(the law, its roll limits, the navigation errors and the loop's period and step) that
``edla-jax simulate`` flies once and ``edla-jax dispersion`` flies per sample.

Angles are in degrees in the file and radians in the objects built; the navigation
errors are 1-sigma values, the position error in metres (converted to latitude and
longitude by the planet radius, the longitude at the target's latitude).
"""

from __future__ import annotations

import functools
import inspect
import math
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field, model_validator

from ..names import CORRECTOR_DERIVATIVES
from .entry import Config, build_planet, build_problem, initial_altitude_m, require_simple_environment
from .errors import ConfigError
from .schema import MAX_RK4_STEPS, BadValue, Table, validate_model

if TYPE_CHECKING:
    from ..guidance import GuidedSimulation, PredictorCorrector, Target
    from ..simulation import EntryProblem

__all__ = [
    "GUIDANCE_LAWS",
    "MAX_GUIDANCE_CYCLES",
    "MAX_REFERENCE_NODES",
    "REFERENCE_DEFAULTS",
    "CorridorConfig",
    "GuidanceConfig",
    "GuidanceTargetConfig",
    "LimitsConfig",
    "NavigationConfig",
    "ReferenceConfig",
    "guidance_of",
    "guidance_target",
    "parse_guidance",
    "read_guidance",
    "resolved_guidance",
    "resolved_widths",
]

#: The laws ``guidance.law`` names.
GUIDANCE_LAWS = ("predictor_corrector", "reference_tracking")
#: Guidance cycles a flight may take over ``termination.max_time_s`` (the per-cycle
#: history is allocated for all of them).
MAX_GUIDANCE_CYCLES = 1_000_000
#: Nodes of the reference-tracking law's table.
MAX_REFERENCE_NODES = 100_000
#: Corrector iterations per guidance cycle.
MAX_NEWTON_ITERATIONS = 1000

_CROSSRANGE_KEYS = ("width_at_zero_m", "width_m_per_mps", "min_width_m", "max_width_m", "width_m_per_mps2")
_HEADING_KEYS = ("width_at_zero_deg", "width_deg_per_mps", "min_width_deg", "max_width_deg", "width_deg_per_mps2")
_WIDTH_NAMES = ("width_at_zero", "width_per_mps", "min_width", "max_width", "width_per_mps2")
_ANGLE = dict(ge=0.0, le=180.0)


class GuidanceTargetConfig(Table):
    latitude_deg: float = Field(gt=-90.0, lt=90.0)
    longitude_deg: float
    altitude_m: float | None = None
    speed_mps: float | None = Field(None, ge=0.0)


class CorridorConfig(Table):
    # "predicted_crossrange": the predictive lateral logic (widths on the predicted miss, m).
    kind: Literal["crossrange", "heading", "predicted_crossrange"] = "crossrange"
    width_at_zero_m: float | None = Field(None, ge=0.0)
    width_m_per_mps: float | None = Field(None, ge=0.0)
    min_width_m: float | None = Field(None, ge=0.0)
    max_width_m: float | None = Field(None, gt=0.0)
    width_m_per_mps2: float | None = Field(None, ge=0.0)
    width_at_zero_deg: float | None = Field(None, ge=0.0, le=180.0)
    width_deg_per_mps: float | None = Field(None, ge=0.0)
    min_width_deg: float | None = Field(None, ge=0.0, le=180.0)
    max_width_deg: float | None = Field(None, gt=0.0, le=180.0)
    width_deg_per_mps2: float | None = Field(None, ge=0.0)
    # A reversal is flown this many guidance periods after the estimated crossing of the
    # corridor's edge (AbstractCorridor.reversal); within the coming period by design.
    delay_periods: float | None = Field(None, ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _kind(self):
        own, other = (_HEADING_KEYS, _CROSSRANGE_KEYS) if self.kind == "heading" else (_CROSSRANGE_KEYS, _HEADING_KEYS)
        for key in other:
            if getattr(self, key) is not None:
                raise BadValue(key, f"one of {list(own)} for kind = \"{self.kind}\" ({key} is for the other kind)")
        low, high = own[2], own[3]
        lo, hi = getattr(self, low), getattr(self, high)
        if lo is not None and hi is not None and lo > hi:
            raise BadValue(low, f"{low} <= {high} (got {lo} > {hi})")
        return self


class LimitsConfig(Table):
    max_rate_deg_s: float = Field(20.0, gt=0.0, le=3600.0)
    max_acceleration_deg_s2: float = Field(5.0, gt=0.0, le=36000.0)


class NavigationConfig(Table):
    altitude_m: float = Field(0.0, ge=0.0)
    position_m: float = Field(0.0, ge=0.0)
    speed_mps: float = Field(0.0, ge=0.0)
    flight_path_deg: float = Field(0.0, ge=0.0, le=90.0)
    heading_deg: float = Field(0.0, ge=0.0, le=180.0)


class ReferenceConfig(Table):
    # None: the default of edla_jax.guidance.reference_tracking (resolved_guidance records it).
    nodes: int | None = Field(None, ge=2, le=MAX_REFERENCE_NODES)
    gain: float | None = Field(None, ge=0.0)
    predictor_dt_s: float | None = Field(None, gt=0.0)
    max_predictor_steps: int | None = Field(None, ge=1, le=MAX_RK4_STEPS)


@functools.cache
def _reference_defaults() -> dict[str, Any]:
    from ..guidance.reference_tracking import reference_tracking  # the library's own, whatever the package holds

    return {k: inspect.signature(reference_tracking).parameters[k].default for k in ReferenceConfig.model_fields}


def __getattr__(name: str):
    # REFERENCE_DEFAULTS is read from the guidance law's signature on first use: importing
    # the schema does not import the law (nor JAX).
    if name == "REFERENCE_DEFAULTS":
        return _reference_defaults()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _reference_arguments(spec: ReferenceConfig | None) -> dict[str, Any]:
    """The keyword arguments of :func:`~edla_jax.guidance.reference_tracking` the
    ``[guidance.reference]`` table gives, the function's defaults filled in
    (:data:`REFERENCE_DEFAULTS`: the defaults of :func:`~edla_jax.guidance.reference_tracking`
    for the keys of ``[guidance.reference]``)."""
    given = {} if spec is None else {k: v for k, v in spec.model_dump().items() if v is not None}
    return {k: given.get(k, default) for k, default in _reference_defaults().items()}


class GuidanceConfig(Table):
    law: Literal[GUIDANCE_LAWS] = "predictor_corrector"  # type: ignore[valid-type]
    period_s: float = Field(2.0, gt=0.0)
    dt_s: float = Field(1.0, gt=0.0)
    target: GuidanceTargetConfig
    final_bank_deg: float = Field(50.0, **_ANGLE)
    initial_guess_deg: float = Field(50.0, **_ANGLE)
    min_bank_deg: float = Field(0.0, **_ANGLE)
    max_bank_deg: float = Field(180.0, **_ANGLE)
    max_newton_step_deg: float = Field(30.0, gt=0.0, le=180.0)
    hold_speed_mps: float = Field(300.0, ge=0.0)
    predictor_dt_s: float = Field(4.0, gt=0.0)
    max_predictor_steps: int = Field(1000, ge=1, le=MAX_RK4_STEPS)
    newton_iterations: int = Field(1, ge=1, le=MAX_NEWTON_ITERATIONS)
    derivative: Literal[CORRECTOR_DERIVATIVES] = "exact"  # type: ignore[valid-type]
    filter_gain: float = Field(0.1, ge=0.0, le=1.0)
    max_load_factor_g: float | None = Field(None, gt=0.0)
    max_heat_rate_W_m2: float | None = Field(None, gt=0.0)
    constraint_margin: float = Field(0.95, gt=0.0, le=1.0)
    constraint_time_constant_s: float = Field(7.0, gt=0.0, le=1000.0)
    corridor: CorridorConfig = CorridorConfig()
    limits: LimitsConfig = LimitsConfig()
    navigation: NavigationConfig = NavigationConfig()
    reference: ReferenceConfig | None = None

    @model_validator(mode="after")
    def _consistent(self):
        steps = self.period_s / self.dt_s
        if steps < 1.0 - 1e-9 or abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise BadValue("period_s", f"a whole multiple (>= 1) of dt_s = {self.dt_s:g} s, got {self.period_s:g} s")
        if self.min_bank_deg > self.max_bank_deg:
            raise BadValue("min_bank_deg", f"min_bank_deg <= max_bank_deg (got {self.min_bank_deg} > {self.max_bank_deg})")
        if self.reference is not None and self.law != "reference_tracking":
            raise BadValue("reference", "no [guidance.reference] table unless law = \"reference_tracking\"")
        if self.law == "reference_tracking" and self.corridor.kind == "predicted_crossrange":
            raise BadValue("corridor.kind", "\"crossrange\" or \"heading\" for law = \"reference_tracking\" (the "
                                            "predictive lateral logic needs the predictor-corrector's predictor)")
        return self


def read_guidance(cfg: Config) -> GuidanceConfig:
    """Validate ``cfg.guidance`` as far as it can be without building the law (no JAX):
    every check of :func:`parse_guidance` but the corridor's widths with the library's
    defaults filled in; raises :class:`ConfigError` naming ``guidance.<key>``."""
    source = cfg.source
    if cfg.guidance is None:
        raise ConfigError(source, "guidance", "a [guidance] table (law, [guidance.target], ...)")
    require_simple_environment(cfg, "a guided flight ([guidance])")
    spec = validate_model(GuidanceConfig, cfg.guidance, source, prefix="guidance")
    max_time = cfg.termination.max_time_s
    for key, step, bound in (("period_s", spec.period_s, MAX_GUIDANCE_CYCLES), ("dt_s", spec.dt_s, MAX_RK4_STEPS)):
        if max_time / step > bound:
            raise ConfigError(source, f"guidance.{key}",
                              f"expected at most {bound} {'guidance cycles' if key == 'period_s' else 'RK4 steps'} over "
                              f"termination.max_time_s = {max_time:g} s ({key} >= {max_time / bound:g}), "
                              f"got {max_time / step:.0f}")
    altitude, speed = guidance_target(cfg, spec)
    h0, v0 = initial_altitude_m(cfg), cfg.initial.speed_mps
    if not altitude < h0:
        raise ConfigError(source, "guidance.target.altitude_m", f"expected a value below the initial altitude {h0:g} m, got {altitude:g}")
    if not speed < v0:
        raise ConfigError(source, "guidance.target.speed_mps", f"expected a value below the initial speed {v0:g} m/s, got {speed:g}")
    return spec


def parse_guidance(cfg: Config) -> GuidanceConfig:
    """Validate ``cfg.guidance`` against the config it sits in; raises :class:`ConfigError`
    naming ``guidance.<key>``."""
    source = cfg.source
    spec = read_guidance(cfg)
    corridor = _corridor(spec.corridor)
    if float(corridor.min_width) > float(corridor.max_width):
        key = "min_width_deg" if spec.corridor.kind == "heading" else "min_width_m"
        raise ConfigError(source, f"guidance.corridor.{key}",
                          "expected a minimum width <= the maximum width (the defaults filled in: "
                          f"{resolved_widths(spec.corridor)})")
    return spec


def guidance_target(cfg: Config, spec: GuidanceConfig) -> tuple[float, float]:
    """The target's terminal (altitude_m, speed_mps): the table's, or ``[termination]``'s."""
    t = spec.target
    altitude = cfg.termination.altitude_m if t.altitude_m is None else t.altitude_m
    speed = cfg.termination.speed_mps if t.speed_mps is None else t.speed_mps
    return float(altitude), float(speed)


def _corridor(spec: CorridorConfig):
    from ..guidance import CrossrangeCorridor, HeadingCorridor, PredictedCrossrangeCorridor

    delay = {} if spec.delay_periods is None else {"delay_periods": spec.delay_periods}
    if spec.kind != "heading":
        names = dict(zip(_WIDTH_NAMES, _CROSSRANGE_KEYS))
        kind = PredictedCrossrangeCorridor if spec.kind == "predicted_crossrange" else CrossrangeCorridor
        return kind(**{k: getattr(spec, v) for k, v in names.items() if getattr(spec, v) is not None}, **delay)
    names = dict(zip(_WIDTH_NAMES, _HEADING_KEYS))
    return HeadingCorridor(**{k: math.radians(getattr(spec, v)) for k, v in names.items() if getattr(spec, v) is not None},
                           **delay)


def resolved_widths(spec: CorridorConfig) -> dict[str, float]:
    """The corridor's five width coefficients under their keys for its kind, and its reversal delay,
    the library's defaults filled in where the table gives none."""
    corridor = _corridor(spec)
    names = _WIDTH_NAMES
    delay = {"delay_periods": float(corridor.delay_periods)}
    if spec.kind != "heading":
        return {**{k: float(getattr(corridor, n)) for k, n in zip(_CROSSRANGE_KEYS, names)}, **delay}
    return {**{k: math.degrees(float(getattr(corridor, n))) for k, n in zip(_HEADING_KEYS, names)}, **delay}


def _navigation_sigma(spec: NavigationConfig, radius_m: float, target_lat_deg: float) -> list[float]:
    """1-sigma errors on ``[h, lon, lat, v, gamma, psi, m]`` (SI) of the ``[guidance.navigation]`` table."""
    east = radius_m * math.cos(math.radians(target_lat_deg))
    return [spec.altitude_m, spec.position_m / east, spec.position_m / radius_m, spec.speed_mps,
            math.radians(spec.flight_path_deg), math.radians(spec.heading_deg), 0.0]


def _predictor_corrector(spec: GuidanceConfig, problem: EntryProblem, target: Target, corridor) -> PredictorCorrector:
    from ..guidance import PredictorCorrector, onboard_model

    inf = math.inf
    return PredictorCorrector(
        model=onboard_model(problem), target=target, corridor=corridor,
        final_bank_rad=math.radians(spec.final_bank_deg), initial_guess_rad=math.radians(spec.initial_guess_deg),
        min_bank_rad=math.radians(spec.min_bank_deg), max_bank_rad=math.radians(spec.max_bank_deg),
        max_newton_step_rad=math.radians(spec.max_newton_step_deg), filter_gain=spec.filter_gain,
        hold_speed_mps=spec.hold_speed_mps,
        max_load_factor_g=inf if spec.max_load_factor_g is None else spec.max_load_factor_g,
        max_heat_rate_W_m2=inf if spec.max_heat_rate_W_m2 is None else spec.max_heat_rate_W_m2,
        constraint_margin=spec.constraint_margin, constraint_time_constant_s=spec.constraint_time_constant_s,
        predictor_dt_s=spec.predictor_dt_s, max_predictor_steps=spec.max_predictor_steps,
        newton_iterations=spec.newton_iterations, derivative=spec.derivative,
    )


def guidance_of(cfg: Config, problem: EntryProblem | None = None, spec: GuidanceConfig | None = None) -> GuidedSimulation:
    """The :class:`~edla_jax.guidance.GuidedSimulation` of the config's ``[guidance]``
    table about its (nominal) ``problem``: the law with its onboard model of the nominal,
    the roll limits, the navigation errors, the period and the step. Raises
    :class:`ConfigError` naming ``guidance.<key>``.

    ``law = "reference_tracking"`` builds its reference by flying the nominal (eagerly,
    once) with the predictor-corrector the table's other keys describe.
    """
    from ..guidance import BankLimits, GuidedSimulation, Target, reference_tracking

    spec = parse_guidance(cfg) if spec is None else spec
    problem = build_problem(cfg) if problem is None else problem
    altitude, speed = guidance_target(cfg, spec)
    t = spec.target
    target = Target(math.radians(t.latitude_deg), math.radians(t.longitude_deg), altitude, speed)
    corridor = _corridor(spec.corridor)
    limits = BankLimits(max_rate_rad_s=math.radians(spec.limits.max_rate_deg_s),
                        max_acceleration_rad_s2=math.radians(spec.limits.max_acceleration_deg_s2))
    law = _predictor_corrector(spec, problem, target, corridor)
    if spec.law == "reference_tracking":
        law = reference_tracking(problem, target, **_reference_arguments(spec.reference), corridor=corridor,
                                 hold_speed_mps=spec.hold_speed_mps, limits=limits, period_s=spec.period_s,
                                 dt_s=spec.dt_s, reference_law=law)
    sigma = _navigation_sigma(spec.navigation, float(problem.planet.radius_m), t.latitude_deg)
    return GuidedSimulation(law, limits=limits, navigation_sigma=sigma, period_s=spec.period_s, dt_s=spec.dt_s)


def resolved_guidance(cfg: Config, spec: GuidanceConfig | None = None) -> dict[str, Any]:
    """The ``[guidance]`` table as flown, every default filled in: the target's terminal
    altitude and speed, the corridor's widths, the reference table of reference tracking
    (for ``summary.json`` and the run fingerprint)."""
    spec = parse_guidance(cfg) if spec is None else spec
    out = spec.model_dump()
    out["target"]["altitude_m"], out["target"]["speed_mps"] = guidance_target(cfg, spec)
    out["corridor"].update(resolved_widths(spec.corridor))
    for key in _CROSSRANGE_KEYS if spec.corridor.kind == "heading" else _HEADING_KEYS:
        out["corridor"].pop(key, None)
    if spec.law == "reference_tracking":
        out["reference"] = _reference_arguments(spec.reference)
    else:
        out.pop("reference", None)
    radius = float(build_planet(cfg).radius_m)
    out["navigation_sigma"] = _navigation_sigma(spec.navigation, radius, spec.target.latitude_deg)
    return out
