"""An oblate planet: J2 gravity against an independent Cartesian integration, the
ellipsoid's conversions against a published example, and the spherical limit.

The Cartesian reference writes the J2 acceleration in vectors in the planet-fixed frame
(the gradient of U = -(mu/r)[1 - J2 (a/r)^2 P2(z/r)]) with the Coriolis and centrifugal
terms, integrated by scipy's DOP853 (no code shared with diffrax or the spherical
equations); the geodetic example is Example 4 of the FFI n-vector page (Gade 2010,
"A Non-singular Horizontal Position Representation", J. Navigation 63(3)).
"""

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from edla_jax.models import ConstantAero, Exponential, NoHeating, Planet, Vacuum, Vehicle, planet_preset
from edla_jax.models.ellipsoid import geocentric_from_geodetic, geodetic_from_geocentric
from edla_jax.simulation import (
    EntryProblem,
    SolverSettings,
    Termination,
    TrajectoryStatus,
    constant_controls,
    flight_condition,
    simulate,
    simulate_fixed_step,
)

WGS84 = planet_preset("earth_wgs84")
A, F = 6378137.0, 1.0 / 298.257223563


def test_ffi_example_4_geodetic_to_ecef_and_back():
    """lat 1 deg, lon 2 deg, height 3 m on WGS 84 -> p_EB_E = [6373290.27721828,
    222560.20067474, 110568.82718179] m (published to 1e-8 m)."""
    r, lat_c = geocentric_from_geodetic(math.radians(1.0), 3.0, A, F)
    p, z = float(r) * math.cos(float(lat_c)), float(r) * math.sin(float(lat_c))
    lon = math.radians(2.0)
    expected = np.array([6373290.27721828, 222560.20067474, 110568.82718179])
    np.testing.assert_allclose([p * math.cos(lon), p * math.sin(lon), z], expected, atol=1e-3)
    radius = float(np.linalg.norm(expected))
    lat, height = geodetic_from_geocentric(radius, math.atan2(expected[2], math.hypot(*expected[:2])), A, F)
    assert abs(float(lat) - math.radians(1.0)) < 1e-9 and abs(float(height) - 3.0) < 1e-3


@pytest.mark.parametrize("lat_deg", [-89.5, -45.0, 0.0, 10.0, 60.0, 89.9])
@pytest.mark.parametrize("height_m", [-4000.0, 0.0, 120e3, 2e7])
def test_ellipsoid_round_trip(lat_deg, height_m):
    r, lat_c = geocentric_from_geodetic(math.radians(lat_deg), height_m, A, F)
    lat, h = geodetic_from_geocentric(r, lat_c, A, F)
    assert abs(float(lat) - math.radians(lat_deg)) < 1e-12 and abs(float(h) - height_m) < 1e-6


def test_spherical_limit_is_exact():
    """With J2 = 0 the gravity is mu/r^2 and has no northward part, and without a
    flattening the geodetic altitude and latitude are the state's: the spherical model."""
    sphere = planet_preset("earth")
    g, g_north = sphere.gravity_components_mps2(6.5e6, 0.7)
    assert float(g) == float(sphere.gravity_mps2(6.5e6)) and float(g_north) == 0.0
    h, lat = sphere.geodetic(1234.5, 0.7)
    assert (float(h), float(lat)) == (1234.5, 0.7)
    # The ellipsoid's conversion tends to it: at f = 0 it returns the sphere's values.
    lat_f0, h_f0 = geodetic_from_geocentric(6371e3 + 1234.5, 0.7, 6371e3, 0.0)
    assert abs(float(lat_f0) - 0.7) < 1e-15 and abs(float(h_f0) - 1234.5) < 1e-8


def _reference(planet: Planet, state0: np.ndarray, t_eval: np.ndarray) -> np.ndarray:
    """Planet-fixed positions (m) of a vacuum flight with J2, by DOP853 in vectors."""
    mu, a, j2, om = (float(x) for x in (planet.mu_m3_s2, planet.radius_m, planet.j2, planet.omega_rad_s))
    h, lon, lat, v, gamma, psi = state0[:6]
    up = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
    east = np.array([-math.sin(lon), math.cos(lon), 0.0])
    north = np.cross(up, east)
    r0 = (a + h) * up
    w0 = v * (math.sin(gamma) * up + math.cos(gamma) * (math.sin(psi) * east + math.cos(psi) * north))
    omega = np.array([0.0, 0.0, om])

    def rhs(_, y):
        r, w = y[:3], y[3:]
        rn = np.linalg.norm(r)
        zr2 = (r[2] / rn) ** 2
        j2_acc = -1.5 * j2 * mu * a * a / rn**5 * np.array([r[0] * (1 - 5 * zr2), r[1] * (1 - 5 * zr2),
                                                               r[2] * (3 - 5 * zr2)])
        acc = -mu * r / rn**3 + j2_acc - 2.0 * np.cross(omega, w) - np.cross(omega, np.cross(omega, r))
        return np.concatenate([w, acc])

    sol = solve_ivp(rhs, (0.0, t_eval[-1]), np.concatenate([r0, w0]), method="DOP853", rtol=1e-13, atol=1e-6,
                    t_eval=t_eval)
    return sol.y[:3].T


def test_j2_flight_matches_an_independent_cartesian_integration():
    """A 2,000 s vacuum flight at 300 km, inclined 50 deg, on the rotating WGS 84 Earth:
    positions agree to 1 m (J2 moves this orbit by ~10 km over the span, so a J2 term of
    the wrong size or sign is a thousand times outside)."""
    # In vacuum the ellipsoid plays no part: J2 alone (the flattening is static).
    planet = Planet(radius_m=WGS84.radius_m, mu_m3_s2=WGS84.mu_m3_s2, omega_rad_s=WGS84.omega_rad_s, j2=WGS84.j2)
    state0 = np.array([300e3, 0.3, math.radians(20.0), 7300.0, math.radians(1.0), math.radians(40.0), 1000.0])
    problem = EntryProblem(
        planet=planet, atmosphere=Vacuum(), vehicle=Vehicle(1000.0, 1.0, ConstantAero(0.0, 0.0), NoHeating()),
        controls=constant_controls(), initial_state=jnp.asarray(state0),
        termination=Termination(altitude_m=-jnp.inf, skip_altitude_m=jnp.inf, max_time_s=2000.0),
        settings=SolverSettings(dynamics="rotating", rtol=1e-12, atol=1e-9, save_dt_s=100.0),
    )
    flight = eqx.filter_jit(simulate)(problem)
    assert int(flight.status) == TrajectoryStatus.max_time
    t = np.asarray(flight.t_s)
    ref = _reference(planet, state0, t)
    states = np.asarray(flight.state)
    r = float(planet.radius_m) + states[:, 0]
    lib = np.stack([r * np.cos(states[:, 2]) * np.cos(states[:, 1]), r * np.cos(states[:, 2]) * np.sin(states[:, 1]),
                    r * np.sin(states[:, 2])], axis=1)
    assert np.max(np.linalg.norm(lib - ref, axis=1)) < 1.0
    # The same flight without J2 ends kilometres away: the comparison sees J2.
    spherical = _reference(Planet(radius_m=planet.radius_m, mu_m3_s2=planet.mu_m3_s2, omega_rad_s=planet.omega_rad_s),
                           state0, t)
    assert np.linalg.norm(spherical[-1] - ref[-1]) > 1e3


@pytest.mark.slow  # a flight of its own; the J2 flight against the Cartesian integration runs by default
def test_the_atmosphere_and_the_ground_are_above_the_ellipsoid():
    """Over the pole the ellipsoid lies 21.4 km inside the equatorial-radius sphere: the
    density is the atmosphere's at the geodetic altitude, and the ground event fires at
    geodetic altitude 0."""
    air = Exponential(rho0_kg_m3=1.225, scale_height_m=7200.0)
    vehicle = Vehicle(100.0, 1.0, ConstantAero(0.0, 1.0), NoHeating())
    lat = math.radians(80.0)
    state = jnp.array([20e3, 0.0, lat, 200.0, math.radians(-60.0), 0.0, 100.0])
    _, c = flight_condition(0.0, state, vehicle, constant_controls(), air, WGS84)
    h_geodetic, _ = WGS84.geodetic(20e3, lat)
    assert 20e3 + 20e3 < float(h_geodetic) < 20e3 + 21.4e3  # the surface is ~20.7 km below the sphere at 80 deg
    assert float(c.density_kg_m3) == pytest.approx(float(air(h_geodetic).density_kg_m3), rel=1e-14)
    problem = EntryProblem(
        planet=WGS84, atmosphere=air, vehicle=vehicle, controls=constant_controls(), initial_state=state,
        termination=Termination(altitude_m=0.0, max_time_s=3000.0), settings=SolverSettings(rtol=1e-9, atol=1e-9),
    )
    flight = eqx.filter_jit(simulate)(problem)
    assert int(flight.status) == TrajectoryStatus.altitude_reached
    h_end, _ = WGS84.geodetic(flight.final_state[0], flight.final_state[2])
    assert abs(float(h_end)) < 1e-6 and float(flight.final_state[0]) < -19e3
    with pytest.raises(ValueError, match="flattening"):
        simulate_fixed_step(problem, 1.0)
