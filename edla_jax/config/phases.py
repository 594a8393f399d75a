"""The ``[[phases]]`` and ``[[parachutes]]`` tables of an entry config: the flight to the
ground (:class:`~edla_jax.simulation.PhasedProblem`).

The config's own vehicle, controls and initial state are phase 0 (the entry); each
``[[phases]]`` entry is the next phase, begun by its trigger, with what it drops and what
it flies (aerodynamics and reference area default to the phase before). Each
``[[parachutes]]`` entry names the phase it opens with and, optionally, the phase that
releases it. The ground is ``termination.altitude_m`` (the terrain altitude).

Errors are one-line :class:`~edla_jax.config.ConfigError` naming ``phases[i].<key>`` or
``parachutes[i].<key>``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal, Optional

from pydantic import Field, model_validator

from .entry import AeroConfig, Config, aero_of, build_problem
from .errors import ConfigError
from .schema import BadValue, Table, validate_model
from .table_files import expand_table_files

if TYPE_CHECKING:
    from ..models import Vehicle
    from ..simulation import DeployWindow, PhasedProblem

__all__ = ["ENTRY_PHASE", "MAX_PHASES", "ParachuteConfig", "PhaseConfig", "build_phased_problem", "parse_phases"]

#: Phases after the entry a flight may have: each is a branch of the compiled program.
MAX_PHASES = 12

#: The name of phase 0 (the config's own vehicle and controls) in reports and figures.
ENTRY_PHASE = "entry"

_TRIGGERS = ("mach", "dynamic_pressure", "altitude", "speed", "time")


class PhaseConfig(Table):
    name: str = Field(min_length=1)
    trigger: Literal[_TRIGGERS]  # type: ignore[valid-type]
    value: float
    delay_s: float = Field(0.0, ge=0)
    direction: Optional[Literal["falling", "rising"]] = None
    jettison_kg: float = Field(0.0, ge=0)
    reference_area_m2: Optional[float] = Field(None, gt=0)
    aero: Optional[AeroConfig] = None
    bank_deg: float = Field(0.0, ge=-180, le=180)
    alpha_deg: float = Field(0.0, ge=-90, le=90)

    @model_validator(mode="after")
    def _trigger(self):
        if self.trigger == "time" and self.direction == "falling":
            raise BadValue("direction", "\"rising\" (or no direction) for a time trigger: elapsed time only rises")
        if self.trigger in ("mach", "dynamic_pressure", "speed", "time") and self.value < 0:
            raise BadValue("value", f"a value >= 0 for a {self.trigger} trigger, got {self.value}")
        return self


class ParachuteConfig(Table):
    name: str = Field(min_length=1)
    drag_area_m2: float = Field(gt=0)
    opens: str = Field(min_length=1)
    released: Optional[str] = None
    inflation_time_s: float = Field(0.0, ge=0)
    mach_window: Optional[list[float]] = Field(None, min_length=2, max_length=2)
    dynamic_pressure_window_Pa: Optional[list[float]] = Field(None, min_length=2, max_length=2)

    @model_validator(mode="after")
    def _windows(self):
        for key in ("mach_window", "dynamic_pressure_window_Pa"):
            window = getattr(self, key)
            if window is not None and not 0.0 <= window[0] <= window[1]:
                raise BadValue(key, f"[low, high] with 0 <= low <= high, got {window}")
        return self


def parse_phases(config: Config) -> tuple[list[PhaseConfig], list[ParachuteConfig]]:
    """The validated ``[[phases]]`` and ``[[parachutes]]`` entries (empty without them);
    raises :class:`ConfigError`."""
    source = config.source
    raw_phases = config.phases or []
    raw_chutes = config.parachutes or []
    if raw_chutes and not raw_phases:
        raise ConfigError(source, "parachutes", "[[phases]] for the parachutes to open in")
    if raw_phases and config.guidance is not None:
        raise ConfigError(source, "guidance", "no [guidance] table with [[phases]]: a guided entry is flown to "
                          "parachute deploy (its termination), not through the descent phases")
    if len(raw_phases) > MAX_PHASES:
        raise ConfigError(source, "phases", f"at most {MAX_PHASES} phases after the entry, got {len(raw_phases)}")
    phases = []
    for i, raw in enumerate(raw_phases):
        key = f"phases[{i}]"
        if isinstance(raw, dict) and isinstance(raw.get("aero"), dict):
            raw = expand_table_files({key: raw}, source, ((key, "aero"),))[key]
        phases.append(validate_model(PhaseConfig, raw, source, prefix=key))
    names = [ENTRY_PHASE] + [p.name for p in phases]
    for i, p in enumerate(phases):
        if p.name in names[:i + 1]:  # the entry's name, or an earlier phase's
            raise ConfigError(source, f"phases[{i}].name", f"a name no other phase has (and not '{names[0]}'), got {p.name!r}")
    chutes = []
    for i, raw in enumerate(raw_chutes):
        chute = validate_model(ParachuteConfig, raw, source, prefix=f"parachutes[{i}]")
        if chute.opens not in names[1:]:
            raise ConfigError(source, f"parachutes[{i}].opens", f"the name of one of the [[phases]] {names[1:]}, got {chute.opens!r}")
        if chute.released is not None and (chute.released not in names[1:]
                                           or names.index(chute.released) <= names.index(chute.opens)):
            later = names[names.index(chute.opens) + 1:]
            raise ConfigError(source, f"parachutes[{i}].released",
                              f"the name of a phase after the one it opens with {later}, got {chute.released!r}")
        chutes.append(chute)
    if len({c.name for c in chutes}) != len(chutes):
        raise ConfigError(source, "parachutes", "parachutes with different names")
    return phases, chutes


def _window(chute: ParachuteConfig) -> DeployWindow:
    from ..simulation import DeployWindow

    mach = chute.mach_window or [0.0, math.inf]
    q = chute.dynamic_pressure_window_Pa or [0.0, math.inf]
    return DeployWindow(mach[0], mach[1], q[0], q[1])


def build_phased_problem(config: Config) -> PhasedProblem:
    """The :class:`~edla_jax.simulation.PhasedProblem` of a config with ``[[phases]]``:
    phase 0 is the config's entry problem; raises :class:`ConfigError`."""
    phases_cfg, chutes_cfg = parse_phases(config)
    if not phases_cfg:
        raise ConfigError(config.source, "phases", "at least one [[phases]] entry for a flight to the ground")
    from ..models import Vehicle
    from ..simulation import Parachute, Phase, PhasedProblem, Trigger, constant_controls

    entry = build_problem(config)
    vehicle: Vehicle = entry.vehicle
    phases = []
    for p in phases_cfg:
        # Unpowered under the parachutes; the heating model is the entry vehicle's.
        aero = aero_of(p.aero) if p.aero is not None else vehicle.aero
        area = p.reference_area_m2 if p.reference_area_m2 is not None else vehicle.reference_area_m2
        vehicle = Vehicle(vehicle.mass_kg, area, aero, entry.vehicle.heating)
        rising = None if p.direction is None else p.direction == "rising"
        trigger = Trigger(p.trigger, p.value, delay_s=p.delay_s, rising=rising)
        controls = constant_controls(math.radians(p.alpha_deg), math.radians(p.bank_deg))
        phases.append(Phase(trigger, vehicle, controls, jettison_kg=p.jettison_kg, name=p.name))
    names = [ENTRY_PHASE] + [p.name for p in phases_cfg]
    chutes = tuple(
        Parachute(c.drag_area_m2, opens=names.index(c.opens), inflation_time_s=c.inflation_time_s, window=_window(c),
                  released=None if c.released is None else names.index(c.released), name=c.name)
        for c in chutes_cfg
    )
    jettisoned = sum(p.jettison_kg for p in phases_cfg)
    mass = float(entry.initial_state[6])
    if jettisoned >= mass:
        raise ConfigError(config.source, "phases", f"jettisoned masses (sum {jettisoned} kg) below the entry mass {mass} kg")
    return PhasedProblem(entry, tuple(phases), chutes, entry_name=ENTRY_PHASE)
