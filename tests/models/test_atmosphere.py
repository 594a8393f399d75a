"""Tests of edla_jax.atmosphere (lecture notes §2.2, Table 2.1)."""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from edla_jax.models.atmosphere import (  # noqa: E402
    USSA1976,
    AbstractAtmosphere,
    AtmosphereState,
    Exponential,
    Isothermal,
    Vacuum,
    mars_exponential,
    scale_height_m,
    ussa1976,
)

R0 = 6356766.0
G0 = 9.80665
R_AIR = 8314.32 / 28.9644

# --------------------------------------------------------------------------------------
# Published U.S. Standard Atmosphere 1976 values (NOAA-S/T 76-1562, Table I, SI units,
# by GEOMETRIC altitude): (h_m, T_K, p_Pa, rho_kg_m3).
#
# Rows -5 km ... 81.02 km: transcribed from the 1976 tables in the `ambiance` package's
# test data, https://github.com/airinnova/ambiance, file tests/table_data.py (each row
# lists the geometric height h and its geopotential height H; the rows at h = 11019,
# 20063, 32162, 47350, 51412, 71802 m are the layer bases H = 11, 20, 32, 47, 51, 71 km').
# Rows 80, 84, 85, 86 km: the 1976 table as reproduced in R. Carmichael's Public Domain
# Aeronautical Software "big tables" of the standard atmosphere (Table 1, SI units),
# cross-checked against the PDAS 2-km table (github.com/kurtsansom/pdas,
# docs/source/atmosTable1SI.rst: 80 km 198.6 K, 1.052E+0 Pa, 1.845E-5; 84 km 190.8,
# 5.308E-1, 9.690E-6; 86 km 186.9, 3.732E-1, 6.955E-6) and the rows 20 km (5529.31 Pa,
# 0.088910) and 11 km (216.774 K, 22699.9 Pa, 0.36480) widely quoted from the standard.
# Note: "47 km -> 270.65 K, 110.906 Pa" is the geopotential 47 km' row (h = 47.350 km).
# Above 80 km the table gives the kinetic temperature, which differs from the model's
# molecular-scale temperature by < 0.05 % (M/M0 = 0.999579 at 86 km).
# --------------------------------------------------------------------------------------
USSA1976_TABLE = [
    (-5000.0, 320.676, 1.77762e5, 1.93113),
    (-2500.0, 304.406, 1.35205e5, 1.54731),
    (0.0, 288.150, 1.01325e5, 1.22500),
    (1000.0, 281.651, 8.98763e4, 1.11166),
    (2000.0, 275.154, 7.95014e4, 1.00655),
    (11000.0, 216.774, 2.26999e4, 3.64801e-1),  # just below the 11 km' boundary
    (11019.0, 216.650, 2.26320e4, 3.63918e-1),  # at H = 11 km'
    (15000.0, 216.650, 1.21118e4, 1.94755e-1),
    (20000.0, 216.650, 5.52929e3, 8.89097e-2),  # just below 20 km'
    (20063.0, 216.650, 5.47487e3, 8.80345e-2),  # at H = 20 km'
    (25000.0, 221.552, 2.54921e3, 4.00837e-2),
    (32162.0, 228.650, 8.68014e2, 1.32249e-2),  # at H = 32 km'
    (41266.0, 253.850, 2.42394e2, 3.32646e-3),
    (47350.0, 270.650, 1.10906e2, 1.42752e-3),  # at H = 47 km'
    (50396.0, 270.650, 7.59443e1, 9.77519e-4),
    (51412.0, 270.650, 6.69384e1, 8.61600e-4),  # at H = 51 km'
    (61591.0, 242.650, 1.76605e1, 2.53548e-4),
    (71802.0, 214.650, 3.95639e0, 6.42105e-5),  # at H = 71 km'
    (75895.0, 206.650, 2.06790e0, 3.48604e-5),
    (80000.0, 198.639, 1.0525e0, 1.8458e-5),
    (81020.0, 196.650, 8.86272e-1, 1.57004e-5),
    (84000.0, 190.841, 5.3105e-1, 9.6940e-6),
    (85000.0, 188.893, 4.4568e-1, 8.2195e-6),
    (86000.0, 186.870, 3.7338e-1, 6.9580e-6),  # top, H = 84.852 km'
]

# Layer bases (geopotential, m') and their geometric altitudes h = r0 H / (r0 - H).
H_BASES = np.array([11000.0, 20000.0, 32000.0, 47000.0, 51000.0, 71000.0, 84852.0])
H_BOUNDARIES_GEOMETRIC = R0 * H_BASES / (R0 - H_BASES)


def rel(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)) / np.abs(np.asarray(b))


def d_dh(fn):
    """Elementwise derivative of a scalar-in, scalar-out function, vmapped."""
    return jax.vmap(jax.grad(fn))


@pytest.mark.parametrize("h, T, p, rho", USSA1976_TABLE)
def test_ussa1976_matches_published_table(h, T, p, rho):
    s = ussa1976(h)
    assert rel(s.temperature_K, T) < 1e-3
    assert rel(s.pressure_Pa, p) < 1e-3
    assert rel(s.density_kg_m3, rho) < 1e-3


def test_ussa1976_table_covers_both_sides_of_every_boundary():
    h_table = np.array([row[0] for row in USSA1976_TABLE])
    for hb in H_BOUNDARIES_GEOMETRIC[:-1]:
        assert np.any((h_table < hb) & (h_table > hb - 12e3))
        assert np.any((h_table >= hb - 1.0) & (h_table < hb + 12e3))
    assert len(h_table) >= 15


def test_ussa1976_sea_level_and_speed_of_sound():
    s = ussa1976(0.0)
    np.testing.assert_allclose(s.temperature_K, 288.15, rtol=1e-14)
    np.testing.assert_allclose(s.pressure_Pa, 101325.0, rtol=1e-14)
    np.testing.assert_allclose(s.density_kg_m3, 1.2250, rtol=1e-5)
    np.testing.assert_allclose(s.speed_of_sound_mps, 340.294, rtol=1e-5)  # 1976 table


def test_ussa1976_layer_base_pressures_are_hydrostatic_and_match_standard():
    # Base pressures of the standard's Table 4 (rounded): self-consistency check.
    published = [22632.06, 5474.889, 868.0187, 110.9063, 66.93887, 3.956420, 0.3733836]
    s = ussa1976(H_BOUNDARIES_GEOMETRIC)
    np.testing.assert_allclose(s.pressure_Pa, published, rtol=2e-6)


@pytest.mark.parametrize("hb", list(H_BOUNDARIES_GEOMETRIC))
def test_ussa1976_temperature_pressure_continuous_at_boundaries(hb):
    below, above = ussa1976(hb - 1e-3), ussa1976(hb + 1e-3)
    assert rel(above.temperature_K, below.temperature_K) < 1e-6
    assert rel(above.pressure_Pa, below.pressure_Pa) < 1e-6
    assert rel(above.density_kg_m3, below.density_kg_m3) < 1e-6


def test_ussa1976_density_value_and_slope_continuous_at_86_km():
    h_top = 86000.0
    rho = lambda h: ussa1976(h).density_kg_m3  # noqa: E731
    drho = jax.grad(rho)
    for dh in (1e-3,):
        assert rel(rho(h_top + dh), rho(h_top - dh)) < 1e-6
        assert rel(drho(h_top + dh), drho(h_top - dh)) < 1e-6
    # Exactly at 86 km the derivative is the one-sided value too.
    assert rel(drho(h_top), drho(h_top - 1e-3)) < 1e-6
    # Above 86 km: pure exponential with constant scale height; T held.
    H = scale_height_m(USSA1976(), jnp.array([86e3 + 1.0, 100e3, 150e3, 500e3]))
    np.testing.assert_allclose(H, H[0], rtol=1e-10)
    assert 5000.0 < float(H[0]) < 7000.0
    s = ussa1976(jnp.array([86e3, 120e3, 1000e3]))
    np.testing.assert_allclose(s.temperature_K, s.temperature_K[0], rtol=1e-14)
    np.testing.assert_allclose(s.pressure_Pa, s.density_kg_m3 * R_AIR * s.temperature_K, rtol=1e-12)
    assert np.all(np.asarray(s.density_kg_m3) > 0.0)


def test_ussa1976_hydrostatic_consistency():
    # dp/dh = -rho g(h), g = g0 (r0/(r0+h))^2, everywhere in the layered model
    # (including below sea level, where the first layer is extended).
    h = jnp.concatenate([jnp.linspace(-5000.0, 85990.0, 397), H_BOUNDARIES_GEOMETRIC[:-1] + 0.5])
    dp_dh = d_dh(lambda x: ussa1976(x).pressure_Pa)(h)
    s = ussa1976(h)
    g = G0 * (R0 / (R0 + h)) ** 2
    np.testing.assert_allclose(dp_dh, -s.density_kg_m3 * g, rtol=1e-8)
    # Ideal gas everywhere.
    np.testing.assert_allclose(s.pressure_Pa, s.density_kg_m3 * R_AIR * s.temperature_K, rtol=1e-12)
    np.testing.assert_allclose(s.speed_of_sound_mps, np.sqrt(1.4 * R_AIR * s.temperature_K), rtol=1e-12)


def test_ussa1976_density_scale():
    h = jnp.linspace(-5e3, 200e3, 41)
    s1, s2 = USSA1976()(h), USSA1976(density_scale=1.1)(h)
    np.testing.assert_allclose(s2.density_kg_m3, 1.1 * s1.density_kg_m3, rtol=1e-13)
    np.testing.assert_allclose(s2.pressure_Pa, 1.1 * s1.pressure_Pa, rtol=1e-13)
    np.testing.assert_allclose(s2.temperature_K, s1.temperature_K, rtol=1e-14)


# --------------------------------------------------------------------------------------
# Analytic models
# --------------------------------------------------------------------------------------


def test_exponential_closed_form_and_scale_height():
    atm = Exponential(rho0_kg_m3=1.225, scale_height_m=7200.0, temperature_K=250.0)
    h = jnp.linspace(-5e3, 300e3, 61)
    s = atm(h)
    np.testing.assert_allclose(s.density_kg_m3, 1.225 * np.exp(-np.asarray(h) / 7200.0), rtol=1e-13)
    np.testing.assert_allclose(s.temperature_K, 250.0)
    np.testing.assert_allclose(s.pressure_Pa, s.density_kg_m3 * 287.05287 * 250.0, rtol=1e-13)
    np.testing.assert_allclose(s.speed_of_sound_mps, np.sqrt(1.4 * 287.05287 * 250.0), rtol=1e-13)
    np.testing.assert_allclose(scale_height_m(atm, h), 7200.0, rtol=1e-12)


def test_mars_exponential():
    atm = mars_exponential()
    assert isinstance(atm, Exponential)
    s = atm(jnp.array([0.0, 9354.5]))
    np.testing.assert_allclose(s.density_kg_m3, [0.0158, 0.0158 / np.e], rtol=1e-13)
    np.testing.assert_allclose(s.speed_of_sound_mps, np.sqrt(1.29 * 188.92 * 210.0), rtol=1e-13)


def _isothermal_earth():
    return Isothermal(rho0_kg_m3=1.225, temperature_K=250.0, radius_m=6371000.0, g0_mps2=9.80665)


def test_isothermal_matches_numerical_hydrostatic_integration():
    atm = _isothermal_earth()
    R, T, r0, g0 = 287.05287, 250.0, 6371000.0, 9.80665

    def rhs(h, y):  # y = ln p; dp/dh = -p g(h)/(R T)
        return [-g0 * (r0 / (r0 + h)) ** 2 / (R * T)]

    h_eval = np.linspace(0.0, 300e3, 31)
    sol = solve_ivp(rhs, (0.0, 300e3), [np.log(1.225 * R * T)], t_eval=h_eval, rtol=1e-12, atol=1e-12, method="DOP853")
    rho_num = np.exp(sol.y[0]) / (R * T)
    np.testing.assert_allclose(atm(h_eval).density_kg_m3, rho_num, rtol=1e-9)
    # Also below the surface.
    sol = solve_ivp(rhs, (0.0, -5e3), [np.log(1.225 * R * T)], t_eval=[-5e3], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(atm(-5e3).density_kg_m3, np.exp(sol.y[0, -1]) / (R * T), rtol=1e-9)


def test_isothermal_scale_height():
    atm = _isothermal_earth()
    h = jnp.linspace(-5e3, 1000e3, 41)
    g = 9.80665 * (6371000.0 / (6371000.0 + h)) ** 2
    expected = 287.05287 * 250.0 / g
    np.testing.assert_allclose(atm.scale_height_m(h), expected, rtol=1e-13)
    np.testing.assert_allclose(scale_height_m(atm, h), expected, rtol=1e-10)
    # gH = R T is exactly constant (§2.2).
    np.testing.assert_allclose(g * atm.scale_height_m(h), 287.05287 * 250.0, rtol=1e-13)


def test_vacuum():
    atm = Vacuum()
    h = jnp.linspace(-5e3, 1000e3, 11)
    s = atm(h)
    assert np.all(np.asarray(s.density_kg_m3) == 0.0)
    assert np.all(np.asarray(s.pressure_Pa) == 0.0)
    np.testing.assert_allclose(s.temperature_K, 288.15)
    np.testing.assert_allclose(s.speed_of_sound_mps, np.sqrt(1.4 * 287.05287 * 288.15))
    assert np.all(np.isinf(np.asarray(scale_height_m(atm, h))))
    assert s.density_kg_m3.shape == h.shape


# --------------------------------------------------------------------------------------
# Interface, transformations and gradients
# --------------------------------------------------------------------------------------

ALL_MODELS = {
    "ussa1976": USSA1976(),
    "exponential": Exponential(rho0_kg_m3=1.225, scale_height_m=7200.0),
    "isothermal": _isothermal_earth(),
    "mars": mars_exponential(),
    "vacuum": Vacuum(),
}

SWEEP = jnp.sort(
    jnp.concatenate(
        [
            jnp.linspace(-5e3, 300e3, 3051),
            jnp.asarray(H_BOUNDARIES_GEOMETRIC),
            jnp.asarray(H_BOUNDARIES_GEOMETRIC) - 1e-9,
            jnp.asarray(H_BOUNDARIES_GEOMETRIC) + 1e-9,
            jnp.array([0.0, 86000.0, 500e3, 1000e3]),
        ]
    )
)


@pytest.mark.parametrize("name", list(ALL_MODELS))
def test_interface_shapes_jit_vmap(name):
    atm = ALL_MODELS[name]
    assert isinstance(atm, AbstractAtmosphere)
    h2d = jnp.linspace(0.0, 120e3, 12).reshape(3, 4)
    s = atm(h2d)
    assert isinstance(s, AtmosphereState)
    for leaf in (s.temperature_K, s.pressure_Pa, s.density_kg_m3, s.speed_of_sound_mps):
        assert leaf.shape == (3, 4)
    s_jit = eqx.filter_jit(lambda m, x: m(x))(atm, h2d)
    s_vmap = jax.vmap(atm)(h2d.ravel())
    np.testing.assert_allclose(s_jit.density_kg_m3, s.density_kg_m3, rtol=1e-14)
    np.testing.assert_allclose(s_vmap.density_kg_m3.reshape(3, 4), s.density_kg_m3, rtol=1e-14)
    np.testing.assert_allclose(s_vmap.speed_of_sound_mps.reshape(3, 4), s.speed_of_sound_mps, rtol=1e-14)
    assert atm(5000).density_kg_m3.shape == ()  # integer scalar input


@pytest.mark.parametrize("name", list(ALL_MODELS))
def test_altitude_gradients_finite_everywhere(name):
    atm = ALL_MODELS[name]
    for field in ("temperature_K", "pressure_Pa", "density_kg_m3", "speed_of_sound_mps"):
        g = d_dh(lambda x: getattr(atm(x), field))(SWEEP)
        assert np.all(np.isfinite(np.asarray(g))), field
    values = atm(SWEEP)
    for leaf in jax.tree_util.tree_leaves(values):
        assert np.all(np.isfinite(np.asarray(leaf)))
    # Reverse mode through a sum over the whole sweep (one backward pass).
    g = jax.grad(lambda x: jnp.sum(jnp.log(atm(x).speed_of_sound_mps) + atm(x).density_kg_m3))(SWEEP)
    assert np.all(np.isfinite(np.asarray(g)))


@pytest.mark.parametrize("name", list(ALL_MODELS))
def test_parameter_gradients_finite_everywhere(name):
    atm = ALL_MODELS[name]
    grads = jax.grad(lambda m: jnp.sum(m(SWEEP).density_kg_m3 + m(SWEEP).pressure_Pa * 1e-5 + m(SWEEP).speed_of_sound_mps))(atm)
    for leaf in jax.tree_util.tree_leaves(grads):
        assert np.all(np.isfinite(np.asarray(leaf)))


def _central_difference(f, x, step):
    return (f(x + step) - f(x - step)) / (2 * step)


@pytest.mark.parametrize("h", [-4000.0, 0.0, 11019.07, 30e3, 86e3, 120e3])
def test_density_scale_gradient_matches_finite_difference(h):
    f = lambda s: USSA1976(density_scale=s)(h).density_kg_m3  # noqa: E731
    ad = jax.grad(f)(1.05)
    fd = _central_difference(f, 1.05, 1e-4)
    assert rel(ad, fd) < 1e-7
    # Through the module as a pytree.
    g = jax.grad(lambda m: m(h).pressure_Pa)(USSA1976(1.05))
    fdp = _central_difference(lambda s: USSA1976(density_scale=s)(h).pressure_Pa, 1.05, 1e-4)
    assert rel(g.density_scale, fdp) < 1e-7


@pytest.mark.parametrize("h", [-5000.0, 0.0, 25e3, 80e3, 200e3])
def test_rho0_gradient_matches_finite_difference(h):
    f_exp = lambda r: Exponential(rho0_kg_m3=r, scale_height_m=7200.0)(h).density_kg_m3  # noqa: E731
    assert rel(jax.grad(f_exp)(1.2), _central_difference(f_exp, 1.2, 1e-5)) < 1e-7
    f_iso = lambda r: Isothermal(r, 250.0, 6371000.0, 9.80665)(h).density_kg_m3  # noqa: E731
    assert rel(jax.grad(f_iso)(1.2), _central_difference(f_iso, 1.2, 1e-5)) < 1e-7
    if h == 0.0:  # the scale-height and temperature derivatives vanish at h = 0
        return
    # Non-linear parameters too: scale height and temperature.
    f_H = lambda H: Exponential(rho0_kg_m3=1.2, scale_height_m=H)(h).density_kg_m3  # noqa: E731
    assert rel(jax.grad(f_H)(7200.0), _central_difference(f_H, 7200.0, 1e-2)) < 1e-7
    f_T = lambda T: Isothermal(1.2, T, 6371000.0, 9.80665)(h).density_kg_m3  # noqa: E731
    assert rel(jax.grad(f_T)(250.0), _central_difference(f_T, 250.0, 1e-3)) < 1e-7


def test_altitude_gradient_matches_finite_difference():
    h = jnp.array([-4000.0, 5000.0, 15000.0, 40000.0, 60000.0, 80000.0, 90000.0, 150e3])
    ad = d_dh(lambda x: ussa1976(x).density_kg_m3)(h)
    fd = _central_difference(lambda x: ussa1976(x).density_kg_m3, h, 0.01)
    np.testing.assert_allclose(ad, fd, rtol=1e-7)
