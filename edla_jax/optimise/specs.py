"""What an entry optimisation asks for, as objects a user builds in code.

An optimisation of an :class:`~edla_jax.simulation.EntryProblem` is given by

* its objective: one :class:`ObjectiveTerm` or a weighted sum of them;
* its constraints: path limits, a heat-load limit, control-rate limits and terminal
  conditions (:class:`Constraints`, :class:`FinalConditions`);
* what is free: the angle-of-attack and bank schedules' nodes, the final time
  (:class:`FreeControls`);
* how the flight is transcribed: fixed-step single shooting or the adaptive integrator
  (:class:`Transcription`).

SI units and radians throughout; every constructor checks its arguments and raises a
``ValueError`` naming the one that is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..models import check_number
from ..names import OBJECTIVE_KINDS  # the configs check it without JAX

__all__ = [
    "FINAL_CONDITIONS",
    "OBJECTIVE_KINDS",
    "PATH_LIMITS",
    "PEAK_KINDS",
    "Constraints",
    "FinalConditions",
    "FreeControls",
    "ObjectiveTerm",
    "Transcription",
]

#: Objective kinds that minimise a path peak (by an epigraph bound), and the path quantity.
PEAK_KINDS = {
    "min_peak_heat_rate": "heat_rate_W_m2",
    "min_peak_load_factor": "load_factor_g",
    "min_peak_dynamic_pressure": "dynamic_pressure_Pa",
}
#: Path limits of :class:`Constraints` and the path quantity each bounds.
PATH_LIMITS = {
    "max_heat_rate_W_m2": "heat_rate_W_m2",
    "max_load_factor_g": "load_factor_g",
    "max_dynamic_pressure_Pa": "dynamic_pressure_Pa",
}
#: The terminal conditions of :class:`FinalConditions`, in the order of the equality rows.
FINAL_CONDITIONS = ("altitude_m", "speed_mps", "flight_path_rad", "heading_rad", "latitude_rad", "longitude_rad")
#: The default scale of the target objectives' miss, m (a scaled miss of 1 is 10 km).
DEFAULT_TARGET_SCALE_M = 10_000.0


@dataclass(frozen=True)
class ObjectiveTerm:
    """One term of the objective (minimised; the ``max_`` kinds enter with a minus sign).

    Attributes:
        kind: one of :data:`OBJECTIVE_KINDS`: ``max_final_latitude``,
            ``min_final_latitude`` (rad), ``max_downrange`` (great-circle range over the
            planet radius), ``target_downrange`` (squared downrange error over ``scale``),
            ``target`` (squared chord to the target over ``scale``), ``min_heat_load``
            (over ``scale``), ``min_peak_*`` (the peak over ``scale``, by an epigraph bound).
        weight: the term's weight in the sum (> 0).
        latitude_rad, longitude_rad: the target of ``kind = "target"``.
        downrange_m: the target of ``kind = "target_downrange"``, m.
        scale: the term's normalisation in its quantity's unit. Default: 10 km for the
            target kinds; the constraint's limit, or else the initial guess's value, for
            the heat load and the peaks.
    """

    kind: str
    weight: float = 1.0
    latitude_rad: float | None = None
    longitude_rad: float | None = None
    downrange_m: float | None = None
    scale: float | None = None

    def __post_init__(self):
        if self.kind not in OBJECTIVE_KINDS:
            raise ValueError(f"kind: expected one of {OBJECTIVE_KINDS}, got {self.kind!r}")
        check_number("weight", self.weight, positive=True, optional=False)
        check_number("latitude_rad", self.latitude_rad)
        check_number("longitude_rad", self.longitude_rad)
        check_number("downrange_m", self.downrange_m, positive=True)
        check_number("scale", self.scale, positive=True)
        if self.latitude_rad is not None and abs(self.latitude_rad) > math.pi / 2:
            raise ValueError(f"latitude_rad: expected a latitude in [-pi/2, pi/2], got {self.latitude_rad}")
        if self.kind == "target" and (self.latitude_rad is None or self.longitude_rad is None):
            raise ValueError("latitude_rad, longitude_rad: kind 'target' needs both")
        if self.kind == "target_downrange" and self.downrange_m is None:
            raise ValueError("downrange_m: kind 'target_downrange' needs it")


@dataclass(frozen=True)
class FinalConditions:
    """Terminal equality constraints (None: free). SI units and radians."""

    altitude_m: float | None = None
    speed_mps: float | None = None
    flight_path_rad: float | None = None
    heading_rad: float | None = None
    latitude_rad: float | None = None
    longitude_rad: float | None = None

    def __post_init__(self):
        for name in FINAL_CONDITIONS:
            check_number(name, getattr(self, name))
        if self.speed_mps is not None and self.speed_mps < 0:
            raise ValueError(f"speed_mps: expected a speed >= 0, got {self.speed_mps}")
        for name in ("flight_path_rad", "latitude_rad"):
            value = getattr(self, name)
            if value is not None and abs(value) > math.pi / 2:
                raise ValueError(f"{name}: expected an angle in [-pi/2, pi/2], got {value}")

    def active(self) -> tuple[bool, ...]:
        """Which conditions are set, in :data:`FINAL_CONDITIONS` order."""
        return tuple(getattr(self, name) is not None for name in FINAL_CONDITIONS)


@dataclass(frozen=True)
class Constraints:
    """Inequality limits (None: none) and the terminal conditions.

    Attributes:
        max_heat_rate_W_m2, max_load_factor_g, max_dynamic_pressure_Pa: path limits,
            imposed at every transcription point.
        max_heat_load_J_m2: limit on the integrated heat load.
        max_alpha_rate_rad_s, max_bank_rate_rad_s: limits on the node-to-node rate of a
            free time schedule, rad/s.
        final: the terminal conditions.
    """

    max_heat_rate_W_m2: float | None = None
    max_heat_load_J_m2: float | None = None
    max_load_factor_g: float | None = None
    max_dynamic_pressure_Pa: float | None = None
    max_alpha_rate_rad_s: float | None = None
    max_bank_rate_rad_s: float | None = None
    final: FinalConditions = field(default_factory=FinalConditions)

    def __post_init__(self):
        for name in ("max_heat_rate_W_m2", "max_heat_load_J_m2", "max_load_factor_g", "max_dynamic_pressure_Pa",
                     "max_alpha_rate_rad_s", "max_bank_rate_rad_s"):
            check_number(name, getattr(self, name), positive=True)
        if not isinstance(self.final, FinalConditions):
            raise TypeError(f"final: expected FinalConditions, got {type(self.final).__name__}")


@dataclass(frozen=True)
class FreeControls:
    """What the optimiser may change.

    Attributes:
        alpha, bank: the angle-of-attack / bank schedule's node values are unknowns.
        final_time: a time schedule's span is ``[0, t_f]`` with ``t_f`` an unknown (the
            nodes move with it); the fixed-step transcription always has ``t_f`` free.
        bounds: how the nodes keep their bounds: ``"squash"`` (the unknown is unbounded,
            the node ``mid + half tanh(w)``) or ``"clip"`` (the unknown is the node value,
            bounded in the solver).
    """

    alpha: bool = False
    bank: bool = False
    final_time: bool = False
    bounds: str = "squash"

    def __post_init__(self):
        for name in ("alpha", "bank", "final_time"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"{name}: expected True or False, got {getattr(self, name)!r}")
        if not (self.alpha or self.bank):
            raise ValueError("alpha, bank: at least one schedule must be free")
        if self.bounds not in ("squash", "clip"):
            raise ValueError(f"bounds: expected 'squash' or 'clip', got {self.bounds!r}")


@dataclass(frozen=True)
class Transcription:
    """How each evaluation flies the trajectory (single shooting).

    Attributes:
        kind: ``"fixed_step"``: classical RK4 with ``steps`` steps over ``[0, t_f]``, ``t_f``
            free and the end of the flight defined by the terminal conditions;
            ``"adaptive"``: :func:`edla_jax.simulation.simulate`, ending on the problem's
            termination events.
        steps: fixed-step RK4 steps (10 to 100 000).
        final_time_guess_s: the first guess of ``t_f``, s (default: the span's end of a
            free-final-time schedule, else the initial guess's flight time).
    """

    kind: str = "fixed_step"
    steps: int = 400
    final_time_guess_s: float | None = None

    def __post_init__(self):
        if self.kind not in ("fixed_step", "adaptive"):
            raise ValueError(f"kind: expected 'fixed_step' or 'adaptive', got {self.kind!r}")
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or not 10 <= self.steps <= 100_000:
            raise ValueError(f"steps: expected an integer in [10, 100000], got {self.steps!r}")
        check_number("final_time_guess_s", self.final_time_guess_s, positive=True)
