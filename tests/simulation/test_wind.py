"""Winds: the air-relative velocity drives the aerodynamics.

Checks independent of the implementation: Galilean invariance on a flat, non-rotating
planet (in a uniform wind, a flight started with the same air-relative velocity flies the
same air-relative trajectory, displaced by the wind times the time: exactly, for a lifting
and banked vehicle too), a parachute's drift of W T in a constant wind on the rotating
Earth, the air-relative quantities at one state against a hand computation, and the
gradient of the landing point with respect to the wind against central differences.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.models import (
    ConstantAero,
    Exponential,
    NoHeating,
    SuttonGraves,
    Vehicle,
    WindProfile,
    great_circle_angle_rad,
    planet_preset,
)
from edla_jax.simulation import (
    EntryProblem,
    Parachute,
    Phase,
    PhasedProblem,
    SolverSettings,
    Termination,
    TrajectoryStatus,
    Trigger,
    constant_controls,
    flight_condition,
    simulate,
    simulate_fixed_step,
    simulate_phases,
)

EARTH = planet_preset("earth")
AIR = Exponential(rho0_kg_m3=1.225, scale_height_m=7200.0, temperature_K=250.0)
WIND_E, WIND_N = 12.0, -7.0


def _flat_problem(east=0.0, north=0.0, wind=True, bank_deg=30.0):
    """A lifting glider on the flat planet, started with air-relative velocity 250 m/s,
    -10 deg, heading 40 deg; the ground velocity is that plus the wind."""
    va, ga, pa = 250.0, math.radians(-10.0), math.radians(40.0)
    air = np.array([va * math.cos(ga) * math.sin(pa), va * math.cos(ga) * math.cos(pa), va * math.sin(ga)])
    ground = air + np.array([east, north, 0.0])
    v = float(np.linalg.norm(ground))
    gamma = math.asin(ground[2] / v)
    psi = math.atan2(ground[0], ground[1])
    return EntryProblem(
        planet=EARTH, atmosphere=AIR, vehicle=Vehicle(500.0, 2.0, ConstantAero(0.4, 0.8), SuttonGraves(nose_radius_m=0.5)),
        controls=constant_controls(0.0, math.radians(bank_deg)),
        initial_state=jnp.array([15_000.0, 0.0, 0.0, v, gamma, psi, 500.0]),
        termination=Termination(altitude_m=2000.0, max_time_s=600.0),
        settings=SolverSettings(dynamics="flat", rtol=1e-11, atol=1e-11, save_dt_s=5.0),
        wind=WindProfile([0.0], [east], [north]) if wind else None,
    )


@pytest.fixture(scope="module")
def flat_sim():
    return eqx.filter_jit(simulate)


def test_uniform_wind_is_a_galilean_shift_on_the_flat_planet(flat_sim):
    still = flat_sim(_flat_problem(wind=False))
    windy = flat_sim(_flat_problem(WIND_E, WIND_N))
    assert int(still.status) == int(windy.status) == TrajectoryStatus.altitude_reached
    t = float(still.t_final_s)
    assert float(windy.t_final_s) == pytest.approx(t, abs=1e-7)
    r0 = float(EARTH.radius_m)
    shift_east = (float(windy.final_state[1]) - float(still.final_state[1])) * r0
    shift_north = (float(windy.final_state[2]) - float(still.final_state[2])) * r0
    # Position error ~ rtol x path (1e-11 x 3e4 m): far below the 1 mm asked.
    assert shift_east == pytest.approx(WIND_E * t, abs=1e-3)
    assert shift_north == pytest.approx(WIND_N * t, abs=1e-3)
    # The air-relative loads are the same flight's.
    assert float(windy.peak_load_factor_g) == pytest.approx(float(still.peak_load_factor_g), rel=1e-8)
    assert float(windy.heat_load_J_m2) == pytest.approx(float(still.heat_load_J_m2), rel=1e-8)
    valid = np.asarray(still.valid) & np.asarray(windy.valid)
    np.testing.assert_allclose(np.asarray(windy.condition.airspeed_mps)[valid],
                               np.asarray(still.condition.airspeed_mps)[valid], rtol=1e-7)


def test_a_zero_wind_changes_nothing(flat_sim):
    still, zero = flat_sim(_flat_problem(wind=False)), flat_sim(_flat_problem(0.0, 0.0))
    np.testing.assert_allclose(np.asarray(zero.final_state), np.asarray(still.final_state), rtol=1e-12, atol=1e-9)


def test_air_relative_quantities_at_one_state():
    """Airspeed, dynamic pressure, Mach number and the drag direction against a hand
    computation in East-North-Up vectors."""
    v, gamma, psi = 300.0, math.radians(-20.0), math.radians(60.0)
    state = jnp.array([10_000.0, 0.0, 0.3, v, gamma, psi, 500.0])
    wind = WindProfile([0.0, 20_000.0], [10.0, 30.0], [-5.0, 5.0])  # at 10 km: (20, 0) m/s
    vehicle = Vehicle(500.0, 2.0, ConstantAero(0.0, 1.2), NoHeating())
    force, c = flight_condition(0.0, state, vehicle, constant_controls(), AIR, EARTH, wind)
    ground = v * np.array([math.cos(gamma) * math.sin(psi), math.cos(gamma) * math.cos(psi), math.sin(gamma)])
    east, north = (float(x) for x in wind(10_000.0))
    assert 10.0 < east < 30.0 and -5.0 < north < 5.0  # within the neighbouring table values
    air = ground - np.array([east, north, 0.0])
    airspeed = float(np.linalg.norm(air))
    rho = float(AIR(10_000.0).density_kg_m3)
    assert float(c.airspeed_mps) == pytest.approx(airspeed, rel=1e-12)
    assert float(c.dynamic_pressure_Pa) == pytest.approx(0.5 * rho * airspeed**2, rel=1e-12)
    assert float(c.mach) == pytest.approx(airspeed / float(AIR(10_000.0).speed_of_sound_mps), rel=1e-12)
    # Drag is along -air: its components on the ground-velocity axes.
    drag = -0.5 * rho * airspeed**2 * 2.0 * 1.2 / 500.0 * air / airspeed
    along = ground / v
    up = np.array([-math.sin(gamma) * math.sin(psi), -math.sin(gamma) * math.cos(psi), math.cos(gamma)])
    side = np.array([-math.cos(psi), math.sin(psi), 0.0])
    assert float(force.tangential_mps2) == pytest.approx(drag @ along, rel=1e-12)
    assert float(force.normal_mps2) == pytest.approx(drag @ up, rel=1e-10)
    assert float(force.lateral_mps2) == pytest.approx(drag @ side, rel=1e-10)


@pytest.mark.slow
def test_parachute_drifts_by_wind_times_duration_on_the_rotating_earth():
    """A constant wind W on a parachute descent of duration T moves the landing point by
    W T. The canopy takes up the wind within v_t / g ~ 1 s of a 1,000 s descent, and the
    Coriolis and curvature terms change the drift by ~1e-4: 1 % holds with room."""
    def descent(east, north):
        # The same air-relative start (15 m/s, 89 deg down, towards the wind's heading) in
        # both: the ground velocity adds the wind. (Spherical coordinates are singular in
        # vertical flight, so no flight here passes through it.)
        heading = math.atan2(WIND_E, WIND_N)
        ga = math.radians(-89.0)
        ground = 15.0 * np.array([math.cos(ga) * math.sin(heading), math.cos(ga) * math.cos(heading), math.sin(ga)])
        ground += np.array([east, north, 0.0])
        v = float(np.linalg.norm(ground))
        state = jnp.array([8000.0, 0.0, math.radians(40.0), v, math.asin(ground[2] / v),
                           math.atan2(ground[0], ground[1]), 60.0])
        wind = WindProfile([0.0], [east], [north])
        entry = EntryProblem(
            planet=EARTH, atmosphere=AIR, vehicle=Vehicle(60.0, 0.5, ConstantAero(0.0, 0.8), NoHeating()),
            controls=constant_controls(), initial_state=state, termination=Termination(altitude_m=500.0, max_time_s=4000.0),
            settings=SolverSettings(dynamics="rotating", rtol=1e-9, atol=1e-9, save_dt_s=10.0), wind=wind,
        )
        return PhasedProblem(entry, (Phase(Trigger("time", 0.0), entry.vehicle, name="main"),),
                             (Parachute(30.0, opens=1, inflation_time_s=2.0),))

    fly = eqx.filter_jit(simulate_phases)
    still, windy = fly(descent(0.0, 0.0)), fly(descent(WIND_E, WIND_N))
    assert int(still.status) == int(windy.status) == TrajectoryStatus.altitude_reached
    t = float(still.t_final_s)
    assert 600.0 < t < 2000.0 and float(windy.t_final_s) == pytest.approx(t, rel=1e-3)
    drift = float(great_circle_angle_rad(still.final_state[2], still.final_state[1],
                                         windy.final_state[2], windy.final_state[1])) * float(EARTH.radius_m)
    assert drift == pytest.approx(math.hypot(WIND_E, WIND_N) * t, rel=1e-2)


@pytest.mark.slow
def test_landing_gradient_with_respect_to_the_wind(flat_sim):
    """d(landing east)/d(east wind) by reverse mode through the events against central
    differences (1 m/s steps; the flight is exactly linear in a uniform wind on the flat
    planet, so only the solver's noise enters: ~1e-11 x 3e4 m / 2 m/s)."""
    def landing_east_m(east):
        problem = _flat_problem(1.0, 0.0)
        problem = eqx.tree_at(lambda p: p.wind.east_mps, problem, jnp.reshape(east, (1,)))
        return simulate(problem).final_state[1] * EARTH.radius_m

    grad = float(eqx.filter_jit(jax.grad(landing_east_m))(jnp.asarray(WIND_E)))
    f = eqx.filter_jit(landing_east_m)
    fd = float((f(jnp.asarray(WIND_E + 1.0)) - f(jnp.asarray(WIND_E - 1.0))) / 2.0)
    # The ground velocity here starts with a 1 m/s wind, so a different wind is not a pure
    # shift: the derivative is the flight time plus the air-relative response.
    assert abs(grad) > 10.0
    assert grad == pytest.approx(fd, rel=1e-5)


def test_the_cartesian_fixed_step_form_refuses_a_wind():
    # The air-relative velocity needs the flight-path angle and heading the Cartesian
    # state does not carry ("auto" picks the spherical form for a wind).
    problem = eqx.tree_at(lambda p: p.settings, _flat_problem(WIND_E, WIND_N), SolverSettings(dynamics="rotating"))
    with pytest.raises(ValueError, match="still air"):
        simulate_fixed_step(problem, 1.0, state_form="cartesian")
