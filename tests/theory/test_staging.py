"""Optimal staging (§3.5): the Lagrange solution and the closed forms."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.theory import staging as st
from edla_jax.models.constants import G0_STANDARD_MPS2 as G0

# A feasible three-stage case of mixed Isp and beta (all mu_i > 1 at the optimum).
ISP = jnp.array([300.0, 350.0, 420.0])
BETA = jnp.array([0.08, 0.10, 0.12])
DV = 9300.0


@pytest.fixture(scope="module")
def general():
    return st.lagrange_staging(DV, ISP, BETA)


def test_equal_stages_reproduce_the_notes_example():
    # The notes: Dv = 3 g0 Isp, three stages, beta = 0.1: mu = e, w_tot,i/w_tot,i+1 ~ 3.36.
    isp, beta = 300.0, 0.1
    dv = 3 * G0 * isp
    closed = st.equal_stage_staging(dv, 3, isp, beta)
    exact = st.lagrange_staging(dv, [isp] * 3, [beta] * 3)
    np.testing.assert_allclose(exact.mass_ratios, math.e, rtol=1e-12)
    np.testing.assert_allclose(closed.mass_ratios, math.e, rtol=1e-15)
    ratio = math.e * (1 - beta) / (1 - math.e * beta)
    assert ratio == pytest.approx(3.36, abs=0.005)
    np.testing.assert_allclose(exact.stack_to_payload[:-1] / exact.stack_to_payload[1:], ratio, rtol=1e-12)
    assert float(exact.total_to_payload) == pytest.approx(ratio**3, rel=1e-12)
    assert float(exact.lagrange_multiplier_s_m) == pytest.approx(float(closed.lagrange_multiplier_s_m), rel=1e-10)


def test_two_stage_linear_relation():
    isp, beta = jnp.array([330.0, 450.0]), jnp.array([0.07, 0.12])
    two = st.two_stage_staging(8000.0, isp, beta)
    mu = two.mass_ratios
    c = G0 * isp
    # The notes' linear relation c1 (1 - mu1 beta1) = c2 (1 - mu2 beta2), and the constraint.
    assert float(c[0] * (1 - mu[0] * beta[0])) == pytest.approx(float(c[1] * (1 - mu[1] * beta[1])), rel=1e-12)
    assert float(two.delta_v_mps) == pytest.approx(8000.0, rel=1e-12)
    general = st.lagrange_staging(8000.0, isp, beta)
    np.testing.assert_allclose(two.mass_ratios, general.mass_ratios, rtol=1e-10)
    # Equal Isp: the explicit form mu1 = sqrt(exp(Dv/c) beta2/beta1).
    eq = st.two_stage_staging(8000.0, [400.0, 400.0], beta)
    expected = math.sqrt(math.exp(8000.0 / (G0 * 400.0)) * float(beta[1] / beta[0]))
    assert float(eq.mass_ratios[0]) == pytest.approx(expected, rel=1e-12)


def test_general_case_is_a_stationary_point_and_a_minimum(general):
    assert bool(general.feasible)
    assert float(general.delta_v_mps) == pytest.approx(DV, rel=1e-12)
    # grad J* = 0 in mu (the n first-order conditions), and dJ*/dlambda = phi = 0.
    grad = jax.grad(st.augmented_index)(general.mass_ratios, general.lagrange_multiplier_s_m, DV, ISP, BETA)
    # |dJ/dmu_i| is O(1): 1e-9 is far below it and above the rounding of mu (1e-15).
    np.testing.assert_allclose(grad, 0.0, atol=1e-9)
    # No nearby feasible point is lighter: perturb the mass ratios, restore the Delta-v by
    # scaling all log mu_i (a point of the constraint surface), compare w_tot,1.
    rng = np.random.default_rng(0)
    c = G0 * np.asarray(ISP)
    log_mu = np.log(np.asarray(general.mass_ratios))
    best = float(general.total_to_payload)
    for scale in (1e-4, 1e-3, 1e-2, 5e-2):
        for _ in range(40):
            trial = log_mu + scale * rng.standard_normal(3)
            trial *= DV / np.sum(c * trial)
            mu = np.exp(trial)
            if np.all(mu > 1) and np.all(np.asarray(BETA) * mu < 1):
                assert float(st.total_to_payload(mu, BETA)) >= best * (1 - 1e-13)


def test_infeasible_cases_are_flagged():
    # More Delta-v than the zero-payload limit.
    too_much = 1.01 * float(st.max_delta_v_mps(ISP, BETA))
    assert not bool(st.lagrange_staging(too_much, ISP, BETA).feasible)
    # A low-Isp first stage under two hydrogen stages: the unconstrained optimum wants
    # mu_1 < 1 (a stage of negative mass).
    sat = st.lagrange_staging(9300.0, [263.0, 421.0, 421.0], [0.0568, 0.0808, 0.1098])
    assert float(sat.mass_ratios[0]) < 1.0 and not bool(sat.feasible)


def test_stage_weights_reproduce_the_mass_ratio_definition(general):
    w, stack = st.stage_weights(general.mass_ratios, BETA)
    above = np.concatenate([np.asarray(stack[1:]), [1.0]])
    # mu_i = (w_i + w_tot,i+1)/(beta_i w_i + w_tot,i+1), the definition of §3.5.
    np.testing.assert_allclose((w + above) / (BETA * w + above), general.mass_ratios, rtol=1e-12)
    assert float(stack[0]) == pytest.approx(1.0 + float(jnp.sum(w)), rel=1e-14)


def test_thrust_to_weight_at_ignition_of_the_saturn_v_stack():
    # The Saturn V's own staging (gross masses 2,290, 496.2, 123 t; dry 130, 40.1, 13.5 t;
    # 47 t payload): mu_i from the masses, then T_i/(g0 m_stack,i) against the hand sums.
    gross, dry, payload = np.array([2290e3, 496.2e3, 123e3]), np.array([130e3, 40.1e3, 13.5e3]), 47e3
    beta = dry / gross
    above = np.array([gross[1] + gross[2] + payload, gross[2] + payload, payload])
    mu = (gross + above) / (dry + above)
    thrust = np.array([34.0e6, 5.1e6, 1.0e6])
    tw = st.thrust_to_weight_at_ignition(mu, beta, thrust, payload)
    np.testing.assert_allclose(tw, thrust / (9.80665 * (gross + above)), rtol=1e-12)
    assert float(tw[0]) == pytest.approx(1.1729, abs=1e-4)
    # The rows are relative excesses: met (<= 0) for bounds under the values, positive over.
    limits = st.StagingConstraints(payload, thrust_N=thrust, min_thrust_to_weight=[1.0, 0.8, 0.0],
                                   max_stage_mass_kg=[3000e3, 400e3, np.inf])
    rows = np.asarray(limits.rows(mu, beta))
    names = limits.row_names()
    assert rows[names.index("min_thrust_to_weight.stage_1")] == pytest.approx(np.log(1.0 / float(tw[0])))
    assert rows[names.index("min_thrust_to_weight.stage_2")] > 0  # 0.78 < 0.8
    assert rows[names.index("max_stage_mass_kg.stage_2")] == pytest.approx(496.2 / 400 - 1)
    assert rows[names.index("max_stage_mass_kg.stage_3")] == -1.0  # absent
    assert int(np.sum(np.asarray(limits.present()))) == 4


def test_limit_rows_gradients_match_central_differences():
    # The gradient method descends on these rows: their derivatives in mu, at a staging
    # where every bound is present, against central differences (float64).
    from jax.test_util import check_grads

    beta = jnp.array([0.057, 0.081, 0.110])
    limits = st.StagingConstraints(47e3, thrust_N=[34e6, 5.1e6, 1e6], min_thrust_to_weight=[1.1, 0.7, 0.5],
                                   max_thrust_to_weight=[5.0, 2.0, 2.0], min_stage_mass_kg=[1e5, 1e5, 1e4],
                                   max_stage_mass_kg=[3e6, 1e6, 2e5])
    check_grads(lambda mu: limits.rows(mu, beta), (jnp.array([1.2, 3.5, 2.6]),), order=1, modes=["fwd", "rev"])


def test_the_multiplier_is_the_log_weight_s_sensitivity_to_the_delta_v(general):
    """d ln(w_tot)/d(Dv) = -lambda at the optimum (the envelope theorem for J* = J + lambda phi),
    which the staging command uses to compare designs at the required Dv: against central
    differences of the exact optimum at +-1 m/s. Their truncation error is h^2/6 of the third
    derivative, about (h/c)^2 ~ 1e-7 relative for c = g0 Isp ~ 3 km/s; 1e-6 bounds it."""
    h = 1.0
    up, down = st.lagrange_staging(DV + h, ISP, BETA), st.lagrange_staging(DV - h, ISP, BETA)
    slope = (math.log(float(up.total_to_payload)) - math.log(float(down.total_to_payload))) / (2 * h)
    assert slope == pytest.approx(-float(general.lagrange_multiplier_s_m), rel=1e-6)
