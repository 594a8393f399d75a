"""What a flight ends with: the outcome type family shared by every integrator.

Every way of flying a trajectory — the adaptive diffrax integration
(:class:`edla_jax.simulation.Trajectory`), the fixed-step batch integrator and the
dispersion samples (:class:`FlightOutcome`), the optimiser's transcription
(:class:`edla_jax.optimise.TranscribedFlight`) — returns a subclass of
:class:`AbstractOutcome`: the state at the end, the peaks of the heat rate, load factor and
dynamic pressure with the times they occur, the heat load, the status and the step count,
under the same names and units.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
from jax import Array

__all__ = ["PEAK_QUANTITIES", "AbstractOutcome", "FlightOutcome", "outcome_fields", "peak_fields"]

#: The path quantities whose peaks every outcome reports (``peak_<name>`` and
#: ``peak_<name minus unit>_time_s``), in this order.
PEAK_QUANTITIES = ("heat_rate_W_m2", "load_factor_g", "dynamic_pressure_Pa")

_PEAK_FIELD_NAMES = (
    ("peak_heat_rate_W_m2", "peak_heat_rate_time_s"),
    ("peak_load_factor_g", "peak_load_factor_time_s"),
    ("peak_dynamic_pressure_Pa", "peak_dynamic_pressure_time_s"),
)


class AbstractOutcome(eqx.Module):
    """The end of one flight (SI; the suffix is the unit).

    Attributes:
        t_final_s: time at the end, s.
        final_state: (8,) ``[h, lon, lat, v, gamma, psi, m, Q]`` at the end (the seven
            states of :mod:`edla_jax.dynamics` and the heat load, J/m^2).
        status: ``int32`` code of the domain's status enumeration
            (:class:`edla_jax.simulation.TrajectoryStatus` for entry flights).
        num_steps: integration steps taken.
        heat_load_J_m2: integrated stagnation-point heat load, J/m^2.
        peak_heat_rate_W_m2, peak_heat_rate_time_s: the largest heat rate and its time.
        peak_load_factor_g, peak_load_factor_time_s: the largest load factor and its time.
        peak_dynamic_pressure_Pa, peak_dynamic_pressure_time_s: the same for q.
    """

    t_final_s: eqx.AbstractVar[Array]
    final_state: eqx.AbstractVar[Array]
    status: eqx.AbstractVar[Array]
    num_steps: eqx.AbstractVar[Array]
    heat_load_J_m2: eqx.AbstractVar[Array]
    peak_heat_rate_W_m2: eqx.AbstractVar[Array]
    peak_heat_rate_time_s: eqx.AbstractVar[Array]
    peak_load_factor_g: eqx.AbstractVar[Array]
    peak_load_factor_time_s: eqx.AbstractVar[Array]
    peak_dynamic_pressure_Pa: eqx.AbstractVar[Array]
    peak_dynamic_pressure_time_s: eqx.AbstractVar[Array]


class FlightOutcome(AbstractOutcome):
    """The end of a flight without its time history: what the fixed-step integrator and
    a dispersion sample keep (the fields of :class:`AbstractOutcome`), plus

    Attributes:
        envelope_altitude_m: (L,) the altitude at the first downward crossing of each
            of the envelope's speed levels, m (NaN where the flight never crossed it;
            empty without levels).
    """

    t_final_s: Array
    final_state: Array
    status: Array
    num_steps: Array
    heat_load_J_m2: Array
    peak_heat_rate_W_m2: Array
    peak_heat_rate_time_s: Array
    peak_load_factor_g: Array
    peak_load_factor_time_s: Array
    peak_dynamic_pressure_Pa: Array
    peak_dynamic_pressure_time_s: Array
    envelope_altitude_m: Array


def peak_fields(peaks: Sequence[Array], times_s: Sequence[Array]) -> dict[str, Array]:
    """The peak fields of an outcome as keyword arguments, from the peaks and their times
    (s) in the order of :data:`PEAK_QUANTITIES`."""
    return {name: value for names, peak, time in zip(_PEAK_FIELD_NAMES, peaks, times_s, strict=True)
            for name, value in zip(names, (peak, time))}


def outcome_fields(outcome: AbstractOutcome) -> dict[str, Array]:
    """The fields every outcome shares (those of :class:`AbstractOutcome`) as keyword
    arguments: to build one outcome type from another."""
    return {name: getattr(outcome, name) for name in AbstractOutcome.__annotations__}
