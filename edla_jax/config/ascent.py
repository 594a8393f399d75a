"""Config schema of the ``staging`` and ``ascent`` commands (chapter 3), and its builders.

One TOML file can serve both commands: ``staging`` reads ``[staging]`` and ``[[stages]]``
(``isp_s`` and ``structural_ratio`` — or the stage masses, from which β follows), ``ascent``
reads ``[[stages]]`` (thrust, Isp, propellant and dry mass, drag area), ``[ascent]``,
``[launch]``, ``[guidance]`` and the environment tables ``[planet]``, ``[atmosphere]``,
``[dynamics]`` and ``[vehicle.aero]`` of the entry config (the same tables and names;
the top-level ``[aero]`` of older ascent configs is still read, with a deprecation
notice on stderr). The
core ``Config`` is made for entry (it requires ``[vehicle]`` and ``[initial]``), so these
files have their own top-level model. Every key is documented in ``docs/ascent.md``.

Errors are the project's one-line :class:`~edla_jax.config.ConfigError` (file, key,
expectation), raised before anything is computed or written.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field, model_validator

from ..names import PROPELLANT_NAMES
from .entry import AeroConfig, AtmosphereConfig, DynamicsConfig, PlanetConfig, aero_of, build_atmosphere, build_planet
from .errors import ConfigError
from .files import read_toml
from .table_files import expand_atmosphere_file, expand_table_files
from .schema import MAX_ITERATIONS, MAX_STEP_BUDGET, BadValue, FileConfig, MissingFor, Table, validate_file

if TYPE_CHECKING:
    from ..simulation import AscentProblem

__all__ = [
    "AscentFileConfig",
    "build_ascent_problem",
    "build_ascent_target",
    "build_staging_constraints",
    "load_ascent_config",
    "parse_ascent_config",
    "stage_isp_s",
    "stage_structural_ratios",
]


class StageConfig(Table):
    """One ``[[stages]]`` entry (first stage first)."""

    name: str | None = None
    isp_s: float | None = Field(None, gt=0)
    propellant: Literal[PROPELLANT_NAMES] | None = None  # Table 3.1 preset for isp_s
    structural_ratio: float | None = Field(None, gt=0, lt=1)
    thrust_N: float | None = Field(None, gt=0)
    propellant_kg: float | None = Field(None, gt=0)
    dry_mass_kg: float | None = Field(None, gt=0)
    reference_area_m2: float = Field(10.0, gt=0)
    coast_s: float = Field(0.0, ge=0)
    limit: Literal["none", "throttle", "shutdown"] = "none"
    max_acceleration_g: float | None = Field(None, gt=0)
    shutdown_thrust_fraction: float = Field(0.8, gt=0, le=1)
    # Design limits of the staging command (thrust-to-weight at this stage's ignition,
    # this stage's gross mass); the ascent command does not read them.
    min_thrust_to_weight: float | None = Field(None, gt=0)
    max_thrust_to_weight: float | None = Field(None, gt=0)
    min_gross_mass_kg: float | None = Field(None, gt=0)
    max_gross_mass_kg: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _consistent(self):
        if self.isp_s is None and self.propellant is None:
            raise MissingFor("isp_s", "every stage (or give propellant = one of Table 3.1's presets)")
        if self.isp_s is not None and self.propellant is not None:
            raise BadValue("propellant", "isp_s or propellant, not both")
        if self.limit != "none" and self.max_acceleration_g is None:
            raise MissingFor("max_acceleration_g", f"limit '{self.limit}'")
        if (self.propellant_kg is None) != (self.dry_mass_kg is None):
            raise BadValue("dry_mass_kg", "both propellant_kg and dry_mass_kg, or neither")
        for low, high in (("min_thrust_to_weight", "max_thrust_to_weight"), ("min_gross_mass_kg", "max_gross_mass_kg")):
            lo, hi = getattr(self, low), getattr(self, high)
            if lo is not None and hi is not None and lo > hi:
                raise BadValue(low, f"{low} <= {high}")
        return self

    @property
    def isp(self) -> float:
        from ..theory import PROPELLANTS

        return self.isp_s if self.isp_s is not None else PROPELLANTS[self.propellant].isp_s

    @property
    def beta(self) -> float | None:
        """β = dry/(dry + propellant) from the masses, else ``structural_ratio``."""
        if self.structural_ratio is not None:
            return self.structural_ratio
        if self.propellant_kg is not None:
            return self.dry_mass_kg / (self.dry_mass_kg + self.propellant_kg)
        return None


class StagingTable(Table):
    delta_v_mps: float = Field(gt=0)
    payload_kg: float | None = Field(None, gt=0)
    methods: list[Literal["lagrange", "closed_form", "gradient"]] = Field(
        default=["lagrange", "closed_form", "gradient"], min_length=1
    )
    optimiser: Literal["lbfgs", "adam"] = "lbfgs"
    penalty_weight: float = Field(100.0, gt=0)
    outer_iterations: int = Field(24, gt=0, le=MAX_ITERATIONS)
    inner_iterations: int = Field(200, gt=0, le=MAX_ITERATIONS)
    learning_rate: float = Field(0.05, gt=0)


class AscentTable(Table):
    payload_kg: float = Field(gt=0)
    cutoff: Literal["burnout", "orbit"] = "burnout"


class LaunchTable(Table):
    altitude_m: float = 0.0
    latitude_deg: float = Field(0.0, gt=-90, lt=90)
    longitude_deg: float = 0.0
    azimuth_deg: float = 90.0
    speed_mps: float = Field(0.0, ge=0)
    flight_path_deg: float = Field(90.0, gt=0, le=90)


class PitchTable(Table):
    time_s: list[float] = Field(min_length=2, max_length=2)
    thrust_angle_deg: list[float] = Field(min_length=1)
    lower_deg: float = -45.0
    upper_deg: float = 45.0

    @model_validator(mode="after")
    def _span(self):
        if self.time_s[1] <= self.time_s[0]:
            raise BadValue("time_s", "[first, last] node times with last > first")
        if self.lower_deg > self.upper_deg:
            raise BadValue("lower_deg", "lower_deg <= upper_deg")
        # One full turn at most: the library refuses larger angles as likely unit mistakes.
        for name in ("thrust_angle_deg", "lower_deg", "upper_deg"):
            value = getattr(self, name)
            if any(abs(x) > 360.0 and math.isfinite(x) for x in (value if isinstance(value, list) else [value])):
                raise BadValue(name, f"angles in degrees within [-360, 360] (got {value})")
        return self


class GuidanceTable(Table):
    vertical_rise_s: float = Field(0.0, ge=0)
    kick_deg: float = Field(0.0, ge=0, lt=90)
    pitch: PitchTable | None = None


class TargetTable(Table):
    altitude_m: float = Field(gt=0)
    flight_path_deg: float = 0.0
    optimise: bool = False
    free: list[Literal["kick", "pitch", "coast"]] = Field(default=["kick", "pitch"], min_length=1)
    method: Literal["levenberg_marquardt", "lbfgs", "adam"] = "levenberg_marquardt"
    outer_iterations: int = Field(8, gt=0, le=MAX_ITERATIONS)
    inner_iterations: int = Field(40, gt=0, le=MAX_ITERATIONS)
    penalty_weight: float = Field(10.0, gt=0)
    learning_rate: float = Field(0.02, gt=0)
    dynamic_pressure_weight: float = Field(1.0, ge=0)
    acceleration_weight: float = Field(1.0, ge=0)


class AscentSimulationTable(Table):
    rtol: float = Field(1e-9, gt=0, lt=1)
    atol: float = Field(1e-9, gt=0)
    max_steps: int = Field(20_000, gt=0, le=MAX_STEP_BUDGET)
    points_per_segment: int = Field(100, ge=2, le=100_000)


class AscentConstraintsTable(Table):
    max_dynamic_pressure_Pa: float | None = Field(None, gt=0)
    max_acceleration_g: float | None = Field(None, gt=0)


class AscentVehicleTable(Table):
    """``[vehicle]`` of an ascent config: its aerodynamics only (the stages hold the
    masses, areas and engines)."""

    aero: AeroConfig = AeroConfig(model="constant", drag_coefficient=0.3)


#: The former spelling of ``[vehicle.aero]`` in an ascent config, still read.
DEPRECATED_AERO_KEY = "aero"


class AscentFileConfig(FileConfig):
    """A chapter-3 config (``staging`` and ``ascent``)."""

    planet: PlanetConfig = PlanetConfig()
    atmosphere: AtmosphereConfig = AtmosphereConfig()
    dynamics: DynamicsConfig = DynamicsConfig(model="nonrotating")
    vehicle: AscentVehicleTable = AscentVehicleTable()
    launch: LaunchTable = LaunchTable()
    guidance: GuidanceTable = GuidanceTable()
    ascent: AscentTable | None = None
    target: TargetTable | None = None
    simulation: AscentSimulationTable = AscentSimulationTable()
    constraints: AscentConstraintsTable = AscentConstraintsTable()
    staging: StagingTable | None = None
    stages: list[StageConfig] = Field(min_length=1)
    notes: Any | None = None  # free text: data sources, uncertainty

    @property
    def aero(self) -> AeroConfig:
        """``[vehicle.aero]``: the launcher's aerodynamics."""
        return self.vehicle.aero


def parse_ascent_config(data: dict, source: str = "<memory>") -> AscentFileConfig:
    """Validate a chapter-3 config dict; raises :class:`ConfigError`.

    The aerodynamics are ``[vehicle.aero]``, as in an entry config; a top-level ``[aero]``
    (the former spelling) is moved there, with a one-line notice on stderr."""
    data = _canonical_aero(data, source)
    data = expand_atmosphere_file(expand_table_files(data, source, (("vehicle", "aero"),)), source)
    return validate_file(AscentFileConfig, data, source)


def _canonical_aero(data: dict, source: str) -> dict:
    """``data`` with a top-level ``[aero]`` moved to ``[vehicle.aero]`` (a copy)."""
    if not isinstance(data, dict) or DEPRECATED_AERO_KEY not in data:
        return data
    vehicle = data.get("vehicle", {})
    if not isinstance(vehicle, dict):
        return data  # the schema reports the wrong type of [vehicle]
    if "aero" in vehicle:
        raise ConfigError(source, DEPRECATED_AERO_KEY,
                          "the aerodynamics once, as [vehicle.aero] ([aero] is its deprecated spelling), not both")
    print(f"{source}: key 'aero': deprecated spelling of [vehicle.aero] (as in entry configs); read as [vehicle.aero]",
          file=sys.stderr)
    out = {k: v for k, v in data.items() if k != DEPRECATED_AERO_KEY}
    out["vehicle"] = {**vehicle, "aero": data[DEPRECATED_AERO_KEY]}
    return out


def load_ascent_config(path: str | Path) -> AscentFileConfig:
    """Read and validate a chapter-3 TOML config; raises :class:`ConfigError`."""
    return parse_ascent_config(read_toml(path), source=str(path))


def stage_isp_s(cfg: AscentFileConfig) -> list[float]:
    return [s.isp for s in cfg.stages]


def stage_structural_ratios(cfg: AscentFileConfig) -> list[float]:
    """β_i of every stage; raises :class:`ConfigError` naming the first stage without one."""
    betas = []
    for i, s in enumerate(cfg.stages):
        if s.beta is None:
            raise ConfigError(cfg.source, f"stages[{i}].structural_ratio", "missing; give it or propellant_kg and dry_mass_kg")
        betas.append(s.beta)
    return betas


_STAGING_LIMITS = ("min_thrust_to_weight", "max_thrust_to_weight", "min_gross_mass_kg", "max_gross_mass_kg")


def require_staging(cfg: AscentFileConfig):
    """The ``[staging]`` table, checked for the ``staging`` command."""
    if cfg.staging is None:
        raise ConfigError(cfg.source, "staging", "missing table [staging] with delta_v_mps (and payload_kg)")
    stage_structural_ratios(cfg)
    for i, s in enumerate(cfg.stages):
        given = [key for key in _STAGING_LIMITS if getattr(s, key) is not None]
        if given and cfg.staging.payload_kg is None:
            raise ConfigError(cfg.source, "staging.payload_kg",
                              f"missing; required by stages[{i}].{given[0]} (limits are in kg and newtons)")
        if (s.min_thrust_to_weight is not None or s.max_thrust_to_weight is not None) and s.thrust_N is None:
            raise ConfigError(cfg.source, f"stages[{i}].thrust_N", "missing; required by a thrust-to-weight limit of the stage")
    return cfg.staging


def build_staging_constraints(cfg: AscentFileConfig):
    """The :class:`~edla_jax.theory.StagingConstraints` of the stages' limits (None without any)."""
    table = require_staging(cfg)
    stages = cfg.stages
    if not any(getattr(s, key) is not None for s in stages for key in _STAGING_LIMITS):
        return None
    from ..theory import StagingConstraints

    def column(key, absent):
        return [getattr(s, key) if getattr(s, key) is not None else absent for s in stages]

    return StagingConstraints(
        table.payload_kg, n_stages=len(stages), thrust_N=column("thrust_N", 1.0),
        min_thrust_to_weight=column("min_thrust_to_weight", 0.0), max_thrust_to_weight=column("max_thrust_to_weight", math.inf),
        min_stage_mass_kg=column("min_gross_mass_kg", 0.0), max_stage_mass_kg=column("max_gross_mass_kg", math.inf),
    )


def _require_ascent(cfg: AscentFileConfig) -> None:
    if cfg.ascent is None:
        raise ConfigError(cfg.source, "ascent", "missing table [ascent] with payload_kg")
    for i, s in enumerate(cfg.stages):
        for key in ("thrust_N", "propellant_kg", "dry_mass_kg"):
            if getattr(s, key) is None:
                raise ConfigError(cfg.source, f"stages[{i}].{key}", "missing; required by the ascent command")
    launch, guidance = cfg.launch, cfg.guidance
    if launch.speed_mps == 0.0 and guidance.vertical_rise_s == 0.0:
        raise ConfigError(
            cfg.source, "guidance.vertical_rise_s",
            "a vertical rise > 0 when launch.speed_mps = 0 (the flight-path equation is singular at rest, section 3.3)",
        )
    if cfg.target is not None and cfg.target.optimise and cfg.ascent.cutoff != "orbit":
        raise ConfigError(cfg.source, "ascent.cutoff", "'orbit' when target.optimise = true")
    if cfg.target is not None and "pitch" in cfg.target.free and cfg.target.optimise and guidance.pitch is None:
        raise ConfigError(cfg.source, "guidance.pitch", "a pitch program table when target.free contains 'pitch'")
    if cfg.dynamics.model == "free_flight":
        raise ConfigError(cfg.source, "dynamics.model", "a powered model ('nonrotating', 'rotating', 'equatorial' or 'flat')")


def build_ascent_problem(cfg: AscentFileConfig) -> AscentProblem:
    """The :class:`~edla_jax.simulation.AscentProblem` a config describes."""
    _require_ascent(cfg)
    import jax.numpy as jnp

    from ..simulation import AscentProblem, AscentSettings, Guidance, Schedule, Stage

    planet = build_planet(cfg)
    stages = tuple(
        Stage(
            thrust_N=s.thrust_N, isp_s=s.isp, propellant_kg=s.propellant_kg, dry_mass_kg=s.dry_mass_kg,
            reference_area_m2=s.reference_area_m2, coast_s=s.coast_s,
            max_acceleration_g=s.max_acceleration_g if s.max_acceleration_g is not None else math.inf,
            shutdown_thrust_fraction=s.shutdown_thrust_fraction, limit_mode=s.limit,
        )
        for s in cfg.stages
    )
    g = cfg.guidance
    if g.pitch is not None:
        pitch = Schedule(
            values_rad=[math.radians(x) for x in g.pitch.thrust_angle_deg], start=g.pitch.time_s[0], end=g.pitch.time_s[1],
            lower_rad=math.radians(g.pitch.lower_deg), upper_rad=math.radians(g.pitch.upper_deg),
        )
    else:
        pitch = Schedule(0.0)
    guidance = Guidance(vertical_rise_s=g.vertical_rise_s, kick_rad=math.radians(g.kick_deg), pitch=pitch)
    launch = cfg.launch
    initial = jnp.array([
        launch.altitude_m, math.radians(launch.longitude_deg), math.radians(launch.latitude_deg),
        launch.speed_mps, math.radians(launch.flight_path_deg), math.radians(launch.azimuth_deg), 0.0,
    ])
    c, s = cfg.constraints, cfg.simulation
    settings = AscentSettings(
        dynamics=cfg.dynamics.model, rtol=s.rtol, atol=s.atol, max_steps=s.max_steps,
        points_per_segment=s.points_per_segment, cutoff=cfg.ascent.cutoff,
        max_dynamic_pressure_Pa=c.max_dynamic_pressure_Pa if c.max_dynamic_pressure_Pa is not None else math.inf,
        max_acceleration_g=c.max_acceleration_g if c.max_acceleration_g is not None else math.inf,
    )
    return AscentProblem(
        planet=planet, atmosphere=build_atmosphere(cfg, planet), aero=aero_of(cfg.aero), stages=stages,
        payload_kg=jnp.asarray(cfg.ascent.payload_kg, float), guidance=guidance, initial_state=initial, settings=settings,
    )


def build_ascent_target(cfg: AscentFileConfig):
    """The :class:`~edla_jax.optimise.AscentTarget` of ``[target]`` (None without one)."""
    t = cfg.target
    if t is None:
        return None
    import jax.numpy as jnp

    from ..optimise import AscentTarget

    return AscentTarget(
        altitude_m=jnp.asarray(t.altitude_m, float), flight_path_rad=jnp.asarray(math.radians(t.flight_path_deg), float),
        dynamic_pressure_weight=t.dynamic_pressure_weight, acceleration_weight=t.acceleration_weight,
    )
