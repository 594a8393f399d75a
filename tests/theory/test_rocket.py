"""Closed forms of §3.2/§3.4 against their definitions and independent integrations."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from edla_jax.theory import rocket
from edla_jax.models.constants import G0_STANDARD_MPS2 as G0


def test_tsiolkovsky_both_directions():
    m0, isp = 1.0e5, 320.0
    dv = 4200.0
    mf = rocket.propellant_mass_kg(m0, dv, isp)
    # Round trip: the propellant found from dv gives dv back to rounding.
    assert float(rocket.tsiolkovsky_delta_v_mps(m0, m0 - mf, isp)) == pytest.approx(dv, rel=1e-13)
    assert float(mf) == pytest.approx(m0 * (1.0 - math.exp(-dv / (G0 * isp))), rel=1e-14)


def test_mass_parameter_identities():
    mf, ms, mpl = 80_000.0, 9_000.0, 3_000.0
    p = rocket.mass_parameters(mf, ms, mpl)
    lam, eps = p.payload_ratio, p.structural_ratio
    # phi = (1 - eps)(1 - lambda) and Lambda = 1/(1 - phi) = 1/(eps(1 - lambda) + lambda) (§3.2.2).
    np.testing.assert_allclose(p.propellant_ratio, rocket.propellant_ratio_from_ratios(eps, lam), rtol=1e-14)
    np.testing.assert_allclose(p.mass_ratio, 1.0 / (1.0 - p.propellant_ratio), rtol=1e-14)
    np.testing.assert_allclose(p.mass_ratio, rocket.mass_ratio_from_ratios(eps, lam), rtol=1e-14)
    # Ideal velocity increment: -g0 Isp log(eps(1-lambda)+lambda) = g0 Isp log Lambda = Tsiolkovsky.
    np.testing.assert_allclose(
        rocket.ideal_velocity_increment_mps(eps, lam, 300.0),
        rocket.tsiolkovsky_delta_v_mps(mf + ms + mpl, ms + mpl, 300.0),
        rtol=1e-14,
    )


def test_ideal_velocity_increment_fig_3_2_limits_and_gradient():
    # lambda -> 0: Dv/(g0 Isp) = -log(eps) (the zero-payload maximum of Fig. 3.2); lambda = 1: 0.
    for eps in (0.1, 0.2, 0.5):
        assert float(rocket.ideal_velocity_increment_mps(eps, 0.0, 1.0, g0_mps2=1.0)) == pytest.approx(-math.log(eps))
        assert float(rocket.ideal_velocity_increment_mps(eps, 1.0, 1.0, g0_mps2=1.0)) == pytest.approx(0.0, abs=1e-15)
    # Gradients against central differences.
    f = rocket.ideal_velocity_increment_mps
    x = (0.12, 0.05, 310.0)
    grads = jax.grad(f, argnums=(0, 1, 2))(*x)
    for k, g in enumerate(grads):
        h = 1e-6 * max(1.0, abs(x[k]))
        xp, xm = list(x), list(x)
        xp[k] += h
        xm[k] -= h
        fd = (float(f(*xp)) - float(f(*xm))) / (2 * h)
        assert float(g) == pytest.approx(fd, rel=1e-7)
    assert rocket.PROPELLANTS["lox_lh2"].isp_s == 454.0 and rocket.PROPELLANTS["lox_rp1"].isp_s == 351.0


def test_burnout_time_and_range_vs_direct_integration():
    isp, tw0, big_lambda = 300.0, 1.6, 4.5
    tb = float(rocket.burnout_time_s(isp, tw0, big_lambda))
    # Independent: integrate m dv/dt = T, dm/dt = -T/(g0 Isp) in free space from rest.
    m0 = 1000.0
    thrust = tw0 * G0 * m0
    me = m0 / big_lambda

    def rhs(t, y):
        _s, v, m = y
        return [v, thrust / m, -thrust / (G0 * isp)]

    def burnout(t, y):
        return y[2] - me

    burnout.terminal = True
    sol = solve_ivp(rhs, (0.0, 10 * tb), [0.0, 0.0, m0], events=burnout, rtol=1e-12, atol=1e-9)
    t_end = sol.t_events[0][0]
    s_end, v_end, _ = sol.y_events[0][0]
    assert t_end == pytest.approx(tb, rel=1e-9)
    assert v_end == pytest.approx(G0 * isp * math.log(big_lambda), rel=1e-9)
    assert s_end == pytest.approx(float(rocket.burnout_range_m(isp, tw0, big_lambda)), rel=1e-9)
    # And the range as a quadrature of the closed-form v(t) of §3.2.4.
    quad_range, _ = quad(lambda t: float(rocket.vacuum_speed_mps(t, isp, tw0)), 0.0, tb, epsabs=1e-8, epsrel=1e-12)
    assert quad_range == pytest.approx(s_end, rel=1e-9)


def test_inertial_acceleration_and_its_divergence_time():
    isp, tw0 = 300.0, 1.4
    t = jnp.linspace(0.0, 150.0, 7)
    m0, thrust = 1.0, tw0 * G0
    mass = m0 - thrust / (G0 * isp) * t
    np.testing.assert_allclose(rocket.inertial_acceleration_mps2(t, isp, tw0), thrust / mass, rtol=1e-13)
    t_omega = float(rocket.divergence_time_s(isp, tw0))
    # The mass of an all-propellant rocket reaches zero at t_omega.
    assert m0 - thrust / (G0 * isp) * t_omega == pytest.approx(0.0, abs=1e-12)
    assert float(rocket.inertial_acceleration_mps2(t_omega * (1 - 1e-9), isp, tw0)) > 1e9
    assert float(rocket.specific_thrust(thrust, 0.5)) == pytest.approx(2.0 * tw0)
    assert float(rocket.thrust_to_weight(thrust, m0)) == pytest.approx(tw0)
