"""The general equations of motion against an independent Cartesian integration.

`edla_jax.dynamics.rotating` (§1.3.4) is written in spherical coordinates and wind-axis
angles, where sign and trigonometry slips hide easily (the notes are an OCR'd PDF). Here
the same point-mass motion is written from first principles in vectors, in the
planet-fixed rotating frame (§1.3.2)::

    dr/dt = w
    dw/dt = F/m - mu r/|r|^3 - 2 omega x w - omega x (omega x r)
    dm/dt = -T / (g0 Isp)             (m dv/dt = F: no mass-rate momentum term)

with drag along -w, lift and the thrust's normal part along the banked normal, and is
integrated with scipy's DOP853, an integrator that shares no code with diffrax. The only
pieces shared with the library are the atmosphere, aerodynamics and control-schedule
*model objects* (they are inputs, not what is under test). The spherical state is
recovered with an independent conversion and compared with `simulate` (`rotating`).

Invariants of the same model (energy without rotation, the Jacobi-like integral with
rotation) and the inertial/relative velocity conversions of `frames` are tested too.
"""

import jax

jax.config.update("jax_enable_x64", True)

import dataclasses  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from edla_jax.models.aero import ConstantAero  # noqa: E402
from edla_jax.models.atmosphere import Exponential, Vacuum, mars_exponential  # noqa: E402
from edla_jax.simulation.controls import ControlSchedules, Schedule, constant_controls  # noqa: E402
from edla_jax.dynamics.frames import inertial_to_relative, relative_to_inertial  # noqa: E402
from edla_jax.models.heating import NoHeating  # noqa: E402
from edla_jax.models.planet import Planet, planet_preset  # noqa: E402
from edla_jax.simulation import (  # noqa: E402
    TrajectoryStatus,
    EntryProblem,
    SolverSettings,
    Termination,
    simulate,
)
from edla_jax.models.vehicle import Propulsion, Vehicle  # noqa: E402

DEG = np.pi / 180.0
G0_ISP = 9.80665  # standard gravity of the Isp definition (T = mdot g0 Isp), m/s^2

# Every comparison case flies the same span and uses the same solver settings, so that
# `simulate` compiles once per control-schedule shape (max_time_s and the settings are
# static) and the file stays fast.
SPAN_S = 150.0
SETTINGS = SolverSettings(dynamics="rotating", rtol=1e-10, atol=1e-10, save_dt_s=5.0, max_steps=100_000)
_simulate = jax.jit(simulate)

# Tolerances of the comparison. The library's Tsit5 runs at rtol = atol = 1e-10 per
# step; over the 50-500 steps of a case the global error is at most ~N * 1e-10 relative,
# and in practice (errors of alternating sign) ~1e-9 relative on h, v and ~1e-10 rad on
# the angles, saved points (dense output) included. The DOP853 reference runs at
# rtol = 1e-12, two orders more accurate, so it does not contribute. A 100x margin over
# the measured error leaves the bounds below; a modelling error -- a missing or
# mis-signed Coriolis (2 omega v ~ 1 m/s^2) or transport term, a wrong bank sign, a
# mass-rate term -- shifts v and h by 1e-4 to 1e-2 relative within 150 s, and the
# angles by 1e-5 rad or more, far outside them.
REL_TOL = 1e-7  # h, v, m
ANGLE_TOL_RAD = 1e-8  # lon, lat, gamma, psi


# ---------------------------------------------------------------------------------------
# Independent Cartesian model.


def _lvlh_axes(lon, lat):
    """Up, East, North unit vectors (planet-fixed Cartesian components) at (lon, lat)."""
    up = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    east = np.array([-np.sin(lon), np.cos(lon), 0.0])
    north = np.cross(up, east)
    return up, east, north


def to_cartesian(state, radius_m):
    """[h, lon, lat, v, gamma, psi, m] -> [r (3), w (3), m], planet-fixed frame."""
    h, lon, lat, v, gamma, psi, m = state
    up, east, north = _lvlh_axes(lon, lat)
    r = (radius_m + h) * up
    w = v * (np.sin(gamma) * up + np.cos(gamma) * np.sin(psi) * east + np.cos(gamma) * np.cos(psi) * north)
    return np.concatenate([r, w, [m]])


def from_cartesian(y, radius_m):
    """[r (3), w (3), m] -> [h, lon, lat, v, gamma, psi, m]."""
    r, w, m = y[:3], y[3:6], y[6]
    r_norm = np.linalg.norm(r)
    lat = np.arcsin(r[2] / r_norm)
    lon = np.arctan2(r[1], r[0])
    up, east, north = _lvlh_axes(lon, lat)
    v = np.linalg.norm(w)
    return np.array(
        [r_norm - radius_m, lon, lat, v, np.arcsin(w @ up / v), np.arctan2(w @ east, w @ north), m]
    )


def banked_normal(r, w, sigma):
    """Unit normal to w, rotated by the bank angle sigma about w.

    sigma = 0: the "up" normal, in the vertical plane containing r and w, pointing away
    from the planet. Sign: sigma > 0 must turn the heading towards smaller psi. For an
    eastbound vehicle at the equator (w along East, n0 = Up), smaller psi is North, and
    Up x East = North, so the rotated normal is n0 cos(sigma) + (n0 x w_hat) sin(sigma)
    (a rotation by -sigma about w_hat in the right-handed sense).
    """
    w_hat = w / np.linalg.norm(w)
    r_hat = r / np.linalg.norm(r)
    n0 = r_hat - (r_hat @ w_hat) * w_hat
    n0 = n0 / np.linalg.norm(n0)
    return np.cos(sigma) * n0 + np.sin(sigma) * np.cross(n0, w_hat)


def cartesian_vector_field(planet, atmosphere, vehicle, controls):
    """d[r, w, m]/dt of the point mass, planet-fixed rotating frame (§1.2, §1.3.2)."""
    radius = float(planet.radius_m)
    mu = float(planet.mu_m3_s2)
    omega = np.array([0.0, 0.0, float(planet.omega_rad_s)])
    area = float(vehicle.reference_area_m2)
    thrust = float(vehicle.propulsion.thrust_N)
    isp = float(vehicle.propulsion.isp_s)
    eps = float(vehicle.propulsion.thrust_angle_rad)
    aero = vehicle.aero

    # The model objects are evaluated in one small jitted function (only time-scheduled
    # controls are used here, so no spherical state is needed to evaluate them).
    @jax.jit
    def environment(t, altitude, speed):
        air = atmosphere(altitude)
        alpha, sigma = controls.alpha(t), controls.bank(t)
        cl, cd = aero(alpha, speed / air.speed_of_sound_mps)
        return jnp.stack([air.density_kg_m3, cl, cd, sigma])

    def field(t, y):
        r, w, m = y[:3], y[3:6], y[6]
        r_norm, speed = np.linalg.norm(r), np.linalg.norm(w)
        rho, cl, cd, sigma = np.asarray(environment(t, r_norm - radius, speed))
        q_s = 0.5 * rho * speed**2 * area
        along = w / speed
        normal = banked_normal(r, w, sigma)
        force = (thrust * np.cos(eps) - q_s * cd) * along + (thrust * np.sin(eps) + q_s * cl) * normal
        accel = force / m - mu * r / r_norm**3 - 2.0 * np.cross(omega, w) - np.cross(omega, np.cross(omega, r))
        return np.concatenate([w, accel, [-thrust / (G0_ISP * isp)]])

    return field


def schedule_kinks_s(controls, span_s=SPAN_S):
    """Interior nodes of the time schedules in (0, span): where the controls have kinks."""
    kinks = []
    for schedule in (controls.alpha, controls.bank):
        n = int(schedule.values_rad.shape[0])
        if schedule.independent == "time" and n > 1:
            nodes = np.linspace(float(schedule.start), float(schedule.end), n)[1:-1]
            kinks.extend(t for t in nodes if 0.0 < t < span_s)
    return sorted(kinks)


def cartesian_reference(case, t_eval, span_s=SPAN_S):
    """The case integrated in Cartesian vectors, as spherical states at t_eval, (N, 7).

    The integration restarts at every kink of a control schedule, so that the
    reference keeps its full order there (a step across a derivative discontinuity
    does not).
    """
    radius = float(case.planet.radius_m)
    field = cartesian_vector_field(case.planet, case.atmosphere, case.vehicle, case.controls)
    t_eval = np.asarray(t_eval, dtype=float)
    bounds = [0.0, *schedule_kinks_s(case.controls, span_s), span_s]
    y = to_cartesian(case.state0, radius)
    out = []
    for k, (t0, t1) in enumerate(zip(bounds[:-1], bounds[1:])):
        last = k == len(bounds) - 2
        inside = (t_eval >= t0) & ((t_eval <= t1) if last else (t_eval < t1))
        sol = solve_ivp(
            field, (t0, t1), y, method="DOP853", dense_output=True, rtol=1e-12, atol=1e-12
        )
        assert sol.success, sol.message
        out.extend(sol.sol(t) for t in t_eval[inside])
        y = sol.y[:, -1]
    return np.array([from_cartesian(state, radius) for state in out])


# ---------------------------------------------------------------------------------------
# Cases.


@dataclasses.dataclass
class Case:
    name: str
    planet: Planet
    atmosphere: object
    vehicle: Vehicle
    controls: ControlSchedules
    state0: np.ndarray  # [h_m, lon_rad, lat_rad, v_mps, gamma_rad, psi_rad, m_kg]


def _vehicle(mass, area, cl, cd, thrust=0.0, isp=300.0, eps=0.0):
    return Vehicle(mass, area, ConstantAero(cl, cd), NoHeating(), Propulsion(thrust, isp, eps))


def _state(h, lon_deg, lat_deg, v, gamma_deg, psi_deg, m):
    return np.array([h, lon_deg * DEG, lat_deg * DEG, v, gamma_deg * DEG, psi_deg * DEG, m])


EARTH = planet_preset("earth")
MARS = planet_preset("mars")
EARTH_AIR = Exponential(1.225, 7200.0)

CASES = [
    # Lifting entry, 40 deg N, heading 30 deg, positive bank: rotation at mid latitude,
    # every trigonometric factor of §1.3.4 away from 0 and 1.
    Case(
        "entry_40N_heading30_bank+60",
        EARTH,
        EARTH_AIR,
        _vehicle(5000.0, 12.0, 0.4, 1.2),
        constant_controls(0.0, 60.0 * DEG),
        _state(100e3, 17.0, 40.0, 7500.0, -2.0, 30.0, 5000.0),
    ),
    # Southern hemisphere, heading South-East, negative bank, higher L/D.
    Case(
        "entry_30S_heading135_bank-45",
        EARTH,
        EARTH_AIR,
        _vehicle(8000.0, 20.0, 0.6, 1.2),
        constant_controls(0.0, -45.0 * DEG),
        _state(90e3, -60.0, -30.0, 6500.0, -1.5, 135.0, 8000.0),
    ),
    # Equator, eastbound, positive bank: the bank must tilt the lift North (the sign
    # convention in its simplest geometry); Coriolis is largest here.
    Case(
        "entry_equator_east_bank+30",
        EARTH,
        EARTH_AIR,
        _vehicle(3000.0, 10.0, 0.3, 1.0),
        constant_controls(0.0, 30.0 * DEG),
        _state(85e3, 100.0, 0.0, 7000.0, -1.0, 90.0, 3000.0),
    ),
    # Mars, heading 250 deg (westward, towards South-West), bank reversal scheduled in
    # time (Schedule, piecewise linear, changes sign mid-flight).
    Case(
        "mars_heading250_bank_schedule",
        MARS,
        mars_exponential(),
        _vehicle(3300.0, 15.9, 0.35, 1.45),
        ControlSchedules(
            Schedule(jnp.array([0.0])),
            Schedule(jnp.array([70.0, 40.0, -20.0, -60.0, -30.0]) * DEG, 0.0, SPAN_S),
        ),
        _state(110e3, 137.0, 15.0, 5600.0, -10.0, 250.0, 3300.0),
    ),
    # Ascent-like gravity turn: thrust at an angle epsilon from the velocity, exponential
    # atmosphere, 2 t/s of mass flow (three quarters of the mass burnt), lift and bank.
    # h 2 -> 79 km, v 200 -> 3600 m/s, gamma 80 -> 12 deg.
    Case(
        "ascent_28N_heading80_thrust_eps-1_bank+15",
        EARTH,
        EARTH_AIR,
        _vehicle(4.0e5, 10.0, 0.05, 0.4, thrust=6.0e6, isp=300.0, eps=-1.0 * DEG),
        constant_controls(0.0, 15.0 * DEG),
        _state(2000.0, -80.6, 28.5, 200.0, 80.0, 80.0, 4.0e5),
    ),
    # Supersonic retropropulsion on Mars: thrust against the velocity (epsilon = 180 deg),
    # high southern latitude, heading 300 deg, negative bank.
    Case(
        "mars_retropropulsion_55S_heading300_bank-20",
        MARS,
        mars_exponential(),
        _vehicle(4000.0, 15.9, 0.3, 1.5, thrust=4.0e4, isp=220.0, eps=np.pi),
        constant_controls(0.0, -20.0 * DEG),
        _state(60e3, 20.0, -55.0, 3000.0, -5.0, 300.0, 4000.0),
    ),
]


def _problem(case, settings=SETTINGS, span=SPAN_S):
    # No event may end the run inside the span: ground at -inf, no skip-out.
    return EntryProblem(
        planet=case.planet,
        atmosphere=case.atmosphere,
        vehicle=case.vehicle,
        controls=case.controls,
        initial_state=jnp.asarray(case.state0),
        termination=Termination(altitude_m=-jnp.inf, speed_mps=0.0, skip_altitude_m=jnp.inf, max_time_s=span),
        settings=settings,
    )


def _wrap(angle):
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _compare(library, reference):
    """Max relative error of (h, v, m) and max absolute error of the angles, rad."""
    diff = library - reference
    rel = np.abs(diff[:, [0, 3, 6]]) / np.abs(reference[:, [0, 3, 6]])
    ang = np.abs(_wrap(diff[:, [1, 2, 4, 5]]))
    return rel.max(axis=0), ang.max(axis=0)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_rotating_matches_cartesian_integration(case):
    trajectory = _simulate(_problem(case))
    assert int(trajectory.status) == TrajectoryStatus.max_time
    assert bool(np.all(trajectory.valid))
    t = np.asarray(trajectory.t_s)
    reference = cartesian_reference(case, t)
    library = np.asarray(trajectory.state)[:, :7]
    # The final state is the one at max_time (an exact step end, not an interpolant).
    library = np.vstack([library, np.asarray(trajectory.final_state)[:7]])
    reference = np.vstack([reference, reference[-1]])
    t = np.append(t, float(trajectory.t_final_s))

    # The schedule case also checks that `simulate` steps onto the schedule's nodes,
    # where d(sigma)/dt jumps: an adaptive Tsit5 step straddling such a kink
    # underestimates its own error, and the global error grows ~100x at each node
    # (measured without it: 1.5e-8 rad in psi, 8e-8 relative in h).
    rel, ang = _compare(library, reference)
    assert np.all(rel < REL_TOL), f"relative error of (h, v, m): {rel}"
    assert np.all(ang < ANGLE_TOL_RAD), f"error of (lon, lat, gamma, psi), rad: {ang}"
    # The flight must actually exercise the dynamics (not a trivially short arc).
    assert np.ptp(reference[:, 3]) > 100.0


def test_cases_cover_the_physics():
    """The case list exercises what the comparison is meant to cover."""
    lat = [c.state0[2] for c in CASES]
    psi = [c.state0[5] % (2 * np.pi) for c in CASES]
    banks = np.concatenate([np.asarray(c.controls.bank.values_rad) for c in CASES])
    assert all(float(c.planet.omega_rad_s) > 0 for c in CASES)
    assert max(lat) > 35 * DEG and min(lat) < -25 * DEG
    assert sum(abs(p - np.pi / 2) > 20 * DEG for p in psi) >= 3
    assert banks.max() > 0 and banks.min() < 0
    assert any(int(c.controls.bank.values_rad.shape[0]) > 1 for c in CASES)
    thrusting = [c for c in CASES if float(c.vehicle.propulsion.thrust_N) > 0]
    assert any(
        0 < abs(float(c.vehicle.propulsion.thrust_angle_rad)) < np.pi / 2 and isinstance(c.atmosphere, Exponential)
        for c in thrusting
    )


def test_bank_sign_tilts_lift_north_for_eastbound_flight():
    """sigma > 0 turns an eastbound vehicle at the equator towards North (smaller psi),
    sigma < 0 towards South, in both the Cartesian model and the library."""
    case = CASES[2]
    assert case.state0[2] == 0.0 and case.state0[5] == 90.0 * DEG
    # At the equator, eastbound, neither Coriolis nor transport has a North-South
    # component: the latitude gained is the banked lift's.
    for sign in (1.0, -1.0):
        banked = dataclasses.replace(case, controls=constant_controls(0.0, sign * 30.0 * DEG))
        reference = cartesian_reference(banked, np.array([0.0, SPAN_S]))[-1]
        library = np.asarray(_simulate(_problem(banked)).final_state)
        for state in (reference, library):
            assert sign * state[2] > 1e-5  # rad (64 m): moved North for sigma > 0
            assert sign * (state[5] - 90.0 * DEG) < -1e-3  # heading towards smaller psi


def test_banked_normal_matches_section_1_3_3():
    """The normal derived above has the LVLH components written in §1.3.3,
    n = (cos(s) cos(g), -sin(s) cos(psi) - cos(s) sin(g) sin(psi),
    sin(s) sin(psi) - cos(s) sin(g) cos(psi)) in (Up, East, North)."""
    rng = np.random.default_rng(2)
    for _ in range(200):
        lon, lat = rng.uniform(-np.pi, np.pi), rng.uniform(-1.4, 1.4)
        gamma, psi, sigma = rng.uniform(-1.4, 1.4), rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi)
        y = to_cartesian([100e3, lon, lat, 7000.0, gamma, psi, 1.0], 6371e3)
        n = banked_normal(y[:3], y[3:6], sigma)
        up, east, north = _lvlh_axes(lon, lat)
        sg, cg, sp, cp, ss, cs = np.sin(gamma), np.cos(gamma), np.sin(psi), np.cos(psi), np.sin(sigma), np.cos(sigma)
        expected = cs * cg * up + (-ss * cp - cs * sg * sp) * east + (ss * sp - cs * sg * cp) * north
        np.testing.assert_allclose(n, expected, atol=1e-12)


# ---------------------------------------------------------------------------------------
# Invariants: vacuum, no thrust.

VACUUM_SPAN_S = 1000.0
VACUUM_SETTINGS = SolverSettings(dynamics="rotating", rtol=1e-10, atol=1e-10, save_dt_s=10.0, max_steps=100_000)


def _vacuum_arc(omega):
    planet = planet_preset("earth", omega_rad_s=omega)
    case = Case(
        "vacuum",
        planet,
        Vacuum(),
        _vehicle(1000.0, 10.0, 0.0, 0.0),
        constant_controls(0.0, 0.0),
        # A slightly elliptic orbital arc, climbing, 20 to 35 deg latitude.
        _state(200e3, 10.0, 20.0, 7900.0, 2.0, 60.0, 1000.0),
    )
    trajectory = _simulate(_problem(case, VACUUM_SETTINGS, VACUUM_SPAN_S))
    assert int(trajectory.status) == TrajectoryStatus.max_time
    x = np.asarray(trajectory.state)
    assert x[:, 0].min() > 100e3  # stays well above the ground (no event to stop it)
    return planet, x


def test_energy_conserved_without_rotation():
    planet, x = _vacuum_arc(0.0)
    mu, radius = float(planet.mu_m3_s2), float(planet.radius_m) + x[:, 0]
    energy = 0.5 * x[:, 3] ** 2 - mu / radius
    drift = np.max(np.abs(energy - energy[0])) / abs(energy[0])
    assert drift < 1e-9, drift
    # Not trivially conserved: kinetic and potential energy exchange a lot.
    assert np.ptp(0.5 * x[:, 3] ** 2) > 1e3 * drift * abs(energy[0])


def test_jacobi_integral_conserved_with_rotation():
    """In the rotating frame, with relative velocity, v^2/2 - mu/r - omega^2 r^2 cos^2(phi)/2
    is conserved (the Coriolis force does no work); v^2/2 - mu/r alone is not."""
    omega = 7.2921159e-5
    planet, x = _vacuum_arc(omega)
    mu, radius = float(planet.mu_m3_s2), float(planet.radius_m) + x[:, 0]
    energy = 0.5 * x[:, 3] ** 2 - mu / radius
    jacobi = energy - 0.5 * (omega * radius * np.cos(x[:, 2])) ** 2
    drift = np.max(np.abs(jacobi - jacobi[0])) / abs(jacobi[0])
    assert drift < 1e-9, drift
    assert np.max(np.abs(energy - energy[0])) / abs(energy[0]) > 1e-5


# ---------------------------------------------------------------------------------------
# frames: inertial <-> relative velocity.


def _random_frame_inputs(n=200, seed=0):
    rng = np.random.default_rng(seed)
    speed = rng.uniform(100.0, 12000.0, n)
    gamma = rng.uniform(-80.0, 80.0, n) * DEG
    psi = rng.uniform(-180.0, 180.0, n) * DEG
    radius = 6371e3 + rng.uniform(0.0, 200e3, n)
    lat = rng.uniform(-85.0, 85.0, n) * DEG
    lon = rng.uniform(-180.0, 180.0, n) * DEG
    return speed, gamma, psi, radius, lat, lon


def test_inertial_to_relative_matches_cartesian():
    """v_inertial = w + omega x r, with the inertial velocity's components taken in the
    same (planet-fixed, instantaneous) axes."""
    omega = 7.2921159e-5
    speed, gamma, psi, radius, lat, lon = _random_frame_inputs()
    out = np.array(inertial_to_relative(speed, gamma, psi, radius, lat, omega))
    for i in range(speed.size):
        y = to_cartesian([radius[i] - 6371e3, lon[i], lat[i], speed[i], gamma[i], psi[i], 1.0], 6371e3)
        r, v_inertial = y[:3], y[3:6]
        w = v_inertial - np.cross([0.0, 0.0, omega], r)
        expected = from_cartesian(np.concatenate([r, w, [1.0]]), 6371e3)[3:6]
        np.testing.assert_allclose(out[0, i], expected[0], rtol=1e-13)
        np.testing.assert_allclose(out[1, i], expected[1], atol=1e-13)
        assert abs(_wrap(out[2, i] - expected[2])) < 1e-12


def test_inertial_relative_round_trip():
    omega = 7.2921159e-5
    speed, gamma, psi, radius, lat, _ = _random_frame_inputs(seed=1)
    rel = inertial_to_relative(speed, gamma, psi, radius, lat, omega)
    back = np.array(relative_to_inertial(*rel, radius, lat, omega))
    np.testing.assert_allclose(back[0], speed, rtol=1e-13)
    np.testing.assert_allclose(back[1], gamma, atol=1e-13)
    np.testing.assert_allclose(_wrap(back[2] - psi), 0.0, atol=1e-12)
    # The relative speed differs from the inertial one by up to omega r cos(phi) ~ 465 m/s.
    assert np.max(np.abs(np.asarray(rel[0]) - speed)) > 100.0
