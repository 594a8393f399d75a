"""Gradient-based staging (§3.5) on the project's augmented Lagrangian, against the exact
Lagrange optimum of the theory layer."""

import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.optimise import gradient_staging
from edla_jax.theory import lagrange_staging

# A feasible three-stage case of mixed Isp and beta (all mu_i > 1 at the optimum).
ISP = jnp.array([300.0, 350.0, 420.0])
BETA = jnp.array([0.08, 0.10, 0.12])
DV = 9300.0


def test_gradient_optimiser_reaches_the_lagrange_optimum():
    general = lagrange_staging(DV, ISP, BETA)
    opt = gradient_staging(DV, ISP, BETA, method="lbfgs")
    # L-BFGS converges to the solver's precision; the tolerances are those of the
    # constraint's scale (1e-6 of the delta-v).
    assert abs(float(opt.total_to_payload) / float(general.total_to_payload) - 1.0) < 1e-6
    np.testing.assert_allclose(opt.mass_ratios, general.mass_ratios, rtol=1e-6)
    assert float(opt.lagrange_multiplier_s_m) == pytest.approx(float(general.lagrange_multiplier_s_m), rel=1e-5)


def test_the_bounded_optimum_drops_a_stage_the_lagrange_optimum_gives_negative_mass():
    # A low-Isp first stage under two hydrogen stages: the unconstrained optimum wants
    # mu_1 < 1 (a stage of negative mass); the bounded optimiser puts mu_1 on its bound,
    # which is the two-stage optimum.
    bounded = gradient_staging(9300.0, [263.0, 421.0, 421.0], [0.0568, 0.0808, 0.1098])
    two = lagrange_staging(9300.0, [421.0, 421.0], [0.0808, 0.1098])
    assert float(bounded.mass_ratios[0]) == pytest.approx(1.0, abs=1e-6)
    assert float(bounded.total_to_payload) == pytest.approx(float(two.total_to_payload), rel=1e-6)


def test_a_rounding_level_change_of_the_inputs_moves_the_answer_by_less_than_its_tolerance():
    # Another CPU's rounding: the converged answer must not move past the tolerance the
    # first test asserts. The objective is quadratic in the mass ratios' error at the
    # optimum, so its last digits fix them to about sqrt(eps) ~ 1e-8: a 1e-12 change of the
    # inputs moves them by about that, two orders below the 1e-6 asserted.
    exact = lagrange_staging(DV, ISP, BETA)
    moved = gradient_staging(DV * (1 + 1e-12), ISP * (1 + 1e-12), BETA)
    np.testing.assert_allclose(moved.mass_ratios, exact.mass_ratios, rtol=1e-6)
    assert abs(float(moved.total_to_payload) / float(exact.total_to_payload) - 1.0) < 1e-6
