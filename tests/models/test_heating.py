"""Stagnation-point heat rate models: Sutton-Graves, Chapman, Shuttle (Betts 6.1)."""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from edla_jax.models.heating import (  # noqa: E402
    SUTTON_GRAVES_K_EARTH,
    SUTTON_GRAVES_K_MARS,
    Chapman,
    NoHeating,
    PolynomialAlpha,
    SuttonGraves,
)

DEG = np.pi / 180.0
V_CIRC = 7905.0  # m/s, about sqrt(g0 r0) for the Earth


def test_sutton_graves_hand_value():
    # k sqrt(rho/Rn) v^3 = 1.7415e-4 * sqrt(1e-4 / 0.25) * 7000^3
    #                    = 1.7415e-4 * 0.02 * 3.43e11 = 1194669 W/m^2
    model = SuttonGraves(SUTTON_GRAVES_K_EARTH, 0.25)
    np.testing.assert_allclose(model(1e-4, 7000.0, 0.0, V_CIRC), 1194669.0, rtol=1e-12)
    assert SUTTON_GRAVES_K_MARS == 1.9027e-4


@pytest.mark.parametrize("rho,v", [(1e-5, 11000.0), (3e-4, 6000.0), (1.2, 300.0)])
def test_chapman_laminar_equals_sutton_graves(rho, v):
    # q = K/sqrt(Rn) (rho/rho_ref)^(1/2) (v/v_c)^3 = k sqrt(rho/Rn) v^3
    # exactly when K = k rho_ref^(1/2) v_c^3.
    k, rn, rho_ref = SUTTON_GRAVES_K_EARTH, 1.3, 1.225
    chapman = Chapman(K=k * np.sqrt(rho_ref) * V_CIRC**3, n=0.5, m=3.0, nose_radius_m=rn, rho_ref_kg_m3=rho_ref)
    sg = SuttonGraves(k, rn)
    np.testing.assert_allclose(chapman(rho, v, 0.1, V_CIRC), sg(rho, v, 0.1, V_CIRC), rtol=1e-13)


def _betts_english(rho_slug_ft3, v_fps, alpha_deg):
    """Betts Example 6.1 heat rate in BTU/ft^2/s, written out independently."""
    c0, c1, c2, c3 = 1.0672181, -0.19213774e-1, 0.21286289e-3, -0.10117249e-5
    q_a = c0 + c1 * alpha_deg + c2 * alpha_deg**2 + c3 * alpha_deg**3
    q_r = 17700.0 * np.sqrt(rho_slug_ft3) * (0.0001 * v_fps) ** 3.07
    return q_a * q_r


@pytest.mark.parametrize("h_m,v_fps,alpha_deg", [(50000.0, 20000.0, 40.0), (70000.0, 25600.0, 17.0), (30000.0, 8000.0, 0.0)])
def test_shuttle_heating_si_equals_english(h_m, v_fps, alpha_deg):
    # Betts' exponential atmosphere in English units.
    h_ft = h_m / 0.3048
    rho_slug_ft3 = 0.002378 * np.exp(-h_ft / 23800.0)
    expected_btu = _betts_english(rho_slug_ft3, v_fps, alpha_deg)
    # SI inputs converted by hand (1 slug/ft^3 = 515.378818 kg/m^3, 1 ft = 0.3048 m).
    rho_si = rho_slug_ft3 * 515.378818
    v_si = v_fps * 0.3048
    q_si = PolynomialAlpha()(rho_si, v_si, alpha_deg * DEG, V_CIRC)
    # 515.378818 carries 9 significant figures: relative 1e-9 on rho, 5e-10 on q.
    np.testing.assert_allclose(q_si / 11356.53, expected_btu, rtol=1e-8)
    if (h_m, v_fps, alpha_deg) == (50000.0, 20000.0, 40.0):
        # Sanity of magnitude: of the order of the 70 BTU/ft^2/s limit of Betts' case (b)
        # (this point, deep and fast, gives about 133 BTU/ft^2/s).
        assert 50.0 < expected_btu < 300.0


DYNAMICS_MODELS = [
    SuttonGraves(SUTTON_GRAVES_K_EARTH, 0.2286),
    Chapman(K=1e8, n=0.5, m=3.0, nose_radius_m=1.0),
    Chapman(K=1e8, n=0.8, m=3.15, nose_radius_m=1.0),
    PolynomialAlpha(),
    NoHeating(),
]


@pytest.mark.parametrize("model", DYNAMICS_MODELS, ids=lambda m: type(m).__name__)
@pytest.mark.parametrize("rho,v", [(0.0, 7000.0), (0.0, 0.0), (1e-4, 0.0)])
def test_finite_with_finite_gradients_in_vacuum_and_at_rest(model, rho, v):
    args = (jnp.asarray(rho), jnp.asarray(v), jnp.asarray(0.5), jnp.asarray(V_CIRC))
    q = model(*args)
    assert float(q) == 0.0
    for i in range(4):
        g = jax.grad(lambda x, i=i: model(*args[:i], x, *args[i + 1 :]))(args[i])
        assert np.isfinite(float(g)), (i, g)
    param_grads = eqx.filter_grad(lambda m: m(*args))(model)
    for leaf in jax.tree_util.tree_leaves(param_grads):
        assert np.all(np.isfinite(np.asarray(leaf)))
    # Density gradient at vacuum is 0 (the safe sqrt), not inf.
    g_rho = jax.grad(lambda r: model(r, *args[1:]))(args[0])
    assert float(g_rho) == 0.0 or rho > 0


@pytest.mark.parametrize("model", DYNAMICS_MODELS[:4], ids=lambda m: type(m).__name__)
def test_grad_matches_finite_differences(model):
    rho, v, alpha = 3e-4, 6500.0, 30.0 * DEG
    for i, (x, step) in enumerate(((rho, 1e-10), (v, 1e-3), (alpha, 1e-6))):
        args = [rho, v, alpha, V_CIRC]

        def f(xi, i=i):
            a = list(args)
            a[i] = xi
            return model(*a)

        fd = (f(x + step) - f(x - step)) / (2 * step)
        np.testing.assert_allclose(jax.grad(f)(x), fd, rtol=1e-6, atol=1e-9 * abs(float(f(x))))


def test_vmap_and_broadcast():
    model = SuttonGraves(SUTTON_GRAVES_K_EARTH, 1.0)
    rho = jnp.linspace(0.0, 1e-3, 5)
    q_v = jax.vmap(lambda r: model(r, 7000.0, 0.0, V_CIRC))(rho)
    q_b = model(rho, 7000.0, 0.0, V_CIRC)
    np.testing.assert_allclose(q_v, q_b, rtol=1e-14)
    assert NoHeating()(rho, 7000.0, 0.0, V_CIRC).shape == (5,)
    assert PolynomialAlpha()(rho, 7000.0, jnp.zeros((5,)), V_CIRC).shape == (5,)
