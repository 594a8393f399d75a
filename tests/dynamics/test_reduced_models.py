"""The reduced equations of motion (§1.4) against the general one (§1.3.4) in their limits.

* ``nonrotating`` is ``rotating`` with omega = 0 (§1.4.4), to round-off;
* ``equatorial`` is ``rotating`` at phi = 0, psi = 90 deg, sigma = 0 (§1.4.2);
* ``free_flight`` is ``rotating`` with T = 0 (§1.4.1);
* ``flat`` (§1.4.5) drops the curvature term v^2/r of the non-rotating sphere; how
  large the dropped terms are -- transport omega^2 r, Coriolis 2 omega v, centrifugal
  v^2/r against g (§1.4.3, Fig. 1.1, §1.4.5) -- is measured here by differencing the
  models' vector fields, not by re-typing the formulas.
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from edla_jax.models.aero import ConstantAero  # noqa: E402
from edla_jax.models.atmosphere import USSA1976, Exponential  # noqa: E402
from edla_jax.simulation.controls import constant_controls  # noqa: E402
from edla_jax.dynamics import (  # noqa: E402
    GAMMA,
    LAT,
    LON,
    MASS,
    PSI,
    H,
    SpecificForce,
    V,
    equatorial,
    flat,
    free_flight,
    nonrotating,
    rotating,
)
from edla_jax.models.heating import NoHeating  # noqa: E402
from edla_jax.models.planet import planet_preset  # noqa: E402
from edla_jax.simulation import (  # noqa: E402
    TrajectoryStatus,
    EntryProblem,
    SolverSettings,
    Termination,
    simulate,
)
from edla_jax.models.vehicle import Propulsion, Vehicle  # noqa: E402

DEG = np.pi / 180.0
EARTH = planet_preset("earth")
EARTH_FIXED = planet_preset("earth", omega_rad_s=0.0)
OMEGA_EARTH = float(EARTH.omega_rad_s)

_simulate = jax.jit(simulate)


def _field(model, planet):
    """Batched vector field: (states (N, 7), force arrays (N,) x 4) -> (N, 7)."""

    def one(state, ft, fn, sigma, mdot):
        return model(state, SpecificForce(ft, fn, sigma, mdot), planet)

    return jax.jit(jax.vmap(one))


def _random_states(n, seed, h=(0.0, 150e3), v=(100.0, 8000.0), lat=(-80.0, 80.0), gamma=(-60.0, 60.0)):
    rng = np.random.default_rng(seed)
    states = np.column_stack(
        [
            rng.uniform(*h, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(*lat, n) * DEG,
            rng.uniform(*v, n),
            rng.uniform(*gamma, n) * DEG,
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(100.0, 1e4, n),
        ]
    )
    forces = (
        rng.uniform(-60.0, 30.0, n),  # (T cos eps - D)/m, m/s^2
        rng.uniform(-30.0, 30.0, n),  # (T sin eps + L)/m
        rng.uniform(-np.pi, np.pi, n),  # bank
        rng.uniform(-50.0, 0.0, n),  # dm/dt, kg/s
    )
    return jnp.asarray(states), tuple(jnp.asarray(f) for f in forces)


def _assert_fields_close(a, b, rtol):
    """Per-component comparison with a tolerance relative to that component's size."""
    a, b = np.asarray(a), np.asarray(b)
    scale = np.max(np.abs(b), axis=0) + 1e-300
    err = np.max(np.abs(a - b), axis=0) / scale
    assert np.all(err < rtol), f"relative differences per derivative: {err}"
    return err


# ---------------------------------------------------------------------------------------
# nonrotating == rotating with omega = 0


def test_nonrotating_is_rotating_without_rotation():
    states, forces = _random_states(2000, seed=0)
    # Round-off only: the two are written differently (tan(phi) against sin/cos).
    reduced = _field(nonrotating, EARTH_FIXED)(states, *forces)
    general = _field(rotating, EARTH_FIXED)(states, *forces)
    _assert_fields_close(reduced, general, 1e-13)
    # ... and the rotation terms are not negligible for the same states on the real Earth.
    diff = np.abs(np.asarray(_field(rotating, EARTH)(states, *forces) - _field(nonrotating, EARTH)(states, *forces)))
    assert np.max(diff[:, V]) > 1e-2 and np.max(diff[:, GAMMA]) > 1e-6


# One span and one set of solver settings for every integration (max_time_s and the
# settings are static): the same as tests/test_dynamics_cartesian.py, whose compiled
# `simulate` the "rotating" run here reuses when both files run in one session.
SPAN_S = 150.0


def _problem(planet, state0, dynamics, atmosphere, vehicle, bank_rad):
    return EntryProblem(
        planet=planet,
        atmosphere=atmosphere,
        vehicle=vehicle,
        controls=constant_controls(0.0, bank_rad),
        initial_state=jnp.asarray(state0),
        termination=Termination(altitude_m=-jnp.inf, speed_mps=0.0, skip_altitude_m=jnp.inf, max_time_s=SPAN_S),
        settings=SolverSettings(dynamics=dynamics, rtol=1e-10, atol=1e-10, save_dt_s=5.0, max_steps=100_000),
    )


def test_nonrotating_integration_matches_rotating_without_rotation():
    state0 = np.array([90e3, 0.3, 40.0 * DEG, 7000.0, -2.0 * DEG, 30.0 * DEG, 5000.0])
    vehicle = Vehicle(5000.0, 12.0, ConstantAero(0.4, 1.2), NoHeating(), Propulsion(1.0e4, 300.0, 0.1))
    air = Exponential(1.225, 7200.0)
    runs = [
        _simulate(_problem(EARTH_FIXED, state0, model, air, vehicle, 50.0 * DEG))
        for model in ("rotating", "nonrotating")
    ]
    assert all(int(r.status) == TrajectoryStatus.max_time for r in runs)
    a, b = (np.asarray(r.state)[:, :7] for r in runs)
    # Same equations up to round-off, same adaptive steps: agreement far below the
    # integration tolerance (1e-10).
    np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-11)
    assert np.ptp(a[:, V]) > 50.0 and np.ptp(a[:, PSI]) > 1e-3


# ---------------------------------------------------------------------------------------
# equatorial == rotating at phi = 0, psi = 90 deg, sigma = 0


def _equatorial_states(n, seed):
    states, (ft, fn, _, mdot) = _random_states(n, seed)
    states = states.at[:, LAT].set(0.0).at[:, PSI].set(np.pi / 2)
    return states, ft, fn, mdot


def test_equatorial_is_rotating_in_the_equatorial_plane():
    states, ft, fn, mdot = _equatorial_states(2000, seed=1)
    zero = jnp.zeros_like(ft)
    general = np.asarray(_field(rotating, EARTH)(states, ft, fn, zero, mdot))
    reduced = np.asarray(_field(equatorial, EARTH)(states, ft, fn, zero, mdot))
    # All seven derivatives: dlat/dt and dpsi/dt vanish in the general model too (up to
    # cos(pi/2) = 6e-17 in float64).
    for i in (H, LON, V, GAMMA, MASS):
        np.testing.assert_allclose(reduced[:, i], general[:, i], rtol=1e-13, atol=0.0)
    assert np.all(reduced[:, [LAT, PSI]] == 0.0)
    np.testing.assert_allclose(general[:, LAT], 0.0, atol=1e-19)
    np.testing.assert_allclose(general[:, PSI], 0.0, atol=1e-19)


def test_equatorial_with_bank_keeps_the_in_plane_part():
    """With sigma != 0 the general model leaves the plane (dpsi/dt != 0); the reduced one
    keeps the in-plane motion exact at that instant and drops the lateral part."""
    states, ft, fn, mdot = _equatorial_states(500, seed=2)
    sigma = jnp.full_like(ft, 40.0 * DEG)
    general = np.asarray(_field(rotating, EARTH)(states, ft, fn, sigma, mdot))
    reduced = np.asarray(_field(equatorial, EARTH)(states, ft, fn, sigma, mdot))
    for i in (H, LON, V, GAMMA, MASS):
        np.testing.assert_allclose(reduced[:, i], general[:, i], rtol=1e-13, atol=0.0)
    assert np.min(np.abs(general[:, PSI])) > 0.0


# ---------------------------------------------------------------------------------------
# free_flight == rotating with T = 0


def test_free_flight_is_rotating_without_thrust():
    states, (ft, fn, sigma, mdot) = _random_states(2000, seed=3)
    zero = jnp.zeros_like(mdot)
    general = np.asarray(_field(rotating, EARTH)(states, ft, fn, sigma, zero))
    reduced = np.asarray(_field(free_flight, EARTH)(states, ft, fn, sigma, zero))
    np.testing.assert_array_equal(reduced, general)
    # A mass rate handed to free_flight is ignored; with m dv/dt = f it enters no other
    # derivative of the general model either.
    reduced_mdot = np.asarray(_field(free_flight, EARTH)(states, ft, fn, sigma, mdot))
    general_mdot = np.asarray(_field(rotating, EARTH)(states, ft, fn, sigma, mdot))
    np.testing.assert_array_equal(reduced_mdot, general)
    np.testing.assert_array_equal(np.delete(general_mdot, MASS, axis=1), np.delete(general, MASS, axis=1))


# ---------------------------------------------------------------------------------------
# flat vs the spherical models, and the size of the terms dropped (§1.4.3-1.4.5)


def test_flat_drops_exactly_the_curvature_terms():
    """omega = 0: flat and nonrotating share dh/dt, dv/dt and dm/dt; dgamma/dt differs by
    the centrifugal v cos(gamma)/r, dpsi/dt by the convergence of the meridians
    v cos(gamma) sin(psi) tan(phi)/r (a property of the heading coordinate, not an
    acceleration: both are zero for straight flight on the flat and great-circle flight
    on the sphere)."""
    states, forces = _random_states(2000, seed=4, h=(0.0, 15e3), v=(200.0, 800.0))
    sphere = np.asarray(_field(nonrotating, EARTH_FIXED)(states, *forces))
    plane = np.asarray(_field(flat, EARTH_FIXED)(states, *forces))
    x = np.asarray(states)
    r = float(EARTH_FIXED.radius_m) + x[:, H]
    for i in (H, V, MASS):
        np.testing.assert_allclose(plane[:, i], sphere[:, i], rtol=1e-14, atol=0.0)
    centrifugal = x[:, V] * np.cos(x[:, GAMMA]) / r
    np.testing.assert_allclose(sphere[:, GAMMA] - plane[:, GAMMA], centrifugal, rtol=1e-8)
    meridians = centrifugal * np.sin(x[:, PSI]) * np.tan(x[:, LAT])
    np.testing.assert_allclose(sphere[:, PSI] - plane[:, PSI], meridians, rtol=1e-7, atol=1e-15)


def _wind_axes_difference(model_a, model_b, planet, states, forces):
    """Acceleration of model a minus model b, in wind axes (t, n_vertical, n_lateral):
    (d v_dot, v d gamma_dot, v cos(gamma) d psi_dot), m/s^2 -- the components of
    d(dw/dt) when both see the same state and force."""
    a = np.asarray(_field(model_a, planet)(states, *forces))
    b = np.asarray(_field(model_b, planet)(states, *forces))
    x = np.asarray(states)
    v, cg = x[:, V], np.cos(x[:, GAMMA])
    return np.column_stack([a[:, V] - b[:, V], v * (a[:, GAMMA] - b[:, GAMMA]), v * cg * (a[:, PSI] - b[:, PSI])])


def _grid_states(speeds_of_h, heights, lats_deg, gammas_deg, psis_deg):
    rows = []
    for h in heights:
        for v in speeds_of_h(h):
            for lat in lats_deg:
                for gamma in gammas_deg:
                    for psi in psis_deg:
                        rows.append([h, 0.3, lat * DEG, v, gamma * DEG, psi * DEG, 1000.0])
    states = jnp.asarray(np.array(rows))
    n = states.shape[0]
    rng = np.random.default_rng(5)  # the force cancels in every difference; any will do
    forces = tuple(jnp.asarray(rng.uniform(-20.0, 20.0, n)) for _ in range(3)) + (jnp.zeros(n),)
    return states, forces


def _apparent_terms(states, forces):
    """(transport, Coriolis, centrifugal) magnitudes per state, m/s^2, and local g.

    rotating - nonrotating is transport + Coriolis, affine in v at fixed angles
    (transport independent of v, Coriolis linear): Coriolis(v) = D(2v) - D(v),
    transport = 2 D(v) - D(2v). nonrotating - flat (omega = 0) in the vertical plane is
    the centrifugal term. g is read off the flat model: v dgamma/dt = f_n cos(sigma) - g
    cos(gamma).
    """
    x2 = states.at[:, V].multiply(2.0)
    d1 = _wind_axes_difference(rotating, nonrotating, EARTH, states, forces)
    d2 = _wind_axes_difference(rotating, nonrotating, EARTH, x2, forces)
    transport = np.linalg.norm(2.0 * d1 - d2, axis=1)
    coriolis = np.linalg.norm(d2 - d1, axis=1)
    centrifugal = np.abs(_wind_axes_difference(nonrotating, flat, EARTH_FIXED, states, forces)[:, 1])
    x = np.asarray(states)
    plane = np.asarray(_field(flat, EARTH_FIXED)(states, *forces))
    ft, fn, sigma, _ = (np.asarray(f) for f in forces)
    g = (fn * np.cos(sigma) - x[:, V] * plane[:, GAMMA]) / np.cos(x[:, GAMMA])
    return transport, coriolis, centrifugal, g


LOW_ALTITUDES_M = np.linspace(0.0, 15e3, 4)
LATS_DEG = (0.0, 30.0, -50.0, 75.0)
GAMMAS_DEG = (-45.0, 0.0, 30.0)
PSIS_DEG = tuple(range(0, 360, 30))


def _speeds_up_to_mach(mach_max):
    def speeds(h):
        a = float(USSA1976()(h).speed_of_sound_mps)
        return a * np.linspace(0.1, mach_max, 12)

    return speeds


def test_apparent_term_extraction_is_exact():
    """The differencing recovers omega^2 r cos(phi), 2 omega |v x k| and v^2 cos(gamma)/r."""
    states, forces = _grid_states(_speeds_up_to_mach(3.0), LOW_ALTITUDES_M, LATS_DEG, GAMMAS_DEG, PSIS_DEG)
    transport, coriolis, centrifugal, g = _apparent_terms(states, forces)
    x = np.asarray(states)
    r = float(EARTH.radius_m) + x[:, H]
    np.testing.assert_allclose(transport, OMEGA_EARTH**2 * r * np.cos(x[:, LAT]), rtol=1e-6)
    # |omega x w| = omega v sqrt(1 - (w_hat . k)^2); w_hat . k = sin(g) sin(phi) + cos(g) cos(psi) cos(phi)
    w_dot_k = np.sin(x[:, GAMMA]) * np.sin(x[:, LAT]) + np.cos(x[:, GAMMA]) * np.cos(x[:, PSI]) * np.cos(x[:, LAT])
    np.testing.assert_allclose(coriolis, 2 * OMEGA_EARTH * x[:, V] * np.sqrt(1 - w_dot_k**2), rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(centrifugal, x[:, V] ** 2 * np.cos(x[:, GAMMA]) / r, rtol=1e-8)
    np.testing.assert_allclose(g, float(EARTH.mu_m3_s2) / r**2, rtol=1e-10)


def test_apparent_accelerations_below_1pct_of_g_at_low_speed():
    """§1.4.5: at low speed and altitude (h < 15 km) the apparent accelerations are below
    1% of g. Measured on a grid of altitudes, latitudes, flight-path angles and headings,
    this holds up to M = 1.9 (v < 650 m/s); see the next test for M = 3."""
    states, forces = _grid_states(_speeds_up_to_mach(1.9), LOW_ALTITUDES_M, LATS_DEG, GAMMAS_DEG, PSIS_DEG)
    transport, coriolis, centrifugal, g = _apparent_terms(states, forces)
    assert np.max(transport / g) < 0.01
    assert np.max(coriolis / g) < 0.01
    assert np.max(centrifugal / g) < 0.01


def test_apparent_accelerations_up_to_mach_3():
    """§1.4.5 says "M < 3, h < 15 km: all the apparent forces below 1% of g". The transport
    term is (0.35%), but at M = 3 (v = 885-1020 m/s) the Coriolis term reaches 1.5% of g
    (2 omega v, horizontal flight across the axis) and the centrifugal v^2/r 1.7%: the 1%
    holds only to about M = 2 (Coriolis: v < 0.01 g/(2 omega) = 673 m/s). Below 2% holds."""
    states, forces = _grid_states(_speeds_up_to_mach(3.0), LOW_ALTITUDES_M, LATS_DEG, GAMMAS_DEG, PSIS_DEG)
    transport, coriolis, centrifugal, g = _apparent_terms(states, forces)
    assert np.max(transport / g) < 0.01
    assert 0.01 < np.max(coriolis / g) < 0.02
    assert 0.01 < np.max(centrifugal / g) < 0.02


def test_centrifugal_equals_gravity_at_orbital_speed():
    """Fig. 1.1 / §1.4.3: the centrifugal term equals g at v = v_orb (and horizontal flight
    on a non-rotating sphere without forces then keeps gamma = 0: a circular orbit)."""
    heights = np.array([0.0, 20e3, 120e3, 400e3])
    v_orb = np.sqrt(float(EARTH.mu_m3_s2) / (float(EARTH.radius_m) + heights))
    states = jnp.asarray(np.array([[h, 0.3, 0.4, v, 0.0, 1.0, 1000.0] for h, v in zip(heights, v_orb)]))
    forces = tuple(jnp.zeros(heights.size) for _ in range(4))
    _, _, centrifugal, g = _apparent_terms(states, forces)
    np.testing.assert_allclose(centrifugal, g, rtol=1e-13)
    sphere = np.asarray(_field(nonrotating, EARTH_FIXED)(states, *forces))
    np.testing.assert_allclose(sphere[:, GAMMA] * v_orb, 0.0, atol=1e-13 * g.max())


def test_figure_1_1_at_20_km():
    """Fig. 1.1 (20 km) and §1.4.3-1.4.4: the variation of g from g0 and the transport term
    are below 1% of g; for v < 0.1 v_orb the Coriolis term (at its largest, flight across
    the axis) exceeds the centrifugal one, which takes over above ~0.12 v_orb."""
    h = 20e3
    v_orb = np.sqrt(float(EARTH.mu_m3_s2) / (float(EARTH.radius_m) + h))
    speeds = v_orb * np.array([0.02, 0.05, 0.1, 0.2, 0.5])
    states, forces = _grid_states(lambda _: speeds, [h], LATS_DEG, (0.0,), PSIS_DEG)
    transport, coriolis, centrifugal, g = _apparent_terms(states, forces)
    ground, _ = _grid_states(lambda _: speeds, [0.0], LATS_DEG, (0.0,), PSIS_DEG)
    g0 = _apparent_terms(ground, forces)[3]
    assert np.max(np.abs(g - g0) / g) < 0.01
    assert np.max(transport / g) < 0.01
    v = np.asarray(states)[:, V]
    for fraction in (0.02, 0.05, 0.1, 0.2, 0.5):
        at = np.isclose(v, fraction * v_orb)
        if fraction <= 0.1:
            assert coriolis[at].max() > centrifugal[at].max()
        else:
            assert coriolis[at].max() < centrifugal[at].max()


def test_flat_integration_close_to_sphere_at_low_speed():
    """A low, slow glide (h 7.5-10.2 km, v 400-500 m/s, omega = 0): flat and non-rotating
    sphere differ by what the dropped centrifugal term v^2/r (0.4% of g) accumulates.

    The flight-path angle difference starts as the integral of v cos(gamma)/r; lift
    then feeds it back (the phugoid: a lower flight-path angle flies into denser air,
    more lift), so later it oscillates, bounded by that integral. v and h differ by far
    less than 1% of what gravity alone does over the same time (g t and g t^2/2).
    """
    state0 = np.array([10e3, 0.0, 40.0 * DEG, 500.0, 0.0, 45.0 * DEG, 5000.0])
    vehicle = Vehicle(5000.0, 5.0, ConstantAero(0.3, 0.03), NoHeating(), Propulsion())
    air = Exponential(1.225, 7200.0)
    sphere, plane = (
        _simulate(_problem(EARTH_FIXED, state0, model, air, vehicle, 20.0 * DEG)) for model in ("nonrotating", "flat")
    )
    assert int(sphere.status) == int(plane.status) == TrajectoryStatus.max_time
    t = np.asarray(sphere.t_s)
    xs, xp = np.asarray(sphere.state), np.asarray(plane.state)
    assert np.all(xs[:, H] < 15e3) and np.all(xs[:, V] < 2.0 * 295.0)  # h < 15 km, M < 2
    g0 = float(EARTH_FIXED.g0_mps2)

    rate = xs[:, V] * np.cos(xs[:, GAMMA]) / (float(EARTH_FIXED.radius_m) + xs[:, H])
    accumulated = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    d_gamma = xs[:, GAMMA] - xp[:, GAMMA]
    early = (t > 0) & (t <= 10.0)
    np.testing.assert_allclose(d_gamma[early], accumulated[early], rtol=0.05)
    assert d_gamma[early][-1] > 1e-5  # rad: the term is there and visible
    assert np.all(np.abs(d_gamma[1:]) <= accumulated[1:])

    assert np.all(np.abs(xs[1:, V] - xp[1:, V]) < 0.01 * g0 * t[1:])
    assert np.all(np.abs(xs[1:, H] - xp[1:, H]) < 0.01 * 0.5 * g0 * t[1:] ** 2)
