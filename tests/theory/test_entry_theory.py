"""Chapter 2 closed forms (edla_jax.entry_theory) against independent derivations: scipy
quadrature, root finding, maximisation and ODE integration of the simplified equations of
§2.3–2.6 (not the closed forms' own algebra), the project's equations of motion, and
central finite differences for the gradients."""

import jax
import jax.numpy as jnp
import numpy as np

from edla_jax.simulation import TrajectoryStatus
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq, minimize_scalar

from edla_jax.theory import entry_theory as et
from edla_jax.models.atmosphere import USSA1976, Exponential, Isothermal
from edla_jax.models.atmosphere import scale_height_m as density_scale_height_m
from edla_jax.dynamics import SpecificForce, nonrotating, rotating
from edla_jax.theory.entry_theory import numeric as nm
from edla_jax.models.heating import SuttonGraves
from edla_jax.models.planet import EARTH

RH = 900.0  # r/H, the notes' Earth average
DEG = np.pi / 180.0


def rel(a, b):
    return abs(float(a) / float(b) - 1.0)


# ---------------------------------------------------------------------------------------
# §2.3: nondimensional variables and loads, against the dimensional definitions
# ---------------------------------------------------------------------------------------


def test_loads_in_z_u_equal_their_dimensional_definitions():
    rho, v, gamma, m, S, cd, cl, rn = 3e-4, 6500.0, -0.1, 900.0, 4.0, 1.3, 0.4, 0.8
    r, H = 6371e3 + 55e3, 7000.0
    g = float(EARTH.mu_m3_s2) / r**2
    z = et.altitude_variable(rho, m, S, cd, r, H)
    u = et.speed_variable(v, g, r)
    np.testing.assert_allclose(et.density_from_altitude_variable(z, m, S, cd, r, H), rho, rtol=1e-14)
    np.testing.assert_allclose(et.speed_from_speed_variable(u, g, r), v, rtol=1e-14)
    drag, lift = 0.5 * rho * v**2 * S * cd, 0.5 * rho * v**2 * S * cl
    # -dv/dt/g from the project's equations of motion (non-rotating), not from §2.3.
    planet = EARTH.__class__(radius_m=6371e3, mu_m3_s2=EARTH.mu_m3_s2, omega_rad_s=0.0)
    state = jnp.array([55e3, 0.0, 0.0, v, gamma, 1.0, m])
    force = SpecificForce(jnp.asarray(-drag / m), jnp.asarray(lift / m), jnp.asarray(0.0), jnp.asarray(0.0))
    v_dot = nonrotating(state, force, planet)[3]
    np.testing.assert_allclose(et.tangential_deceleration_g(z, u, r / H, gamma), -v_dot / g, rtol=1e-12)
    np.testing.assert_allclose(et.load_factor_g(z, u, r / H, cl / cd), np.hypot(lift, drag) / (m * g), rtol=1e-12)
    np.testing.assert_allclose(et.dynamic_pressure_Pa(z, u, r / H, m, S, cd, g), 0.5 * rho * v**2, rtol=1e-12)
    cf = 0.01
    np.testing.assert_allclose(et.average_heat_flux_W_m2(z, u, cf, m, S, cd, g, r, H), 0.25 * cf * rho * v**3, rtol=1e-12)
    # Heat flux: the planet x vehicle x trajectory product of §2.3 equals Sutton-Graves when
    # K = k sqrt(rho0) (g r)^(3/2) and the reference radius is the r of Z and u.
    rho0, k = 1.225, 1.7415e-4
    K = et.chapman_constant(k, rho0, np.sqrt(g * r))
    q = et.heat_flux_W_m2(z, u, et.heat_flux_planet_factor(K, rho0, r, H), et.heat_vehicle_factor(m, rn, S, cd))
    np.testing.assert_allclose(q, SuttonGraves(k=k, nose_radius_m=rn)(rho, v, 0.0, 0.0), rtol=1e-12)
    # Altitude from Z in the exponential atmosphere (r ~ r0 inside sqrt(rH), as the notes).
    z_at_h = et.altitude_variable(rho0 * np.exp(-40e3 / H), m, S, cd, r, H)
    z0 = et.altitude_variable(rho0, m, S, cd, r, H)
    np.testing.assert_allclose(et.altitude_from_altitude_variable(z_at_h, z0, H), 40e3, rtol=1e-12)


def test_heat_load_factor_product_equals_direct_ballistic_integral():
    """(planet factor)(vehicle factor) Qbar of §2.3 with Qbar through erf (§2.7.2) against the
    directly integrated Allen–Eggers heat load k v_E^2 sqrt(pi H beta/(R_n |sin g|)) erf(.).
    The planet constants (g0, r0, rho0) must cancel: two different sets give the same load."""
    vE, gam, H, m, S, cd, rn, k, vF = 7800.0, -25 * DEG, 7100.0, 1200.0, 3.0, 1.4, 0.5, 1.7415e-4, 2500.0
    direct = et.ballistic_heat_load_J_m2(vE, gam, H, m / (S * cd), rn, k, vF)
    for rho0, r0, g0 in ((1.225, 6371e3, 9.82), (0.02, 3397e3, 3.71)):
        uE = vE**2 / (g0 * r0)
        zF = et.ballistic_altitude_variable(vF / vE, r0 / H, gam)
        qbar = et.ballistic_heat_load_bar(zF, uE, r0 / H, gam)
        K = et.chapman_constant(k, rho0, np.sqrt(g0 * r0))
        load = et.heat_load_J_m2(qbar, et.heat_load_planet_factor(K, rho0, r0, H, g0), et.heat_vehicle_factor(m, rn, S, cd))
        np.testing.assert_allclose(load, direct, rtol=1e-12)
    # and the direct form against scipy quadrature of int k sqrt(rho/Rn) v^3 dt, with
    # dt = dv / (-D/m) and rho(v) from the Allen–Eggers solution
    beta = m / (S * cd)
    rho_of_v = lambda v: 2 * beta * np.sin(gam) * np.log(v / vE) / H
    integrand = lambda v: k * np.sqrt(rho_of_v(v) / rn) * v**3 / (rho_of_v(v) * v**2 / (2 * beta))
    np.testing.assert_allclose(quad(integrand, vF, vE, limit=200)[0], direct, rtol=1e-8)


# ---------------------------------------------------------------------------------------
# §2.2: scale height
# ---------------------------------------------------------------------------------------


def test_scale_height_from_temperature_matches_density_derivative():
    """H from the temperature profile (§2.2) against H = -rho/(drho/dh) of the density models
    (autodiff of rho): isothermal, exponential and the US Standard Atmosphere 1976."""
    iso = Isothermal(rho0_kg_m3=1.225, temperature_K=240.0, radius_m=6371e3, g0_mps2=9.81, gas_constant_J_kgK=287.05)
    h = jnp.linspace(0.0, 120e3, 13)
    np.testing.assert_allclose(
        et.isothermal_scale_height_m(240.0, h, 6371e3, 9.81, 287.05), density_scale_height_m(iso, h), rtol=1e-12
    )
    # g H = R T exactly constant in the isothermal atmosphere
    g = 9.81 * (6371e3 / (6371e3 + h)) ** 2
    np.testing.assert_allclose(g * et.isothermal_scale_height_m(240.0, h, 6371e3, 9.81, 287.05), 287.05 * 240.0, rtol=1e-13)
    np.testing.assert_allclose(et.constant_scale_height_m(7200.0, h), density_scale_height_m(Exponential(1.225, 7200.0), h))
    # inside each USSA layer (not on a boundary, where dT/dh jumps)
    h = jnp.array([1e3, 5e3, 15e3, 25e3, 40e3, 49e3, 60e3, 75e3, 85e3])
    np.testing.assert_allclose(et.ussa1976_scale_height_m(h), density_scale_height_m(USSA1976(), h), rtol=1e-9)
    assert np.isnan(float(et.ussa1976_scale_height_m(90e3)))


def test_earth_radius_over_scale_height_in_the_notes_range():
    """§2.3: for the Earth r/H lies between 750 and 1300, 900 on average. The USSA 1976 gives
    733 to 1082 from 9 km to 86 km (the minimum, below the notes' 750, just above the
    stratopause, where the -2.8 K/km lapse rate of the warm mesosphere lengthens H), with a
    mean of 927, within 5% of 900; below 9 km the troposphere's lapse rate makes H larger still
    (r/H ~ 612 at sea level)."""
    h = jnp.linspace(9e3, 86e3, 300)
    rh = (6371e3 + h) / et.ussa1976_scale_height_m(h)
    assert 730.0 < float(rh.min()) < 750.0 and float(rh.max()) < 1300.0
    assert abs(float(rh.mean()) / 900.0 - 1.0) < 0.05
    assert 600.0 < float(6371e3 / et.ussa1976_scale_height_m(0.0)) < 620.0


# ---------------------------------------------------------------------------------------
# §2.5: equilibrium glide
# ---------------------------------------------------------------------------------------


def _glide_rhs(u, z, gamma, rh, e):
    """The small-angle nondimensional equations of §2.5 (d/dtheta of u, Z, gamma)."""
    du = -2 * z * u * np.sqrt(rh) - (2 - u) * gamma
    dz = -rh * z * gamma
    dg = np.sqrt(rh) * e * z + 1 - 1 / u
    return du, dz, dg


@pytest.mark.parametrize("e", [0.5, 2.0, 5.0])
def test_glide_zbar_is_the_root_of_dgamma_dtheta(e):
    for u in (0.05, 0.3, 0.7, 0.95):
        root = brentq(lambda z, u=u: _glide_rhs(u, z, 0.0, RH, e)[2], 1e-12, 1e3, xtol=1e-15, rtol=1e-14)
        np.testing.assert_allclose(et.glide_altitude_variable(u, RH, e), root, rtol=1e-12)
        np.testing.assert_allclose(et.glide_speed_variable(root, RH, e), u, rtol=1e-12)


@pytest.mark.parametrize("e", [1.0, 3.0])
def test_glide_flight_path_angle_makes_the_equations_follow_zbar(e):
    """gamma(u) is the angle for which the slope du/dZ of the §2.5 equations equals the slope
    of the equilibrium curve Zbar(u) (taken here by central differences)."""
    for u in (0.1, 0.5, 0.9):
        zbar = float(et.glide_altitude_variable(u, RH, e))
        dzbar_du = (float(et.glide_altitude_variable(u + 1e-6, RH, e)) - float(et.glide_altitude_variable(u - 1e-6, RH, e))) / 2e-6

        def mismatch(gamma, u=u, zbar=zbar, slope=dzbar_du):
            du, dz, _ = _glide_rhs(u, zbar, gamma, RH, e)
            return du - dz / slope

        root = brentq(mismatch, -1.0, -1e-9, xtol=1e-15)
        np.testing.assert_allclose(et.glide_flight_path_rad(u, RH, e), root, rtol=1e-7)
    # u -> 0: the flight-mechanics glide angle -1/E
    np.testing.assert_allclose(et.glide_flight_path_rad(1e-9, RH, e), -1.0 / e, rtol=1e-6)


def test_glide_range_time_and_heat_load_against_quadrature():
    e, ue, uf, g, r = 2.5, 0.97, 0.08, 9.5, 6.45e6
    zbar = lambda u: float(et.glide_altitude_variable(u, RH, e))
    # range: dtheta/du = 1/(du/dtheta) with du/dtheta = -2 Z u sqrt(r/H) (the (2-u)gamma term dropped)
    theta = quad(lambda u: -1.0 / (2 * zbar(u) * u * np.sqrt(RH)), ue, uf)[0]
    np.testing.assert_allclose(et.glide_range_rad(uf, ue, e), theta, rtol=1e-10)
    # time of flight: dt = sqrt(H/g) du / (2 Z u^(3/2)), H = r/RH
    H = r / RH
    t = quad(lambda u: np.sqrt(H / g) / (2 * zbar(u) * u**1.5), uf, ue)[0]
    np.testing.assert_allclose(et.glide_time_of_flight_s(uf, ue, e, g, r), t, rtol=1e-10)
    # heat load Qbar = int du / sqrt(Zbar)
    qbar = quad(lambda u: 1.0 / np.sqrt(zbar(u)), uf, ue)[0]
    np.testing.assert_allclose(et.glide_heat_load_bar(uf, ue, RH, e), qbar, rtol=1e-10)
    total = quad(lambda u: 1.0 / np.sqrt(zbar(u)), 0.0, 1.0, limit=200)[0]
    np.testing.assert_allclose(et.glide_total_heat_load_bar(RH, e), total, rtol=1e-8)
    np.testing.assert_allclose(et.glide_heat_load_bar(0.0, 1.0, RH, e), total, rtol=1e-8)
    # deceleration and load factor: the §2.3 expressions evaluated on Zbar(u), gamma ~ 0
    for u in (0.2, 0.8):
        np.testing.assert_allclose(et.glide_deceleration_g(u, e), et.tangential_deceleration_g(zbar(u), u, RH), rtol=1e-12)
        np.testing.assert_allclose(et.glide_load_factor_g(u, e), et.load_factor_g(zbar(u), u, RH, e), rtol=1e-12)
        np.testing.assert_allclose(et.glide_heat_flux_bar(u, RH, e), et.nondimensional_heat_flux(zbar(u), u), rtol=1e-12)
        np.testing.assert_allclose(
            et.glide_average_heat_flux_bar(u, RH, e), et.nondimensional_average_heat_flux(zbar(u), u), rtol=1e-12
        )


# ---------------------------------------------------------------------------------------
# §2.6: ballistic entry
# ---------------------------------------------------------------------------------------


def _ballistic_rhs(theta, y, rh, freeze_gamma):
    """§2.6 simplified equations in theta: du/dtheta = -2 Z u sqrt(r/H)/cos(gamma),
    dZ/dtheta = -(r/H) Z tan(gamma), dgamma/dtheta = (u - 1)/u (0 if frozen)."""
    u, z, gamma = y
    return [
        -2 * z * u * np.sqrt(rh) / np.cos(gamma),
        -rh * z * np.tan(gamma),
        0.0 if freeze_gamma else (u - 1) / u,
    ]


@pytest.mark.parametrize("gamma_deg", [-5.0, -30.0, -80.0])
def test_ballistic_u_of_z_against_the_simplified_ode(gamma_deg):
    gam, ue, z0 = gamma_deg * DEG, 1.1, 1e-6
    z_star = float(et.ballistic_critical_altitude_variable(RH, gam))
    stop = lambda th, y, *a: y[1] - 4 * z_star
    stop.terminal = True
    for freeze in (True, False):
        sol = solve_ivp(_ballistic_rhs, (0.0, 10.0), [ue, z0, gam], args=(RH, freeze), events=stop,
                        rtol=1e-12, atol=1e-14, dense_output=True, method="DOP853")
        u_num, z_num, g_num = sol.y
        u_cf = np.asarray(et.ballistic_speed_variable(z_num, ue, RH, gam, z_entry=z0))
        err = np.max(np.abs(np.log(u_num / u_cf)))
        if freeze:
            assert err < 1e-9  # gamma = gamma_E exactly: only the integration error remains
        else:
            # gamma varies: d log(cos gamma)/dZ = -(1 - u)(H/r)/(u Z). Bound its drift by
            # integrating that right-hand side along the closed-form u(Z); ln u then moves by
            # at most |d ln u/d gamma| = 2 sqrt(H/r) Z |cos g|/sin^2 g times the drift.
            # A factor 2 covers the first-order nature of the bound.
            drift_cos = quad(lambda z: (1 - float(et.ballistic_speed_variable(z, ue, RH, gam, z0))) /
                             (float(et.ballistic_speed_variable(z, ue, RH, gam, z0)) * z) / RH, z0, 4 * z_star, limit=200)[0]
            d_gamma = abs(drift_cos) / abs(np.tan(gam))
            bound = 2 * 2 * 4 * z_star / np.sqrt(RH) * abs(np.cos(gam)) / np.sin(gam) ** 2 * d_gamma
            assert err < bound, (err, bound)
            assert np.max(np.abs(g_num - gam)) < 2 * d_gamma + 1e-12


def test_ballistic_heat_load_erf_against_quadrature():
    for gam in (-10 * DEG, -45 * DEG):
        ue = 1.3
        for uf in (0.9, 0.3, 0.01):
            zf = float(et.ballistic_altitude_variable(np.sqrt(uf / ue), RH, gam))
            def inverse_sqrt_z(u, ue=ue, gam=gam):
                return 1.0 / np.sqrt(float(et.ballistic_altitude_variable(np.sqrt(u / ue), RH, gam)))

            qbar = quad(inverse_sqrt_z, uf, ue, limit=400)[0]
            np.testing.assert_allclose(et.ballistic_heat_load_bar(zf, ue, RH, gam), qbar, rtol=1e-7)
        total = ue * np.sqrt(2 * np.pi / np.sqrt(RH) / -np.sin(gam))
        np.testing.assert_allclose(et.ballistic_heat_load_bar(np.inf, ue, RH, gam), total, rtol=1e-14)


def test_ballistic_peak_feasibility():
    """rho0 S C_D H/(m |sin g|) >= 1 exactly when the deceleration peak lies above ground."""
    H, rho0 = 7000.0, 1.225
    for m, gam in ((50.0, -60 * DEG), (20000.0, -60 * DEG), (20000.0, -5 * DEG)):
        p = float(et.ballistic_peak_parameter(rho0, 1.0, 1.0, H, m, gam))
        z_star = float(et.ballistic_critical_altitude_variable(6371e3 / H, gam))
        rho_star = float(et.density_from_altitude_variable(z_star, m, 1.0, 1.0, 6371e3, H))
        assert bool(et.ballistic_peak_is_above_ground(rho0, 1.0, 1.0, H, m, gam)) == (rho_star <= rho0) == (p >= 1)
        np.testing.assert_allclose(et.ballistic_peak_deceleration_altitude_m(p, H), H * np.log(rho0 / rho_star), rtol=1e-12)


# ---------------------------------------------------------------------------------------
# Tables 2.2 and 2.3 against numerical maximisation
# ---------------------------------------------------------------------------------------


def _argmax(f, lo, hi):
    res = minimize_scalar(lambda x: -f(x), bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
    return res.x, -res.fun


@pytest.mark.parametrize("e", [0.5, 3.0])
def test_table_2_2_glide_maxima(e):
    table = et.glide_maxima_table(RH, e)
    zbar = lambda u: float(et.glide_altitude_variable(u, RH, e))
    for name, factor in (("q_max", lambda u: np.sqrt(zbar(u)) * u**1.5), ("q_av_max", lambda u: zbar(u) * u**1.5)):
        u_star, peak = _argmax(factor, 1e-6, 1 - 1e-9)
        np.testing.assert_allclose(table[name].speed_variable, u_star, rtol=1e-6)
        np.testing.assert_allclose(table[name].critical_point, np.sqrt(u_star), rtol=1e-6)
        np.testing.assert_allclose(table[name].max_value, peak, rtol=1e-10)
    # Zu grows as u falls: its supremum is the u -> 0 limit
    zu = [zbar(u) * u for u in (0.5, 0.1, 1e-3, 1e-7)]
    assert np.all(np.diff(zu) > 0)
    np.testing.assert_allclose(table["deceleration_max"].max_value, zu[-1], rtol=1e-6)
    np.testing.assert_allclose(table["deceleration_max"].max_value_physical, 1.0 / e, rtol=1e-12)


@pytest.mark.parametrize("gamma_deg", [-3.0, -40.0, -89.0])
def test_table_2_3_ballistic_maxima(gamma_deg):
    gam, ue = gamma_deg * DEG, 1.2
    table = et.ballistic_maxima_table(ue, RH, gam)
    u_of = lambda z: float(et.ballistic_speed_variable(z, ue, RH, gam))
    factors = {
        "q_max": lambda z: np.sqrt(z) * u_of(z) ** 1.5,
        "q_av_max": lambda z: z * u_of(z) ** 1.5,
        "deceleration_max": lambda z: z * u_of(z),
    }
    for name, factor in factors.items():
        z_star, peak = _argmax(factor, 1e-9, 50.0)
        np.testing.assert_allclose(table[name].critical_point, z_star, rtol=1e-6)
        np.testing.assert_allclose(table[name].max_value, peak, rtol=1e-10)
    # the physical peak deceleration (in g) is sqrt(r/H) (Zu)_max; in m/s^2 it is
    # -v_E^2 sin(g)/(2 e H), whatever g and r are used to form u
    g, r = 9.8, 6.4e6
    vE = np.sqrt(ue * g * r)
    np.testing.assert_allclose(table["deceleration_max"].max_value_physical * g,
                               et.ballistic_max_deceleration_mps2(vE, r / RH, gam), rtol=1e-12)
    np.testing.assert_allclose(table["deceleration_max"].speed_variable, ue / np.e, rtol=1e-12)
    assert "q_max" in et.maxima_table_markdown(table, "Table 2.3")


# ---------------------------------------------------------------------------------------
# §1.4.3: order of magnitude, against the terms of the project's equations of motion
# ---------------------------------------------------------------------------------------


def test_order_of_magnitude_terms_are_those_of_the_equations_of_motion():
    h = 20e3
    v = float(et.orbital_speed_mps(h, EARTH))
    terms = et.acceleration_terms(v, h, EARTH)
    np.testing.assert_allclose(terms.centrifugal_over_g, 1.0, rtol=1e-12)  # v^2/r = g at v_orb
    # On the equator, flying East, level: v gamma_dot of the rotating model minus the
    # non-rotating one is the Coriolis plus the transport term; the non-rotating
    # v gamma_dot + g is the centrifugal term.
    for speed in (500.0, 3000.0, v):
        state = jnp.array([h, 0.0, 0.0, speed, 0.0, 0.5 * np.pi, 1000.0])
        force = SpecificForce(jnp.asarray(0.0), jnp.asarray(0.0), jnp.asarray(0.0), jnp.asarray(0.0))
        t = et.acceleration_terms(speed, h, EARTH)
        vg_rot = speed * rotating(state, force, EARTH)[4]
        vg_non = speed * nonrotating(state, force, EARTH)[4]
        np.testing.assert_allclose(vg_rot - vg_non, t.coriolis_mps2 + t.transport_mps2, rtol=1e-10)
        np.testing.assert_allclose(vg_non + t.gravity_mps2, t.centrifugal_mps2, rtol=1e-9)
    # §1.4.3: at 20 km the transport term and the change of g are below 1% of g
    assert float(terms.transport_over_g) < 0.01 and 0 < float(terms.gravity_variation_over_g) < 0.01


# ---------------------------------------------------------------------------------------
# Gradients of the closed forms against central finite differences
# ---------------------------------------------------------------------------------------

GRADIENT_CASES = [
    (et.ballistic_max_deceleration_mps2, (7500.0, 7000.0, -0.4)),
    (et.ballistic_speed_variable, (0.3, 1.1, 880.0, -0.5, 1e-4)),
    (et.ballistic_heat_load_bar, (0.7, 1.05, 900.0, -0.3)),
    (et.ballistic_heat_load_J_m2, (7800.0, -0.4, 7100.0, 400.0, 0.6, 1.74e-4, 2000.0)),
    (et.ballistic_peak_heat_flux_W_m2, (7800.0, -0.4, 7100.0, 400.0, 0.6, 1.74e-4)),
    (et.ballistic_max_heat_flux_bar, (1.1, 900.0, -0.6)),
    (et.glide_flight_path_rad, (0.6, 900.0, 2.0)),
    (et.glide_altitude_variable, (0.6, 900.0, 2.0)),
    (et.glide_heat_load_bar, (0.1, 0.95, 900.0, 2.0)),
    (et.glide_range_rad, (0.3, 0.95, 2.0)),
    (et.glide_time_of_flight_s, (0.1, 0.95, 2.0, 9.6, 6.45e6)),
    (et.heat_flux_W_m2, (0.02, 0.8, 3.0, 2.0)),
    (et.heat_load_planet_factor, (5e7, 1.225, 6.371e6, 7000.0, 9.8)),
    (et.altitude_variable, (1e-4, 900.0, 4.0, 1.3, 6.42e6, 7000.0)),
    (et.isothermal_scale_height_m, (240.0, 30e3, 6.371e6, 9.81)),
    (et.ussa1976_scale_height_m, (25e3,)),
]


@pytest.mark.parametrize("fn,args", GRADIENT_CASES, ids=[f.__name__ for f, _ in GRADIENT_CASES])
def test_gradients_against_central_differences(fn, args):
    x = [jnp.asarray(a, dtype=float) for a in args]
    grads = jax.grad(lambda *a: fn(*a), argnums=tuple(range(len(x))))(*x)
    for i, xi in enumerate(x):
        # step 1e-6 relative: central-difference truncation ~1e-12, round-off ~1e-10 in float64
        step = 1e-6 * max(abs(float(xi)), 1e-3)
        plus = [a if j != i else a + step for j, a in enumerate(x)]
        minus = [a if j != i else a - step for j, a in enumerate(x)]
        fd = (float(fn(*plus)) - float(fn(*minus))) / (2 * step)
        np.testing.assert_allclose(float(grads[i]), fd, rtol=1e-6, atol=1e-9 * abs(float(fn(*x))) / max(abs(float(xi)), 1e-3))


# ---------------------------------------------------------------------------------------
# The full equations of motion against Allen–Eggers and the equilibrium glide
# ---------------------------------------------------------------------------------------

EXACT_GAMMAS_DEG = (-5.0, -30.0, -90.0)


@pytest.fixture(scope="module")
def exact_limit_runs():
    """Flat planet, no gravity (mu = 0), no lift: Allen–Eggers' assumptions hold exactly.

    The closed forms integrate from rho = 0. Started at 200 km (rho_E ~ 6e-13 kg/m^3) the
    heat the simulation misses above the start, a fraction 2 sqrt(H rho_E/(pi beta |sin g|))
    of the load, is below 3e-5 (it would be 0.7% at -5 deg from 120 km: the heat rate goes
    as sqrt(rho) and decays slowly with altitude), and the peaks move by < 1e-8."""
    problems = [
        nm.ballistic_problem(7500.0, g * DEG, 100.0, altitude_entry_m=200e3, dynamics="flat", gravity=False,
                             final_speed_mps=500.0, save_dt_s=0.1, max_time_s=600.0)
        for g in EXACT_GAMMAS_DEG
    ]
    traj = nm.simulate_batch(nm.stack_problems(problems))
    return problems, traj


def test_full_eom_reproduce_allen_eggers_in_its_exact_limit(exact_limit_runs):
    problems, traj = exact_limit_runs
    H = nm.THEORY_SCALE_HEIGHT_M
    for i, g in enumerate(EXACT_GAMMAS_DEG):
        tr = nm.unstack(traj, i)
        assert tr.status == TrajectoryStatus.speed_reached
        hist = nm.nondimensional_history(tr, problems[i])
        np.testing.assert_allclose(hist["gamma_rad"], g * DEG, rtol=0, atol=1e-12)  # gamma constant
        _, a_peak, v_peak = nm.peak_along(hist["deceleration_mps2"], hist["t_s"], hist["v_mps"])
        # 0.1%, the bar (the save grid and the parabolic peak give ~1e-5)
        assert rel(a_peak, et.ballistic_max_deceleration_mps2(7500.0, H, g * DEG)) < 1e-3
        assert rel(v_peak, et.ballistic_peak_deceleration_speed_mps(7500.0)) < 1e-3
        # the refined peak of the simulation (load factor in standard g) agrees too
        assert rel(float(tr.peak_load_factor_g) * 9.80665, et.ballistic_max_deceleration_mps2(7500.0, H, g * DEG)) < 1e-3
        # heating (Sutton–Graves, R_n = 1 m): peak flux and the heat load down to 500 m/s
        q_cf = et.ballistic_peak_heat_flux_W_m2(7500.0, g * DEG, H, 100.0, 1.0, problems[i].vehicle.heating.k)
        assert rel(tr.peak_heat_rate_W_m2, q_cf) < 1e-3
        Q_cf = et.ballistic_heat_load_J_m2(7500.0, g * DEG, H, 100.0, 1.0, problems[i].vehicle.heating.k, 500.0)
        assert rel(tr.heat_load_J_m2, Q_cf) < 1e-3


STEEP_GAMMAS_DEG = (-20.0, -45.0, -90.0)
STEEP_SPEEDS = (7500.0, 11000.0)


@pytest.fixture(scope="module")
def gravity_runs():
    """Spherical non-rotating planet with gravity, no lift: the full equations."""
    cases = [(v, g) for v in STEEP_SPEEDS for g in STEEP_GAMMAS_DEG]
    problems = [
        nm.ballistic_problem(v, g * DEG, 100.0, final_speed_mps=0.3 * v, save_dt_s=0.1, max_time_s=400.0)
        for v, g in cases
    ]
    return cases, problems, nm.simulate_batch(nm.stack_problems(problems))


@pytest.mark.slow  # a batch of its own; the exact Allen-Eggers limit runs by default
def test_gravity_and_curvature_trend_for_steep_entries(gravity_runs):
    """With gravity and curvature back, steep entries stay within a few per cent, and the
    error has the sign and size the physics predicts:

    * gravity does work g (h_E - h*) on the way to the peak, raising v^2 there by about
      2 g (h_E - h*)/v_E^2 (~3% at 7.5 km/s, ~1.4% at 11 km/s): the peak load is higher;
    * below circular speed (7.5 km/s) the net normal force (v^2/r - g) cos(gamma) steepens
      the path (higher peak still); above it (11 km/s) it flattens the path (lower peak),
      the more so the shallower the entry. At -90 deg only the gravity work is left.
    """
    cases, problems, traj = gravity_runs
    H = nm.THEORY_SCALE_HEIGHT_M
    excess = {}
    for i, (v, g) in enumerate(cases):
        tr = nm.unstack(traj, i)
        hist = nm.nondimensional_history(tr, problems[i])
        _, a_peak, _ = nm.peak_along(hist["deceleration_mps2"], hist["t_s"], hist["v_mps"])
        excess[v, g] = a_peak / float(et.ballistic_max_deceleration_mps2(v, H, g * DEG)) - 1.0
        assert abs(excess[v, g]) < 0.05
    for v in STEEP_SPEEDS:
        # the gravity-work estimate at -90 deg, with g at the mean altitude of the fall
        p = float(et.ballistic_peak_parameter(1.225, 1.0, 1.0, H, 100.0, -0.5 * np.pi))
        h_star = float(et.ballistic_peak_deceleration_altitude_m(p, H))
        g_mean = float(EARTH.mu_m3_s2) / (float(EARTH.radius_m) + 0.5 * (120e3 + h_star)) ** 2
        estimate = 2 * g_mean * (120e3 - h_star) / v**2
        assert 0.8 * estimate < excess[v, -90.0] < 1.3 * estimate, (excess[v, -90.0], estimate)
    assert all(excess[7500.0, g] > excess[11000.0, g] for g in STEEP_GAMMAS_DEG)
    # below circular speed the excess grows as the entry gets shallower, above it it falls
    assert excess[7500.0, -20.0] > excess[7500.0, -45.0] > excess[7500.0, -90.0] > 0
    assert excess[11000.0, -20.0] < excess[11000.0, -45.0] < excess[11000.0, -90.0]


def test_full_eom_follow_the_equilibrium_glide():
    """A glide at E = 2 started on the first-order equilibrium glide at u = 0.95 (altitude from
    Zbar, flight-path angle from gamma(u)) stays near it: the full equations keep the
    (2 - u) gamma and cos gamma terms and the altitude variation of r/H that §2.5 drops.
    Tolerances: 5% on Z and the range, 10% on gamma (gamma is the small difference the
    equilibrium hides, so its relative error is largest), 5% on u at the peak heat flux."""
    e = 2.0
    h, v, gam = nm.equilibrium_glide_state(0.95, e, 300.0)
    p = nm.glide_problem(e, h, v, gam, final_speed_mps=2000.0, max_time_s=6000.0, save_dt_s=5.0)
    tr = nm.unstack(nm.simulate_batch(nm.stack_problems([p])), 0)
    assert tr.status == TrajectoryStatus.speed_reached
    hist = nm.nondimensional_history(tr, p)
    u, z = hist["u"], hist["z"]
    band = (u > 0.1) & (u < 0.9)
    assert np.max(np.abs(z[band] / np.asarray(et.glide_altitude_variable(u[band], RH, e)) - 1)) < 0.05
    assert np.max(np.abs(hist["gamma_rad"][band] / np.asarray(et.glide_flight_path_rad(u[band], RH, e)) - 1)) < 0.10
    theta_cf = np.asarray(et.glide_range_rad(u[band], u[0], e))
    assert np.max(np.abs(hist["range_rad"][band] / theta_cf - 1)) < 0.05
    _, _, u_at_q = nm.peak_along(hist["heat_rate_W_m2"], hist["t_s"], u)
    assert abs(u_at_q / et.GLIDE_PEAK_HEAT_FLUX_U - 1) < 0.05
