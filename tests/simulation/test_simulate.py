"""Tests of the simulation layer: status codes and exact events, control schedules,
refined peaks, vmap, the heat load, and the config loader's initial state.

Every simulated case is a small Earth entry (1000 kg, CD S = 1 m^2, exponential
atmosphere, non-rotating planet written in the general model with omega = 0) that
reuses ONE problem structure, so the jitted ``simulate`` compiles once per static
setting (save grid, step budget, schedule variable), not once per case.
"""

from __future__ import annotations

import math
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.models.aero import ConstantAero
from edla_jax.models.atmosphere import Exponential
from edla_jax.config import (
    ConfigError,
    build_problem,
    build_termination,
    load_config,
    parse_config,
    resolved,
)
from edla_jax.simulation.controls import ControlSchedules, Schedule, specific_energy_J_kg
from edla_jax.models.heating import SuttonGraves
from edla_jax.models.planet import Planet, planet_preset
from edla_jax.simulation import (
    TrajectoryStatus,
    EntryProblem,
    SolverSettings,
    Termination,
    simulate,
)
from edla_jax.models.vehicle import Vehicle

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

PLANET = Planet(radius_m=6371.0e3, mu_m3_s2=3.986004418e14, omega_rad_s=0.0)
H0_M = 120.0e3
MAX_TIME_S = 400.0
DEG = math.pi / 180.0

_sim = eqx.filter_jit(simulate)


def entry(
    *,
    speed_mps=7500.0,
    flight_path_deg=-5.0,
    lift_coefficient=0.0,
    rho0_kg_m3=1.225,
    bank_deg=(0.0, 0.0, 0.0),
    bank_bounds_deg=(-180.0, 180.0),
    alpha_rad=0.0,
    alpha_bounds_rad=(-1.0, 1.0),
    altitude_m=20.0e3,
    speed_end_mps=0.0,
    skip_altitude_m=math.inf,
    save_dt_s=1.0,
    max_time_s=MAX_TIME_S,
    max_steps=100_000,
    controls=None,
) -> EntryProblem:
    """The shared test problem; the keyword defaults are a ballistic 7.5 km/s entry at
    -5 deg from 120 km that ends at 20 km after about 160 s (single load peak ~16 g)."""
    if controls is None:
        # Bank: three nodes in time over [0, 300] s; alpha: one node (a constant).
        controls = ControlSchedules(
            alpha=Schedule([alpha_rad], 0.0, 1.0, *alpha_bounds_rad),
            bank=Schedule(np.radians(bank_deg), 0.0, 300.0, *np.radians(bank_bounds_deg)),
        )
    return EntryProblem(
        planet=PLANET,
        atmosphere=Exponential(rho0_kg_m3=rho0_kg_m3, scale_height_m=7200.0),
        vehicle=Vehicle(1000.0, 1.0, ConstantAero(lift_coefficient, 1.0), SuttonGraves(1.7415e-4, 1.0)),
        controls=controls,
        initial_state=jnp.array([H0_M, 0.0, 0.0, speed_mps, flight_path_deg * DEG, math.pi / 2, 1000.0]),
        termination=Termination(altitude_m, speed_end_mps, skip_altitude_m, max_time_s),
        settings=SolverSettings("rotating", rtol=1e-10, atol=1e-10, save_dt_s=save_dt_s, max_steps=max_steps),
    )


def flown(traj, field):
    """Values of a FlightCondition field at the flown grid points."""
    valid = np.asarray(traj.valid)
    return np.asarray(getattr(traj.condition, field))[valid]


@pytest.fixture(scope="module")
def ballistic():
    return _sim(entry())


@pytest.fixture(scope="module")
def ballistic_fine():
    # 100x finer save grid; 200 s covers the ~160 s flight.
    return _sim(entry(save_dt_s=0.01, max_time_s=200.0))


# ------------------------------------------------------------------ status codes


def _assert_event_on_grid(traj, save_dt_s=1.0):
    """t_final lies strictly between two grid points; grid points after it are invalid."""
    t_final = float(traj.t_final_s)
    t = np.asarray(traj.t_s)
    valid = np.asarray(traj.valid)
    k = int(math.floor(t_final / save_dt_s))
    assert t[k] < t_final < t[k + 1]
    assert valid[: k + 1].all()
    assert not valid[k + 1 :].any()


def test_status_altitude_reached_exactly_at_threshold(ballistic):
    traj = ballistic
    assert int(traj.status) == TrajectoryStatus.altitude_reached
    assert abs(float(traj.final_state[0]) - 20.0e3) < 1e-6
    _assert_event_on_grid(traj)
    # Every flown grid point is above the threshold, and the run ended well before max_time.
    assert (np.asarray(traj.state)[np.asarray(traj.valid), 0] > 20.0e3).all()
    assert 100.0 < float(traj.t_final_s) < MAX_TIME_S


def test_status_speed_reached_exactly_at_threshold():
    traj = _sim(entry(speed_end_mps=3000.0))
    assert int(traj.status) == TrajectoryStatus.speed_reached
    assert abs(float(traj.final_state[3]) - 3000.0) < 1e-6
    assert float(traj.final_state[0]) > 20.0e3
    _assert_event_on_grid(traj)


def test_status_max_time_vacuum_circular_orbit():
    v_circ = math.sqrt(float(PLANET.mu_m3_s2) / (float(PLANET.radius_m) + H0_M))
    traj = _sim(entry(rho0_kg_m3=0.0, speed_mps=v_circ, flight_path_deg=0.0))
    assert int(traj.status) == TrajectoryStatus.max_time
    assert float(traj.t_final_s) == MAX_TIME_S
    assert np.asarray(traj.valid).all()
    # A circular orbit in vacuum keeps its altitude and speed; no heat, no load.
    np.testing.assert_allclose(np.asarray(traj.state)[:, 0], H0_M, atol=1e-3)
    np.testing.assert_allclose(float(traj.final_state[3]), v_circ, rtol=1e-10)
    assert float(traj.heat_load_J_m2) == 0.0
    assert float(traj.peak_load_factor_g) == 0.0


def test_status_skip_out_shallow_lifting_entry():
    # 9.5 km/s at -4 deg, L/D = 0.5 with the lift up (bank 0): the vehicle dips to ~72 km
    # and climbs back out; the same entry with the lift down (bank 180) is captured.
    skip = H0_M + 10.0e3
    traj = _sim(entry(speed_mps=9500.0, flight_path_deg=-4.0, lift_coefficient=0.5, skip_altitude_m=skip))
    assert int(traj.status) == TrajectoryStatus.skip_out
    assert abs(float(traj.final_state[0]) - skip) < 1e-6
    assert float(traj.final_state[4]) > 0.0  # climbing at the event
    assert float(np.min(np.asarray(traj.state)[np.asarray(traj.valid), 0])) < 80.0e3  # it did dip in
    _assert_event_on_grid(traj)
    down = _sim(entry(speed_mps=9500.0, flight_path_deg=-4.0, lift_coefficient=0.5, skip_altitude_m=skip,
                      bank_deg=(180.0, 180.0, 180.0)))
    assert int(down.status) == TrajectoryStatus.altitude_reached


def test_status_solver_failure_on_tiny_step_budget():
    traj = _sim(entry(max_steps=5))
    assert int(traj.status) == TrajectoryStatus.solver_failure
    assert float(traj.t_final_s) < MAX_TIME_S
    assert np.isfinite(np.asarray(traj.final_state)).all()


# ------------------------------------------------------------------ schedules


def test_schedule_interpolates_between_nodes_and_holds_outside():
    s = Schedule([0.0, 1.0, 4.0], start=10.0, end=30.0)
    at = lambda x: float(s(x))  # noqa: E731
    assert at(10.0) == 0.0 and at(20.0) == 1.0 and at(30.0) == 4.0
    assert at(15.0) == pytest.approx(0.5, abs=1e-15)
    assert at(25.0) == pytest.approx(2.5, abs=1e-15)
    assert at(27.5) == pytest.approx(3.25, abs=1e-15)
    assert at(-100.0) == 0.0 and at(9.999) == 0.0  # held before the span
    assert at(30.001) == 4.0 and at(1e6) == 4.0  # held after it
    out = s(jnp.array([5.0, 12.0, 22.0, 40.0]))
    np.testing.assert_allclose(out, [0.0, 0.2, 1.6, 4.0], atol=1e-15)


def test_schedule_decreasing_span():
    # Speed or energy decrease along an entry: the first node is at the larger value.
    s = Schedule([0.1, 0.5, 0.3], start=7000.0, end=3000.0, independent="speed")
    np.testing.assert_allclose(
        s(jnp.array([9000.0, 7000.0, 6000.0, 5000.0, 4000.0, 3000.0, 1000.0])),
        [0.1, 0.1, 0.3, 0.5, 0.4, 0.3, 0.3],
        atol=1e-15,
    )


def test_schedule_projects_nodes_on_bounds():
    s = Schedule([-2.0, 0.5, 3.0], start=0.0, end=2.0, lower_rad=-1.0, upper_rad=1.0)
    np.testing.assert_array_equal(s.nodes_rad, [-1.0, 0.5, 1.0])
    # Interpolation is between the clipped nodes, so the values never leave the bounds.
    x = jnp.linspace(-1.0, 3.0, 401)
    y = np.asarray(s(x))
    assert y.min() >= -1.0 and y.max() <= 1.0
    assert float(s(0.5)) == pytest.approx(-0.25, abs=1e-15)
    assert float(s(1.5)) == pytest.approx(0.75, abs=1e-15)


def test_schedule_one_node_is_constant():
    s = Schedule([0.7], start=0.0, end=1.0, independent="energy")
    x = jnp.array([-1e9, 0.0, 0.5, 3.0, 1e9])
    np.testing.assert_array_equal(s(x), np.full(5, 0.7))
    assert s(2.0).shape == ()
    # ...still projected on the bounds.
    assert float(Schedule([0.7], lower_rad=-0.2, upper_rad=0.3)(5.0)) == 0.3


def test_flown_controls_stay_in_bounds():
    # Bank nodes 100, -50, 30 deg with bounds [-30, 80] deg; alpha 0.5 rad with upper 0.2.
    traj = _sim(
        entry(lift_coefficient=0.3, bank_deg=(100.0, -50.0, 30.0), bank_bounds_deg=(-30.0, 80.0),
              alpha_rad=0.5, alpha_bounds_rad=(-0.2, 0.2))
    )
    sigma = flown(traj, "sigma_rad")
    alpha = flown(traj, "alpha_rad")
    assert sigma.min() >= -30.0 * DEG - 1e-15 and sigma.max() <= 80.0 * DEG + 1e-15
    np.testing.assert_allclose(sigma[0], 80.0 * DEG, rtol=1e-14)  # the clipped first node
    assert sigma.min() < -29.0 * DEG  # the clipped middle node is reached (at t = 150 s)
    np.testing.assert_array_equal(alpha, 0.2)
    # The same schedule evaluated at the saved times is what was flown.
    t = np.asarray(traj.t_s)[np.asarray(traj.valid)]
    bank = Schedule(np.radians([100.0, -50.0, 30.0]), 0.0, 300.0, -30.0 * DEG, 80.0 * DEG)
    np.testing.assert_allclose(sigma, bank(t), atol=1e-14)


def test_speed_and_energy_scheduled_controls_in_a_simulation():
    e0 = float(specific_energy_J_kg(jnp.array([H0_M, 0, 0, 7500.0, 0, 0, 1000.0]), PLANET))
    bank = Schedule(np.radians([0.0, 70.0, 20.0]), start=7500.0, end=2000.0,
                    lower_rad=-math.pi, upper_rad=math.pi, independent="speed")
    alpha = Schedule([0.1, 0.3, 0.2], start=e0, end=-6.0e7, lower_rad=-1.0, upper_rad=1.0, independent="energy")
    traj = _sim(entry(lift_coefficient=0.3, controls=ControlSchedules(alpha=alpha, bank=bank)))
    assert int(traj.status) == TrajectoryStatus.altitude_reached
    valid = np.asarray(traj.valid)
    states = np.asarray(traj.state)[valid]
    sigma = flown(traj, "sigma_rad")
    # Flown bank = schedule at the saved relative speed.
    np.testing.assert_allclose(sigma, bank(states[:, 3]), rtol=0, atol=1e-14)
    # The speed range swept covers nodes 0 to the middle of the schedule (a real test).
    assert sigma.max() > 60.0 * DEG
    # Flown alpha = schedule at the saved specific energy v^2/2 - mu/r.
    energy = 0.5 * states[:, 3] ** 2 - float(PLANET.mu_m3_s2) / (float(PLANET.radius_m) + states[:, 0])
    np.testing.assert_allclose(flown(traj, "alpha_rad"), alpha(energy), rtol=0, atol=1e-12)
    assert flown(traj, "alpha_rad").max() > 0.25
    # The final condition uses the final state too.
    np.testing.assert_allclose(float(traj.final_condition.sigma_rad), float(bank(traj.final_state[3])), atol=1e-14)


# ------------------------------------------------------------------ refined peaks


def test_refined_peak_load_factor(ballistic, ballistic_fine):
    coarse_grid = flown(ballistic, "load_factor_g")
    fine_grid = flown(ballistic_fine, "load_factor_g")
    peak = float(ballistic.peak_load_factor_g)
    assert peak >= coarse_grid.max()
    # The 0.01 s grid misses the top by ~0.5 n'' (0.005 s)^2, about 1e-7 relative here.
    assert abs(peak - fine_grid.max()) <= 1e-6 * fine_grid.max()
    # The best estimate of the true peak: the fine grid's own refined peak.
    true_peak = float(ballistic_fine.peak_load_factor_g)
    assert true_peak >= fine_grid.max()
    assert abs(true_peak - fine_grid.max()) <= 1e-6 * true_peak
    err_refined = abs(peak - true_peak)
    err_grid = abs(coarse_grid.max() - true_peak)
    assert err_refined < err_grid
    assert err_refined < 1e-3 * err_grid  # not marginally: orders of magnitude


def test_refined_peaks_bound_every_grid_value(ballistic):
    for peak, field in (
        (ballistic.peak_heat_rate_W_m2, "heat_rate_W_m2"),
        (ballistic.peak_dynamic_pressure_Pa, "dynamic_pressure_Pa"),
        (ballistic.peak_load_factor_g, "load_factor_g"),
    ):
        assert float(peak) >= flown(ballistic, field).max()
        assert float(peak) <= flown(ballistic, field).max() * (1 + 1e-2)


# ------------------------------------------------------------------ heat load


def test_heat_load_equals_trapezoid_of_heat_rate(ballistic_fine):
    traj = ballistic_fine
    dt = 0.01
    valid = np.asarray(traj.valid)
    t = np.asarray(traj.t_s)[valid]
    q = np.asarray(traj.condition.heat_rate_W_m2)[valid]
    # Grid points, then the exact end (a partial last interval).
    t_all = np.append(t, float(traj.t_final_s))
    q_all = np.append(q, float(traj.final_condition.heat_rate_W_m2))
    trapezoid = float(np.sum(0.5 * (q_all[1:] + q_all[:-1]) * np.diff(t_all)))
    # The composite trapezoid rule's error is -(dt^2/12) * integral of q''(t) dt, bounded by
    # (dt^2/12) * T * max|q''|; estimate q'' by second differences of the saved rate.
    q_dd = np.abs(np.diff(q, 2)) / dt**2
    bound = dt**2 / 12.0 * float(t_all[-1]) * float(q_dd.max())
    heat_load = float(traj.heat_load_J_m2)
    assert bound < 1e-5 * heat_load  # the test is sharp: a 0.01 s grid resolves the pulse
    # 2x the bound for the second-difference estimate; 1e-8 relative for the solver tolerance.
    assert abs(heat_load - trapezoid) <= 2.0 * bound + 1e-8 * heat_load
    # And the saved heat-load state is the running integral: it ends where the final state does.
    assert float(np.asarray(traj.state)[valid, 7][-1]) <= heat_load


# ------------------------------------------------------------------ vmap


def test_vmap_matches_single_calls():
    base = entry(lift_coefficient=0.3, bank_deg=(30.0, 60.0, -45.0))
    gammas = jnp.radians(jnp.array([-4.0, -5.0, -6.5]))

    def with_gamma(g):
        return eqx.tree_at(lambda p: p.initial_state, base, base.initial_state.at[4].set(g))

    batched = eqx.filter_jit(jax.vmap(lambda g: simulate(with_gamma(g))))(gammas)
    for i, g in enumerate(gammas):
        single = _sim(with_gamma(g))
        assert int(batched.status[i]) == int(single.status) == TrajectoryStatus.altitude_reached
        for name in ("t_final_s", "peak_heat_rate_W_m2", "peak_load_factor_g", "peak_dynamic_pressure_Pa",
                     "heat_load_J_m2"):
            np.testing.assert_allclose(getattr(batched, name)[i], getattr(single, name), rtol=1e-10, err_msg=name)
        np.testing.assert_allclose(batched.final_state[i], single.final_state, rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(batched.valid[i], single.valid)
        v = np.asarray(single.valid)
        # The saved grid differs by rounding only (vector and scalar code round differently);
        # the adaptive controller may turn that into differences up to its own atol = 1e-10
        # (seen: 6e-11 rad in gamma where gamma ~ -0.01 rad).
        np.testing.assert_allclose(np.asarray(batched.state[i])[v], np.asarray(single.state)[v], rtol=1e-10, atol=1e-10)
    # The three angles give three different flights.
    assert len({round(float(x), 3) for x in batched.t_final_s}) == 3


# ------------------------------------------------------------------ config loader


def _relative_by_hand(v, gamma, psi, r, lat, omega):
    """LVLH (up, east, north) inertial velocity minus omega x r = (0, omega r cos lat, 0)."""
    up = v * math.sin(gamma)
    east = v * math.cos(gamma) * math.sin(psi) - omega * r * math.cos(lat)
    north = v * math.cos(gamma) * math.cos(psi)
    speed = math.sqrt(up**2 + east**2 + north**2)
    return speed, math.asin(up / speed), math.atan2(east, north)


def test_apollo10_inertial_to_relative_initial_state():
    cfg = load_config(CONFIGS / "apollo10.toml")
    problem = build_problem(cfg)
    x0 = np.asarray(problem.initial_state)
    omega, r = 7.2921159e-5, 6498270.0
    lat = -23.51457 * DEG
    v_i, g_i, p_i = 11067.15, -6.6198381 * DEG, 71.9317 * DEG
    v, g, p = _relative_by_hand(v_i, g_i, p_i, r, lat, omega)
    np.testing.assert_allclose(x0, [r - 6371000.0, 174.24384 * DEG, lat, v, g, p, 5498.22], rtol=1e-12, atol=1e-12)
    # First order, the speed drops by omega r cos(lat) cos(gamma) sin(psi) (~ 400 m/s);
    # the remainder is second order, below (omega r cos lat)^2 / v.
    first_order = omega * r * math.cos(lat) * math.cos(g_i) * math.sin(p_i)
    assert 380.0 < first_order < 420.0
    assert abs((v_i - x0[3]) - first_order) < (omega * r * math.cos(lat)) ** 2 / x0[3]
    # Termination and controls from the file; the skip-out default is 10 km above entry.
    term = problem.termination
    assert float(term.altitude_m) == 5683.0 and float(term.speed_mps) == 119.67 and term.max_time_s == 2000.0
    assert float(term.skip_altitude_m) == pytest.approx(127270.0 + 10_000.0, abs=1e-6)
    np.testing.assert_allclose(problem.controls.bank.values_rad, np.radians([55.0, 65.0, 80.0, -70.0, -70.0]))
    assert float(problem.controls.bank.start) == 0.0 and float(problem.controls.bank.end) == 400.0


def test_stardust_equatorial_eastward_inertial_entry():
    problem = build_problem(load_config(CONFIGS / "stardust.toml"))
    x0 = np.asarray(problem.initial_state)
    omega, r, gamma_i = 7.2921159e-5, 6371000.0 + 135000.0, -8.2 * DEG
    # Due east on the equator: the transport speed omega r is all along the horizontal.
    up, east = 12900.0 * math.sin(gamma_i), 12900.0 * math.cos(gamma_i) - omega * r
    np.testing.assert_allclose(x0[3], math.hypot(up, east), rtol=1e-13)
    np.testing.assert_allclose(x0[4], math.atan2(up, east), rtol=1e-12)
    np.testing.assert_allclose(x0[5], math.pi / 2, rtol=1e-14)
    assert problem.settings.save_dt_s == 0.5


def test_msl_mars_inertial_entry():
    problem = build_problem(load_config(CONFIGS / "msl.toml"))
    x0 = np.asarray(problem.initial_state)
    assert float(problem.planet.radius_m) == 3397000.0 and float(problem.planet.mu_m3_s2) == 4.2828e13
    v, g, p = _relative_by_hand(6083.3, -15.4892 * DEG, 93.2065 * DEG, 3397000.0 + 125000.0, -3.9186 * DEG, 7.0882e-5)
    np.testing.assert_allclose(x0[3:6], [v, g, p], rtol=1e-12)
    np.testing.assert_allclose(x0[[0, 6]], [125000.0, 3300.0])
    # The Mars exponential preset with Sutton-Graves' Mars constant.
    np.testing.assert_allclose(float(problem.atmosphere.rho0_kg_m3), 0.0158)
    np.testing.assert_allclose(float(problem.vehicle.heating.k), 1.9027e-4)


def test_shuttle_relative_frame_and_overrides():
    cfg = load_config(CONFIGS / "shuttle_entry.toml")
    problem = build_problem(cfg)
    np.testing.assert_allclose(
        problem.initial_state, [79248.0, 0.0, 0.0, 7802.88, -1.0 * DEG, 90.0 * DEG, 92079.25], rtol=1e-14
    )
    assert float(problem.planet.omega_rad_s) == 0.0 and float(problem.planet.radius_m) == 6371203.92
    assert problem.settings.dynamics == "nonrotating"
    np.testing.assert_allclose([problem.controls.bank.lower_rad, problem.controls.bank.upper_rad], np.radians([-1.0, 90.0]))
    np.testing.assert_allclose(problem.controls.alpha.values_rad, [40.0 * DEG])
    # Without a span, single-node time schedules default to [0, max_time_s].
    assert float(problem.controls.bank.end) == 4000.0


def test_resolved_fills_defaults():
    cfg = load_config(CONFIGS / "msl.toml")  # no [simulation], no alpha_deg, no propulsion
    r = resolved(cfg)
    assert r["simulation"] == {"rtol": 1e-8, "atol": 1e-8, "save_dt_s": 1.0, "max_steps": 100_000}
    assert r["controls"]["independent"] == "time"
    assert r["controls"]["alpha_deg"] == {"values": [0.0], "lower": -90.0, "upper": 90.0, "optimise": False}
    assert r["controls"]["bank_deg"] == {"values": [30.0], "lower": -180.0, "upper": 180.0, "optimise": False}
    assert r["vehicle"]["propulsion"] == {"thrust_N": 0.0, "isp_s": 300.0, "thrust_angle_deg": 0.0}
    assert r["atmosphere"]["density_scale"] == 1.0
    assert r["dynamics"] == {"model": "rotating"}
    assert r["initial"]["frame"] == "inertial"
    assert r["constraints"] == {"max_load_factor_g": 15.0, "max_dynamic_pressure_Pa": 21000.0, "max_heat_rate_W_m2": 1.0e6}
    assert "source" not in r
    # The Shuttle config leaves initial.frame at its default.
    r = resolved(load_config(CONFIGS / "shuttle_entry.toml"))
    assert r["initial"]["frame"] == "relative"
    assert r["termination"]["altitude_m"] == 24384.0


def test_resolved_records_derived_defaults():
    r = resolved(load_config(CONFIGS / "msl.toml"))
    # What build_problem actually ran with: skip altitude h0 + 10 km, the controls span,
    # the initial mass.
    assert r["termination"]["skip_altitude_m"] == 135000.0
    assert r["controls"]["span"] == [0.0, 1000.0]
    assert r["initial"]["mass_kg"] == 3300.0


MINIMAL = {
    "vehicle": {"mass_kg": 100.0, "reference_area_m2": 1.0, "nose_radius_m": 0.5, "aero": {"drag_coefficient": 1.0}},
    "initial": {"altitude_m": 100e3, "speed_mps": 7000.0, "flight_path_deg": -3.0},
}


def _with(**tables):
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in MINIMAL.items()}
    data.update(tables)
    return parse_config(data)


def test_g0_overrides_mu():
    problem = build_problem(_with(planet={"preset": "earth", "g0_mps2": 9.81}))
    np.testing.assert_allclose(float(problem.planet.mu_m3_s2), 9.81 * 6371000.0**2, rtol=1e-15)
    np.testing.assert_allclose(float(problem.planet.g0_mps2), 9.81, rtol=1e-15)
    # With the radius overridden too, mu = g0 * (the overridden radius)^2.
    planet = build_problem(_with(planet={"preset": "mars", "radius_m": 3.4e6, "g0_mps2": 3.7})).planet
    np.testing.assert_allclose(float(planet.mu_m3_s2), 3.7 * 3.4e6**2, rtol=1e-15)
    assert planet_preset("earth", g0_mps2=9.81).mu_m3_s2 == problem.planet.mu_m3_s2
    with pytest.raises(ConfigError, match="mu_m3_s2 or g0_mps2"):
        _with(planet={"g0_mps2": 9.81, "mu_m3_s2": 3.9e14})


def test_skip_altitude_default_and_powered_flight():
    assert float(build_termination(_with()).skip_altitude_m) == 110e3
    powered = dict(MINIMAL["vehicle"], propulsion={"thrust_N": 1000.0})
    assert math.isinf(float(build_termination(_with(vehicle=powered)).skip_altitude_m))
    assert float(build_termination(_with(termination={"skip_altitude_m": 150e3})).skip_altitude_m) == 150e3
    with pytest.raises(ConfigError, match="skip_altitude_m"):
        _with(termination={"skip_altitude_m": 90e3})
    # initial.radius_m instead of altitude_m: altitude is radius - planet radius.
    initial = {"radius_m": 6471e3, "speed_mps": 7000.0, "flight_path_deg": -3.0}
    np.testing.assert_allclose(float(build_problem(_with(initial=initial)).initial_state[0]), 100e3, rtol=1e-15)


# The shipped Apollo 10 config's reproduction of the numbers before the library redesign
# (tests/data/baseline_results.json) is checked in test_executable_cache.py, on the flight
# of the command line that test runs anyway.
