"""Multi-phase flight: parachute terminal descent, phase chaining across events, and the
gradients of the landing point with respect to a deploy Mach number and the entry state.

The checks are independent of the chaining code: the sink speed against the closed-form
terminal velocity, the first phase's end against a plain single-phase ``simulate`` stopped
at the same event, and the derivatives against central differences.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.models import ConstantAero, Exponential, SuttonGraves, Vehicle, planet_preset
from edla_jax.simulation import (
    DeployWindow,
    EntryProblem,
    Parachute,
    Phase,
    PhasedProblem,
    SolverSettings,
    Termination,
    TrajectoryStatus,
    Trigger,
    constant_controls,
    simulate,
    simulate_phases,
)

EARTH = planet_preset("earth")
# An exponential Earth atmosphere (rho0 1.225 kg/m^3, H 7.2 km; 250 K for the speed of sound).
AIR = Exponential(rho0_kg_m3=1.225, scale_height_m=7200.0, temperature_K=250.0)
GROUND_M = 1300.0
H0_M = 40_000.0
JETTISON_KG = 6.0
# Long enough for the slowest descent of the module's phased flights, the parachute's
# from 12 km (about 1,600 s): every phased flight of the default tests has one structure
# (this limit sizes the save grid), so they share one compiled program.
MAX_TIME_S = 2000.0


def _capsule(mass_kg=46.0, cd=1.0):
    return Vehicle(mass_kg, 0.5189, ConstantAero(0.0, cd), SuttonGraves(k=1.7415e-4, nose_radius_m=0.23))


def _entry(gamma_deg=-25.0, rtol=1e-10, dt=2.0, max_time_s=900.0, dynamics="nonrotating") -> EntryProblem:
    state = jnp.array([H0_M, 0.0, 0.0, 1500.0, math.radians(gamma_deg), math.radians(90.0), 46.0])
    return EntryProblem(
        planet=EARTH, atmosphere=AIR, vehicle=_capsule(), controls=constant_controls(0.0, 0.0),
        initial_state=state, termination=Termination(altitude_m=GROUND_M, max_time_s=max_time_s),
        settings=SolverSettings(dynamics=dynamics, rtol=rtol, atol=rtol, save_dt_s=dt),
    )


def _flight(deploy_mach=1.4, gamma_deg=-25.0, rtol=1e-10, main_altitude_m=3000.0) -> PhasedProblem:
    """A Stardust-like descent: drogue at a Mach number, main parachute (and a jettison)
    at an altitude, to the ground."""
    body = _capsule(cd=0.9)
    phases = (
        Phase(Trigger("mach", deploy_mach), body, name="drogue"),
        Phase(Trigger("altitude", main_altitude_m, delay_s=2.0), body, jettison_kg=JETTISON_KG, name="main"),
    )
    chutes = (
        Parachute(0.30, opens=1, released=2, inflation_time_s=0.5, window=DeployWindow(1.1, 1.6), name="drogue"),
        Parachute(42.0, opens=2, inflation_time_s=3.0, name="main"),
    )
    return PhasedProblem(_entry(gamma_deg, rtol, max_time_s=MAX_TIME_S), phases, chutes)


@pytest.fixture(scope="module")
def fly():
    return eqx.filter_jit(simulate_phases)


@pytest.fixture(scope="module")
def flight(fly):
    return fly(_flight())


def test_flight_reaches_the_ground_through_every_phase(flight):
    assert int(flight.status) == TrajectoryStatus.altitude_reached
    assert int(flight.final_phase) == 2
    assert float(flight.final_state[0]) == pytest.approx(GROUND_M, abs=1e-6)
    starts = np.asarray(flight.phase_start_s)
    assert np.all(np.diff(starts) > 0.0) and starts[-1] < float(flight.t_final_s)
    # The drogue opened at Mach 1.4, inside its window; the main opened 2 s after 3 km.
    assert float(flight.parachute_open_mach[0]) == pytest.approx(1.4, abs=1e-8)
    assert not bool(flight.parachute_window_violated[0])
    phases = np.asarray(flight.phase)[np.asarray(flight.valid)]
    assert set(phases) == {0, 1, 2} and np.all(np.diff(phases) >= 0)


def test_state_is_continuous_and_mass_drops_by_the_jettison(flight):
    ends, starts = np.asarray(flight.phase_end_state), np.asarray(flight.phase_start_state)
    for i in range(2):
        jump = starts[i + 1] - ends[i]
        expected = np.zeros_like(jump)
        expected[6] = -(JETTISON_KG if i == 1 else 0.0)
        np.testing.assert_array_equal(jump, expected)
    assert float(flight.final_state[6]) == 46.0 - JETTISON_KG


@pytest.mark.slow  # the phased flights' other checks stay in the default suite
def test_first_phase_ends_where_a_single_phase_flight_stops_on_the_same_event(fly):
    """A speed trigger ends the entry phase; ``simulate`` stopped at that speed must
    reach the same state (two integrations agreeing to their tolerance)."""
    body = _capsule(cd=0.9)
    flight = fly(PhasedProblem(_entry(), (Phase(Trigger("speed", 420.0), body, name="chute"),),
                               (Parachute(0.3, opens=1),)))
    entry = eqx.tree_at(lambda p: p.termination, _entry(), Termination(altitude_m=GROUND_M, speed_mps=420.0, max_time_s=900.0))
    alone = eqx.filter_jit(simulate)(entry)
    np.testing.assert_allclose(np.asarray(flight.phase_end_state[0]), np.asarray(alone.final_state), rtol=1e-7, atol=1e-6)
    assert float(flight.phase_start_s[1]) == pytest.approx(float(alone.t_final_s), abs=1e-6)


def _terminal_problem() -> PhasedProblem:
    """A 50 kg body with no drag of its own, from 12 km at 60 m/s and 80 deg down to 1 km,
    under a 40 m^2 parachute that opens at once and inflates in 2 s. It is flown in the
    structure of :func:`_flight`, so the module's program serves it: its first phase's
    trigger (below Mach 10, from Mach 0.2) is already past at the start, that phase's
    parachute stays to the ground, and the second phase's trigger altitude lies below
    the ground, so that phase never begins."""
    state = jnp.array([12_000.0, 0.0, 0.0, 60.0, math.radians(-80.0), math.radians(90.0), 50.0])
    body = Vehicle(50.0, 1.0, ConstantAero(0.0, 0.0), SuttonGraves(k=1.7415e-4, nose_radius_m=0.23))
    entry = EntryProblem(
        planet=EARTH, atmosphere=AIR, vehicle=body, controls=constant_controls(0.0, 0.0), initial_state=state,
        termination=Termination(altitude_m=1000.0, max_time_s=MAX_TIME_S),
        settings=SolverSettings(dynamics="nonrotating", rtol=1e-10, atol=1e-10, save_dt_s=2.0),
    )
    phases = (
        Phase(Trigger("mach", 10.0), body, name="drogue"),
        Phase(Trigger("altitude", 500.0, delay_s=2.0), body, jettison_kg=JETTISON_KG, name="main"),
    )
    chutes = (
        Parachute(40.0, opens=1, released=2, inflation_time_s=2.0, name="drogue"),
        Parachute(42.0, opens=2, inflation_time_s=3.0, name="main"),
    )
    return PhasedProblem(entry, phases, chutes)


@pytest.fixture(scope="module")
def terminal_flight(fly):
    # The three altitudes share one flight.
    flight = fly(_terminal_problem())
    assert int(flight.status) == TrajectoryStatus.altitude_reached and int(flight.final_phase) == 1
    assert float(flight.phase_start_s[1]) == 0.0
    return flight


@pytest.mark.parametrize("altitude_m", [9000.0, 6000.0, 3000.0])
def test_parachute_descends_at_terminal_velocity(terminal_flight, altitude_m):
    """Under a parachute the sink speed is sqrt(2 m g / (rho C_D S)). The quasi-steady
    lag behind it, v_t^2 / (4 g H) = 4e-4 at 11 m/s, is far inside the 0.5 %. (The 2 s
    save grid spaces the points 10-20 m apart in altitude, where the speed changes by
    about 0.1 %: the linear interpolation between them is off by less than 1e-6.)"""
    flight = terminal_flight
    drag_area = 40.0
    valid = np.asarray(flight.valid)
    h = np.asarray(flight.state[valid, 0])
    v = np.asarray(flight.state[valid, 3])
    speed = float(np.interp(altitude_m, h[::-1], v[::-1]))
    rho = float(AIR(altitude_m).density_kg_m3)
    g = float(EARTH.gravity_mps2(EARTH.radius_m + altitude_m))
    assert speed == pytest.approx(math.sqrt(2.0 * 50.0 * g / (rho * drag_area)), rel=5e-3)


def _landing_downrange_m(problem: PhasedProblem) -> jax.Array:
    # Equatorial, due East: the longitude is the downrange angle.
    return EARTH.radius_m * simulate_phases(problem).final_state[1]


@pytest.mark.slow
def test_landing_gradient_matches_central_differences(fly):
    """d(landing downrange)/d(deploy Mach) and /d(entry flight-path angle) against central
    differences. The steps (0.02 in Mach, 1e-4 rad) keep the truncation error (~h^2 of
    the third derivative) and the solver noise (1e-10 relative over a 10^5 m scale,
    divided by 2h) both below 0.1 % of the derivatives."""
    def problem_of(deploy_mach, gamma_rad):
        problem = _flight()
        return eqx.tree_at(lambda p: (p.phases[0].trigger.value, p.entry.initial_state), problem,
                           (deploy_mach, problem.entry.initial_state.at[4].set(gamma_rad)))

    def downrange(deploy_mach, gamma_rad):
        return _landing_downrange_m(problem_of(deploy_mach, gamma_rad))

    mach0, gamma0 = jnp.asarray(1.4), jnp.asarray(math.radians(-25.0))
    value_and_grad = eqx.filter_jit(jax.value_and_grad(downrange, argnums=(0, 1)))
    value, (d_mach, d_gamma) = value_and_grad(mach0, gamma0)
    def f(deploy_mach, gamma_rad):  # the forward flights reuse the module's compiled program
        return EARTH.radius_m * fly(problem_of(jnp.asarray(deploy_mach), jnp.asarray(gamma_rad))).final_state[1]

    fd_mach = (f(mach0 + 0.02, gamma0) - f(mach0 - 0.02, gamma0)) / 0.04
    fd_gamma = (f(mach0, gamma0 + 1e-4) - f(mach0, gamma0 - 1e-4)) / 2e-4
    assert abs(float(d_mach)) > 1.0 and abs(float(d_gamma)) > 1e3  # not vanishing: the checks bite
    assert float(d_mach) == pytest.approx(float(fd_mach), rel=1e-3)
    assert float(d_gamma) == pytest.approx(float(fd_gamma), rel=1e-3)


def test_a_trigger_already_past_fires_at_once_and_an_early_landing_ends_the_flight(fly):
    # Deploy "below Mach 10" from a Mach 5 start: the parachute phase begins at t = 0.
    flight = fly(_flight(deploy_mach=10.0))
    assert float(flight.phase_start_s[1]) == 0.0
    assert bool(flight.parachute_window_violated[0])  # Mach ~5 is outside [1.1, 1.6]
    # A main deployed below the ground never opens: the flight lands under the drogue.
    low = fly(_flight(main_altitude_m=500.0))
    assert int(low.status) == TrajectoryStatus.altitude_reached
    assert int(low.final_phase) == 1 and math.isnan(float(low.phase_start_s[2]))
    assert float(low.final_state[6]) == 46.0  # nothing jettisoned


def test_a_time_trigger_counts_from_the_start_of_the_phase_before_it():
    """A time trigger, which the module's flights (on Mach and altitude triggers) do not
    fly: its event function is positive before ``value`` seconds into the phase it is
    watched in, zero at them and negative past them (a rising quantity)."""
    trigger = Trigger("time", 5.0)
    assert trigger.rising
    problem = _entry()
    margins = [float(trigger.margin(jnp.asarray(t), problem.initial_state, jnp.asarray(100.0), problem))
               for t in (103.0, 105.0, 108.0)]
    assert margins == [2.0, 0.0, -3.0]


def test_parachute_and_trigger_arguments_are_checked():
    with pytest.raises(ValueError, match="unknown quantity"):
        Trigger("density", 1.0)
    with pytest.raises(ValueError, match="0 is the entry"):
        Parachute(1.0, opens=0)
    with pytest.raises(ValueError, match="names phase 3"):
        PhasedProblem(_entry(), (Phase(Trigger("mach", 2.0), _capsule()),), (Parachute(1.0, opens=3),))
