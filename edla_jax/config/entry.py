"""The entry config: its tables, and the :class:`~edla_jax.simulation.EntryProblem` it describes.

A config is parsed with :mod:`tomllib` and validated by pydantic models that forbid
unknown keys, so a misspelt key, a wrong type, a value out of range or an unknown model
name is caught before anything runs. Every failure is raised as :class:`ConfigError`,
whose message is one line naming the file, the dotted key and what was expected; the CLI
prints it and exits with status 2.

Units are in the key names: angles in degrees in the file, radians in the objects built.
The tables of the later commands (``[objective]``, ``[dispersion]``, ...) are carried as
dicts by :class:`Config` and validated by their own modules of this package.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Optional

from pydantic import Field, model_validator

from ..names import PLANET_PRESETS, TABLE_INTERPOLATIONS
from .errors import ConfigError
from .files import read_toml
from .table_files import MAX_TABLE_FILE_ROWS, expand_atmosphere_file, expand_table_files, expand_wind_file
from .schema import MAX_STEP_BUDGET, BadValue, FileConfig, MissingFor, Table, validate_file

if TYPE_CHECKING:
    from ..models import Vehicle, WindProfile
    from ..simulation import ControlSchedules, EntryProblem, Schedule, Termination

# The schemas and checks import nothing numeric (no JAX for a bad config); builders import theirs.

__all__ = [
    "MAX_SAVED_POINTS",
    "AeroConfig",
    "AtmosphereConfig",
    "Config",
    "DynamicsConfig",
    "PlanetConfig",
    "aero_of",
    "build_aero",
    "build_atmosphere",
    "build_controls",
    "build_heating",
    "build_initial_state",
    "build_planet",
    "build_problem",
    "build_termination",
    "build_vehicle",
    "build_wind",
    "require_simple_environment",
    "initial_altitude_m",
    "load_config",
    "parse_config",
    "resolved",
]

# The saved grid is allocated for the whole of max_time_s: bound it so that a typo in
# save_dt_s cannot ask for gigabytes (10^6 points x 8 states x 8 bytes = 64 MB).
MAX_SAVED_POINTS = 1_000_000
# An atmosphere table's rows: the interpolation costs a search per evaluation and the
# table sits in every compiled program; 10^5 rows is far finer than any profile.
MAX_ATMOSPHERE_TABLE_ROWS = MAX_TABLE_FILE_ROWS


class PlanetConfig(Table):
    preset: Literal["earth", "mars", "moon", "earth_wgs84", "mars_iau"] = "earth"
    radius_m: Optional[float] = Field(None, gt=0)
    mu_m3_s2: Optional[float] = Field(None, gt=0)
    g0_mps2: Optional[float] = Field(None, gt=0)
    omega_rad_s: Optional[float] = None
    # Bounds far outside any planet's (Earth 1.08e-3, Mars 1.96e-3, Jupiter 1.5e-2; the
    # flattening of Saturn 0.098): a larger value is a typo.
    j2: Optional[float] = Field(None, ge=0, le=0.1)
    flattening: Optional[float] = Field(None, ge=0, le=0.2)

    @model_validator(mode="after")
    def _one_gravity(self):
        if self.mu_m3_s2 is not None and self.g0_mps2 is not None:
            raise ValueError("give mu_m3_s2 or g0_mps2, not both")
        return self


class AtmosphereTableConfig(Table):
    altitude_m: list[float] = Field(min_length=2, max_length=MAX_ATMOSPHERE_TABLE_ROWS)
    density_kg_m3: list[float] = Field(min_length=2, max_length=MAX_ATMOSPHERE_TABLE_ROWS)
    temperature_K: list[float] = Field(min_length=2, max_length=MAX_ATMOSPHERE_TABLE_ROWS)

    @model_validator(mode="after")
    def _consistent(self):
        n = len(self.altitude_m)
        for key in ("density_kg_m3", "temperature_K"):
            if len(getattr(self, key)) != n:
                raise BadValue(key, f"{n} values, one per altitude_m (got {len(getattr(self, key))})")
            if any(not v > 0 for v in getattr(self, key)):
                raise BadValue(key, "values > 0")
        if any(b <= a for a, b in zip(self.altitude_m, self.altitude_m[1:])):
            raise BadValue("altitude_m", "strictly increasing altitudes")
        return self


class AtmosphereConfig(Table):
    model: Literal["ussa1976", "exponential", "isothermal", "mars_exponential", "table", "none"] = "ussa1976"
    rho0_kg_m3: Optional[float] = Field(None, gt=0)
    scale_height_m: Optional[float] = Field(None, gt=0)
    temperature_K: Optional[float] = Field(None, gt=0)
    gas_constant_J_kgK: Optional[float] = Field(None, gt=0)
    heat_capacity_ratio: Optional[float] = Field(None, gt=1)
    density_scale: float = Field(1.0, gt=0)
    table: Optional[AtmosphereTableConfig] = None
    # A CSV file (relative to the config) the table was read from (edla_jax.config.table_files).
    file: Optional[str] = None

    @model_validator(mode="after")
    def _required(self):
        needs = {"exponential": ("rho0_kg_m3", "scale_height_m"), "isothermal": ("rho0_kg_m3", "temperature_K"),
                 "table": ("table", "gas_constant_J_kgK", "heat_capacity_ratio")}
        for key in needs.get(self.model, ()):
            if getattr(self, key) is None:
                raise MissingFor(key, f"model '{self.model}'")
        return self


class DynamicsConfig(Table):
    model: Literal["rotating", "free_flight", "nonrotating", "equatorial", "flat"] = "rotating"


class AeroConfig(Table):
    model: Literal["constant", "polynomial", "table"] = "constant"
    lift_coefficient: Optional[float] = None
    drag_coefficient: Optional[float] = Field(None, ge=0)
    lift_coefficients: Optional[list[float]] = Field(None, min_length=1)
    drag_coefficients: Optional[list[float]] = Field(None, min_length=1)
    alpha_deg: Optional[list[float]] = Field(None, min_length=1)
    mach: Optional[list[float]] = Field(None, min_length=1)
    lift: Optional[list[list[float]]] = None
    drag: Optional[list[list[float]]] = None
    interpolation: Literal[TABLE_INTERPOLATIONS] = "pchip"  # type: ignore[valid-type]
    # A CSV file (relative to the config) the table was read from (edla_jax.config.table_files).
    file: Optional[str] = None

    @model_validator(mode="after")
    def _required(self):
        needs = {
            "constant": ("drag_coefficient",),
            "polynomial": ("lift_coefficients", "drag_coefficients"),
            "table": ("alpha_deg", "mach", "drag"),
        }
        for key in needs[self.model]:
            if getattr(self, key) is None:
                raise MissingFor(key, f"model '{self.model}'")
        if self.model == "table":
            shape = (len(self.alpha_deg), len(self.mach))
            for key in ("lift", "drag"):
                table = getattr(self, key)
                if table is not None and (len(table) != shape[0] or any(len(row) != shape[1] for row in table)):
                    raise BadValue(key, f"a table of {shape[0]} rows (alpha_deg) by {shape[1]} columns (mach)")
            for key in ("alpha_deg", "mach"):
                values = getattr(self, key)
                if any(b <= a for a, b in zip(values, values[1:])):
                    raise BadValue(key, "strictly increasing breakpoints")
        return self


class HeatingConfig(Table):
    model: Literal["sutton_graves", "chapman", "polynomial_alpha", "none"] = "sutton_graves"
    k: Optional[float] = Field(None, gt=0)
    K: Optional[float] = Field(None, gt=0)
    n: float = 0.5
    m: float = 3.0
    rho_ref_kg_m3: float = Field(1.225, gt=0)
    alpha_coefficients: list[float] = Field(
        default=[1.0672181, -0.19213774e-1, 0.21286289e-3, -0.10117249e-5], min_length=1
    )

    @model_validator(mode="after")
    def _required(self):
        if self.model == "chapman" and self.K is None:
            raise MissingFor("K", "model 'chapman'")
        return self


class PropulsionConfig(Table):
    thrust_N: float = Field(0.0, ge=0)
    isp_s: float = Field(300.0, gt=0)
    thrust_angle_deg: float = 0.0


class VehicleConfig(Table):
    mass_kg: float = Field(gt=0)
    reference_area_m2: float = Field(gt=0)
    nose_radius_m: Optional[float] = Field(None, gt=0)
    aero: AeroConfig
    heating: HeatingConfig = HeatingConfig()
    propulsion: PropulsionConfig = PropulsionConfig()

    @model_validator(mode="after")
    def _nose(self):
        if self.heating.model in ("sutton_graves", "chapman") and self.nose_radius_m is None:
            raise MissingFor("nose_radius_m", f"heating model '{self.heating.model}'")
        return self


class InitialConfig(Table):
    altitude_m: Optional[float] = None
    radius_m: Optional[float] = Field(None, gt=0)
    longitude_deg: float = 0.0
    latitude_deg: float = Field(0.0, gt=-90, lt=90)
    speed_mps: float = Field(gt=0)
    flight_path_deg: float = Field(gt=-90, lt=90)
    heading_deg: float = 90.0
    mass_kg: Optional[float] = Field(None, gt=0)
    frame: Literal["relative", "inertial"] = "relative"
    coordinates: Literal["geodetic", "geocentric"] = "geodetic"

    @model_validator(mode="after")
    def _position(self):
        if (self.altitude_m is None) == (self.radius_m is None):
            raise BadValue("altitude_m", "exactly one of altitude_m or radius_m")
        return self


class ScheduleConfig(Table):
    values: list[float] = Field(min_length=1)
    lower: float = -180.0
    upper: float = 180.0
    optimise: bool = False

    @model_validator(mode="after")
    def _bounds(self):
        if self.lower > self.upper:
            raise BadValue("lower", f"lower <= upper (got lower {self.lower} > upper {self.upper})")
        # One full turn is the widest a bank or angle of attack needs (the library
        # refuses larger angles as likely unit mistakes).
        for name in ("values", "lower", "upper"):
            value = getattr(self, name)
            if any(abs(x) > 360.0 and math.isfinite(x) for x in (value if isinstance(value, list) else [value])):
                raise BadValue(name, f"angles in degrees within [-360, 360] (got {value})")
        return self


class ControlsConfig(Table):
    independent: Literal["time", "energy", "speed"] = "time"
    span: Optional[list[float]] = Field(None, min_length=2, max_length=2)
    bank_deg: ScheduleConfig = ScheduleConfig(values=[0.0])
    alpha_deg: ScheduleConfig = ScheduleConfig(values=[0.0], lower=-90.0, upper=90.0)
    interpolation: Literal["linear", "cubic"] = "linear"
    optimise_final_time: bool = False

    @model_validator(mode="after")
    def _span(self):
        if self.span is not None and self.span[0] == self.span[1]:
            raise BadValue("span", "two different values [first, last]")
        if self.optimise_final_time and self.independent != "time":
            raise BadValue("optimise_final_time", "true only with independent = \"time\" (span [0, t_f])")
        if self.optimise_final_time and self.span is not None and (self.span[0] != 0.0 or self.span[1] <= 0.0):
            raise BadValue("span", "[0.0, t_f] with t_f > 0 when optimise_final_time = true")
        multi = len(self.bank_deg.values) > 1 or len(self.alpha_deg.values) > 1
        if multi and self.span is None and self.independent != "time":
            raise MissingFor("span", f"schedules with several nodes in '{self.independent}'")
        return self


class SimulationConfig(Table):
    rtol: float = Field(1e-8, gt=0, lt=1)
    atol: float = Field(1e-8, gt=0)
    save_dt_s: float = Field(1.0, gt=0)
    max_steps: int = Field(100_000, gt=0, le=MAX_STEP_BUDGET)


class WindConfig(Table):
    altitude_m: list[float] = Field(min_length=1, max_length=MAX_TABLE_FILE_ROWS)
    east_mps: list[float] = Field(min_length=1, max_length=MAX_TABLE_FILE_ROWS)
    north_mps: list[float] = Field(min_length=1, max_length=MAX_TABLE_FILE_ROWS)
    # A CSV file (relative to the config) the table was read from (edla_jax.config.table_files).
    file: Optional[str] = None

    @model_validator(mode="after")
    def _consistent(self):
        n = len(self.altitude_m)
        for key in ("east_mps", "north_mps"):
            if len(getattr(self, key)) != n:
                raise BadValue(key, f"a list as long as altitude_m ({n} values), got {len(getattr(self, key))}")
        if any(b <= a for a, b in zip(self.altitude_m, self.altitude_m[1:])):
            raise BadValue("altitude_m", "strictly increasing altitudes")
        values = self.altitude_m + self.east_mps + self.north_mps
        if not all(math.isfinite(x) for x in values):
            raise BadValue("altitude_m" if not all(math.isfinite(x) for x in self.altitude_m) else "east_mps",
                           "finite numbers")
        return self


class TerminationConfig(Table):
    altitude_m: float = 0.0
    speed_mps: float = Field(0.0, ge=0)
    max_time_s: float = Field(4000.0, gt=0)
    skip_altitude_m: Optional[float] = None


class Config(FileConfig):
    """A validated config. Tables of the later commands (objective, constraints,
    optimiser, dispersion, robust, tuning, batch, staging, stages) are carried through
    unread by ``simulate``; ``guidance`` is read by ``simulate`` and ``dispersion``
    (:mod:`edla_jax.config.guidance`), ``phases`` and ``parachutes`` by ``simulate``
    (:mod:`edla_jax.config.phases`)."""

    planet: PlanetConfig = PlanetConfig()
    atmosphere: AtmosphereConfig = AtmosphereConfig()
    dynamics: DynamicsConfig = DynamicsConfig()
    vehicle: VehicleConfig
    initial: InitialConfig
    controls: ControlsConfig = ControlsConfig()
    simulation: SimulationConfig = SimulationConfig()
    termination: TerminationConfig = TerminationConfig()
    objective: Optional[dict[str, Any]] = None
    constraints: Optional[dict[str, Any]] = None
    optimiser: Optional[dict[str, Any]] = None
    dispersion: Optional[dict[str, Any]] = None
    guidance: Optional[dict[str, Any]] = None
    robust: Optional[dict[str, Any]] = None
    tuning: Optional[dict[str, Any]] = None
    batch: Optional[dict[str, Any]] = None
    staging: Optional[dict[str, Any]] = None
    stages: Optional[list[dict[str, Any]]] = None
    phases: Optional[list[dict[str, Any]]] = None
    parachutes: Optional[list[dict[str, Any]]] = None
    wind: Optional[WindConfig] = None


def parse_config(data: dict, source: str = "<memory>") -> Config:
    """Validate a config already parsed into a dict; raises :class:`ConfigError`."""
    data = expand_wind_file(expand_atmosphere_file(expand_table_files(data, source, (("vehicle", "aero"),)), source), source)
    cfg = validate_file(Config, data, source)
    # Cross-table checks.
    t = cfg.termination
    h0 = initial_altitude_m(cfg)
    if not math.isfinite(h0):
        raise ConfigError(source, "initial.altitude_m", "expected a finite altitude")
    if t.skip_altitude_m is not None and t.skip_altitude_m <= h0:
        raise ConfigError(source, "termination.skip_altitude_m", f"expected a value above the initial altitude {h0} m")
    n_saved = t.max_time_s / cfg.simulation.save_dt_s
    if n_saved > MAX_SAVED_POINTS:
        raise ConfigError(
            source, "simulation.save_dt_s",
            f"expected at most {MAX_SAVED_POINTS} saved points over termination.max_time_s = {t.max_time_s} s "
            f"(save_dt_s >= {t.max_time_s / MAX_SAVED_POINTS:g}), got {n_saved:.0f}",
        )
    if cfg.initial.radius_m is not None and cfg.initial.coordinates == "geodetic" and _oblate(cfg):
        raise ConfigError(source, "initial.radius_m", "initial.altitude_m (geodetic, above the ellipsoid) with a "
                          "planet that has a flattening, or initial.coordinates = \"geocentric\"")
    if cfg.dynamics.model == "free_flight" and cfg.vehicle.propulsion.thrust_N > 0.0:
        raise ConfigError(source, "dynamics.model", "'free_flight' (section 1.4.1) has no thrust: use 'rotating' with vehicle.propulsion.thrust_N > 0")
    # Terminal conditions fire on a downward crossing: one already met at the start
    # would never fire and the trajectory would fly through it.
    if t.altitude_m >= h0:
        raise ConfigError(source, "termination.altitude_m", f"expected a value below the initial altitude {h0} m")
    if t.speed_mps >= cfg.initial.speed_mps:
        raise ConfigError(source, "termination.speed_mps", f"expected a value below the initial speed {cfg.initial.speed_mps} m/s")
    return cfg


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML config file; raises :class:`ConfigError`."""
    return parse_config(read_toml(path), source=str(path))


# ---------------------------------------------------------------- building models

def _oblate(cfg: Config) -> bool:
    """Whether the config's planet has a flattening (as :attr:`~edla_jax.models.Planet.oblate`
    of :func:`build_planet`, without building it)."""
    p = cfg.planet
    flattening = p.flattening if p.flattening is not None else PLANET_PRESETS[p.preset].get("flattening", 0.0)
    return flattening != 0.0


def build_planet(cfg: Config):
    from ..models import planet_preset

    p = cfg.planet
    return planet_preset(p.preset, radius_m=p.radius_m, mu_m3_s2=p.mu_m3_s2, g0_mps2=p.g0_mps2, omega_rad_s=p.omega_rad_s,
                         j2=p.j2, flattening=p.flattening)


def build_atmosphere(cfg: Config, planet=None):
    from ..models import USSA1976, Exponential, Isothermal, TabulatedAtmosphere, Vacuum, mars_exponential

    a = cfg.atmosphere
    planet = build_planet(cfg) if planet is None else planet
    optional = {
        k: getattr(a, k) for k in ("temperature_K", "gas_constant_J_kgK", "heat_capacity_ratio") if getattr(a, k) is not None
    }
    if a.model == "ussa1976":
        return USSA1976(density_scale=a.density_scale)
    if a.model == "exponential":
        return Exponential(rho0_kg_m3=a.rho0_kg_m3 * a.density_scale, scale_height_m=a.scale_height_m, **optional)
    if a.model == "isothermal":
        return Isothermal(
            rho0_kg_m3=a.rho0_kg_m3 * a.density_scale, radius_m=planet.radius_m, g0_mps2=planet.g0_mps2, **optional
        )
    if a.model == "table":
        return TabulatedAtmosphere(
            altitude_m=a.table.altitude_m, density_kg_m3=[rho * a.density_scale for rho in a.table.density_kg_m3],
            temperature_K=a.table.temperature_K, gas_constant_J_kgK=a.gas_constant_J_kgK,
            heat_capacity_ratio=a.heat_capacity_ratio,
        )
    if a.model == "mars_exponential":
        base = mars_exponential()
        return Exponential(
            rho0_kg_m3=(a.rho0_kg_m3 or float(base.rho0_kg_m3)) * a.density_scale,
            scale_height_m=a.scale_height_m or float(base.scale_height_m),
            temperature_K=a.temperature_K or float(base.temperature_K),
            gas_constant_J_kgK=a.gas_constant_J_kgK or float(base.gas_constant_J_kgK),
            heat_capacity_ratio=a.heat_capacity_ratio or float(base.heat_capacity_ratio),
        )
    return Vacuum(**optional)


def build_aero(cfg: Config):
    return aero_of(cfg.vehicle.aero)


def aero_of(a: AeroConfig):
    """The aerodynamic model of an ``aero`` table."""
    from ..models import ConstantAero, PolynomialAero, TableAero

    if a.model == "constant":
        return ConstantAero(lift_coefficient=a.lift_coefficient or 0.0, drag_coefficient=a.drag_coefficient)
    if a.model == "polynomial":
        return PolynomialAero(lift_coefficients=a.lift_coefficients, drag_coefficients=a.drag_coefficients)
    lift = a.lift if a.lift is not None else [[0.0] * len(a.mach) for _ in a.alpha_deg]
    return TableAero(alpha_deg=a.alpha_deg, mach=a.mach, lift=lift, drag=a.drag, interpolation=a.interpolation)


def build_heating(cfg: Config):
    from ..models import SUTTON_GRAVES_K_EARTH, SUTTON_GRAVES_K_MARS, Chapman, NoHeating, PolynomialAlpha, SuttonGraves

    h, v = cfg.vehicle.heating, cfg.vehicle
    if h.model == "sutton_graves":
        default_k = SUTTON_GRAVES_K_MARS if cfg.planet.preset == "mars" else SUTTON_GRAVES_K_EARTH
        return SuttonGraves(k=h.k or default_k, nose_radius_m=v.nose_radius_m)
    if h.model == "chapman":
        return Chapman(K=h.K, n=h.n, m=h.m, nose_radius_m=v.nose_radius_m, rho_ref_kg_m3=h.rho_ref_kg_m3)
    if h.model == "polynomial_alpha":
        return PolynomialAlpha(alpha_coefficients=tuple(h.alpha_coefficients))
    return NoHeating()


def build_vehicle(cfg: Config) -> Vehicle:
    from ..models import Propulsion, Vehicle

    v = cfg.vehicle
    engine = Propulsion(
        thrust_N=v.propulsion.thrust_N, isp_s=v.propulsion.isp_s, thrust_angle_rad=math.radians(v.propulsion.thrust_angle_deg)
    )
    return Vehicle(v.mass_kg, v.reference_area_m2, build_aero(cfg), build_heating(cfg), engine)


def _schedule(s: ScheduleConfig, independent: str, span: tuple[float, float], interpolation: str = "linear") -> Schedule:
    from ..simulation import Schedule

    return Schedule(
        values_rad=[math.radians(x) for x in s.values],
        start=span[0],
        end=span[1],
        lower_rad=math.radians(s.lower),
        upper_rad=math.radians(s.upper),
        independent=independent,
        interpolation=interpolation,
    )


def build_controls(cfg: Config) -> ControlSchedules:
    from ..simulation import ControlSchedules

    c = cfg.controls
    span = tuple(c.span) if c.span is not None else (0.0, cfg.termination.max_time_s)
    return ControlSchedules(
        alpha=_schedule(c.alpha_deg, c.independent, span, c.interpolation),
        bank=_schedule(c.bank_deg, c.independent, span, c.interpolation),
    )


def initial_altitude_m(cfg: Config) -> float:
    i = cfg.initial
    if i.altitude_m is not None:
        return i.altitude_m
    radius = cfg.planet.radius_m or PLANET_PRESETS[cfg.planet.preset]["radius_m"]
    return i.radius_m - radius


def build_initial_state(cfg: Config, planet=None):
    """The initial state ``[h, lon, lat, v, gamma, psi, m]`` (SI, relative velocity)."""
    import jax.numpy as jnp

    from ..dynamics import inertial_to_relative
    from ..simulation.jit_entry import jitted

    planet = build_planet(cfg) if planet is None else planet
    i = cfg.initial
    h, lat = initial_altitude_m(cfg), math.radians(i.latitude_deg)
    v, gamma, psi = i.speed_mps, math.radians(i.flight_path_deg), math.radians(i.heading_deg)
    if planet.oblate and i.coordinates == "geodetic":
        h, lat, gamma, psi = _geocentric_start(planet, h, lat, gamma, psi)
    if i.frame == "inertial":  # one compiled program, not each operation compiled on its own
        v, gamma, psi = map(float, jitted(inertial_to_relative)(v, gamma, psi, float(planet.radius_m) + h, lat,
                                                                 planet.omega_rad_s))
    mass = i.mass_kg if i.mass_kg is not None else cfg.vehicle.mass_kg
    return jnp.array([float(x) for x in (h, math.radians(i.longitude_deg), lat, v, gamma, psi, mass)])


def build_wind(cfg: Config) -> WindProfile | None:
    """The ``[wind]`` profile (None without one)."""
    from ..models import WindProfile

    w = cfg.wind
    return None if w is None else WindProfile(altitude_m=w.altitude_m, east_mps=w.east_mps, north_mps=w.north_mps)


def require_simple_environment(cfg: Config, command: str, winds: bool = False) -> None:
    """Raise :class:`ConfigError` if the config has a ``[wind]`` (unless ``winds``:
    ``command`` flies them) or an oblate planet's ellipsoid that ``command`` cannot fly."""
    if cfg.wind is not None and not winds:
        raise ConfigError(cfg.source, "wind", f"no [wind] table for {command}: winds are flown by simulate "
                          "(with or without [[phases]]) and an unguided dispersion only")
    if _oblate(cfg):
        raise ConfigError(cfg.source, "planet.flattening", f"a spherical planet (flattening 0) for {command}: "
                          "geodetic altitudes are flown by simulate (with or without [[phases]]) only")


def _geocentric_start(planet, h_geodetic, lat_geodetic, gamma, psi):
    """The state's altitude and geocentric latitude of a geodetic position, and the
    flight-path angle and heading of a velocity given in the geodetic local frame (the
    ellipsoid's normal for up) on the geocentric one."""
    from ..models.ellipsoid import geocentric_from_geodetic

    r, lat_c = (float(x) for x in geocentric_from_geodetic(lat_geodetic, h_geodetic, planet.radius_m, planet.flattening))
    tilt = lat_geodetic - lat_c  # the geodetic up leans this far north of the geocentric up
    east, north, up = math.cos(gamma) * math.sin(psi), math.cos(gamma) * math.cos(psi), math.sin(gamma)
    north_c = north * math.cos(tilt) + up * math.sin(tilt)
    up_c = -north * math.sin(tilt) + up * math.cos(tilt)
    return r - float(planet.radius_m), lat_c, math.asin(max(-1.0, min(1.0, up_c))), math.atan2(east, north_c)


def build_termination(cfg: Config) -> Termination:
    from ..simulation import Termination

    t = cfg.termination
    skip = t.skip_altitude_m
    if skip is None:
        # Unpowered: leaving 10 km above the entry altitude while climbing is a skip-out.
        # Powered flight climbs by design, so the skip event is off unless asked for.
        skip = initial_altitude_m(cfg) + 10_000.0 if cfg.vehicle.propulsion.thrust_N == 0.0 else math.inf
    return Termination(altitude_m=t.altitude_m, speed_mps=t.speed_mps, skip_altitude_m=skip, max_time_s=t.max_time_s)


def build_problem(cfg: Config) -> EntryProblem:
    """The :class:`EntryProblem` a config describes."""
    from ..simulation import EntryProblem, SolverSettings

    planet = build_planet(cfg)
    s = cfg.simulation
    settings = SolverSettings(
        dynamics=cfg.dynamics.model, rtol=s.rtol, atol=s.atol, save_dt_s=s.save_dt_s, max_steps=s.max_steps
    )
    return EntryProblem(
        planet=planet,
        atmosphere=build_atmosphere(cfg, planet),
        vehicle=build_vehicle(cfg),
        controls=build_controls(cfg),
        initial_state=build_initial_state(cfg, planet),
        termination=build_termination(cfg),
        settings=settings,
        wind=build_wind(cfg),
    )


def resolved(cfg: Config) -> dict:
    """The config as run, every default filled in (for ``summary.json``), including the
    values ``build_problem`` derives: the planet's constants, the heating constant, the
    controls span, the initial altitude and mass, and the skip-out altitude (``None``
    where the skip-out event is off)."""
    out = cfg.model_dump()
    planet = build_planet(cfg)
    out["planet"].update(
        radius_m=float(planet.radius_m), mu_m3_s2=float(planet.mu_m3_s2),
        omega_rad_s=float(planet.omega_rad_s), g0_mps2=float(planet.g0_mps2), j2=float(planet.j2),
        flattening=planet.flattening,
    )
    heat = build_heating(cfg)
    if cfg.vehicle.heating.model == "sutton_graves":
        out["vehicle"]["heating"]["k"] = float(heat.k)
    controls = cfg.controls
    out["controls"]["span"] = list(controls.span) if controls.span is not None else [0.0, cfg.termination.max_time_s]
    out["initial"]["altitude_m"] = initial_altitude_m(cfg)
    out["initial"]["mass_kg"] = cfg.initial.mass_kg if cfg.initial.mass_kg is not None else cfg.vehicle.mass_kg
    skip = float(build_termination(cfg).skip_altitude_m)
    out["termination"]["skip_altitude_m"] = skip if math.isfinite(skip) else None
    return out
