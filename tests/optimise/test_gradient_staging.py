"""Gradient-based staging (§3.5) on the project's augmented Lagrangian, against the exact
Lagrange optimum of the theory layer."""

import jax.numpy as jnp
import numpy as np
import pytest

from helpers import ROUNDING, assert_rounding_robust, perturbed

from edla_jax.optimise import gradient_staging
from edla_jax.theory import StagingConstraints, bounded_lagrange_staging, lagrange_staging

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


def _staging_inputs(change, dv, isp, beta):
    """The inputs with ``change`` = (name, relative) applied (None: unchanged)."""
    inputs = {"dv": float(dv), "isp": np.asarray(isp, dtype=float), "beta": np.asarray(beta, dtype=float)}
    if change is not None:
        name, relative = change
        inputs[name] = perturbed(inputs[name], relative)
    return inputs


STAGING_CHANGES = [("dv", ROUNDING), ("isp", -ROUNDING), ("beta", ROUNDING)]


def _staging_quantities(opt):
    return {"mass_ratios": np.asarray(opt.mass_ratios), "total_to_payload": float(opt.total_to_payload)}


def test_a_rounding_level_change_of_the_inputs_moves_the_answer_by_less_than_its_tolerance():
    # Another CPU's rounding: the converged answer must not move past the tolerance the
    # first test asserts. The objective is quadratic in the mass ratios' error at the
    # optimum, so its last digits fix them to about sqrt(eps) ~ 1e-8: a 1e-12 change of the
    # inputs moves them by about that, two orders below the 1e-6 asserted.
    exact = lagrange_staging(DV, ISP, BETA)

    def run(change):
        x = _staging_inputs(change, DV, ISP, BETA)
        return gradient_staging(x["dv"], jnp.asarray(x["isp"]), jnp.asarray(x["beta"]), method="lbfgs")

    def check(opt):
        np.testing.assert_allclose(opt.mass_ratios, exact.mass_ratios, rtol=1e-6)
        assert abs(float(opt.total_to_payload) / float(exact.total_to_payload) - 1.0) < 1e-6

    tol = {"mass_ratios": 1e-6 * float(jnp.max(exact.mass_ratios)), "total_to_payload": 1e-6 * float(exact.total_to_payload)}
    assert_rounding_robust(run, STAGING_CHANGES, _staging_quantities, tol, check=check)


# The Saturn V-like stages of configs/staging_saturn_v.toml: Isp, beta = dry/gross, thrusts.
SAT_ISP = np.array([263.0, 421.0, 421.0])
SAT_BETA = np.array([130.0 / 2290.0, 40.1 / 496.2, 13.5 / 123.0])
SAT_THRUST_N = np.array([34.0e6, 5.1e6, 1.0e6])
SAT_DV, SAT_PAYLOAD_KG, G0 = 9490.0, 47000.0, 9.80665


def _scipy_staging(min_thrust_to_weight, min_stage_mass_kg):
    """The same constrained problem solved by scipy's SLSQP in the mass ratios themselves,
    with the stack masses and thrust-to-weight ratios written out here from §3.5's
    definitions (not through StagingConstraints), from a few starts."""
    from scipy.optimize import minimize

    def stack(mu):
        ratio = mu * (1 - SAT_BETA) / (1 - SAT_BETA * mu)
        return np.cumprod(ratio[::-1])[::-1]

    cons = [{"type": "eq", "fun": lambda mu: (np.sum(G0 * SAT_ISP * np.log(mu)) - SAT_DV) / SAT_DV}]
    for i, n in enumerate(min_thrust_to_weight):
        if n > 0:
            cons.append({"type": "ineq", "fun": lambda mu, i=i, n=n: np.log(SAT_THRUST_N[i] / (G0 * SAT_PAYLOAD_KG * stack(mu)[i]) / n)})
    for i, m in enumerate(min_stage_mass_kg):
        if m > 0:
            cons.append({"type": "ineq", "fun": lambda mu, i=i, m=m: (SAT_PAYLOAD_KG * (stack(mu)[i] - np.append(stack(mu)[1:], 1.0)[i]) - m) / m})
    best = None
    for x0 in (np.exp(SAT_DV / (3 * G0 * SAT_ISP)), np.array([1.5, 3.0, 2.5]), np.array([1.05, 3.5, 2.6])):
        r = minimize(lambda mu: np.log(stack(mu)[0]), x0, method="SLSQP", constraints=cons,
                     bounds=[(1.0, (1 - 1e-9) / b) for b in SAT_BETA], options={"ftol": 1e-15, "maxiter": 500})
        if r.success and (best is None or r.fun < best.fun):
            best = r
    return best


@pytest.mark.parametrize("min_thrust_to_weight, min_stage_mass_kg", [
    ([1.15, 0.75, 0.5], [0.0, 0.0, 0.0]),   # the S-II's J-2s bound the stack it lifts: the S-IC is kept
    ([0.0, 0.0, 0.0], [500e3, 0.0, 0.0]),   # a first stage of at least 500 t
])
def test_the_constrained_optimum_is_scipys(min_thrust_to_weight, min_stage_mass_kg):
    limits = StagingConstraints(SAT_PAYLOAD_KG, thrust_N=SAT_THRUST_N, min_thrust_to_weight=min_thrust_to_weight,
                                min_stage_mass_kg=min_stage_mass_kg)
    opt = gradient_staging(SAT_DV, SAT_ISP, SAT_BETA, constraints=limits)
    ref = _scipy_staging(min_thrust_to_weight, min_stage_mass_kg)
    assert ref is not None
    # Both solvers converge far below 1e-6 (they agree to about 1e-8 in mu, 1e-9 in
    # w_tot,1): 1e-6 is the feasibility tolerance of the staging command, the scale at
    # which a difference would matter.
    def check(o):
        np.testing.assert_allclose(o.mass_ratios, ref.x, rtol=1e-6)
        assert float(o.total_to_payload) == pytest.approx(float(np.exp(ref.fun)), rel=1e-6)
        assert float(o.mass_ratios[0]) > 1.1  # the first stage is kept
        assert float(jnp.max(limits.rows(o.mass_ratios, SAT_BETA))) < 1e-6
        assert abs(float(o.delta_v_mps) - SAT_DV) < 1e-6 * SAT_DV

    check(opt)

    # The same answer, to the tolerances above, under a rounding-level change of the
    # inputs, the payload (which sizes the thrust limits) included: the augmented
    # Lagrangian's outer iterations must have converged the active limit's multiplier
    # (with 12 of them, a relative 1e-12 on the payload moved mu_1 by 2e-6).
    def run(change):
        if change is not None and change[0] == "payload":
            moved = StagingConstraints(perturbed(SAT_PAYLOAD_KG, change[1]), thrust_N=SAT_THRUST_N,
                                       min_thrust_to_weight=min_thrust_to_weight, min_stage_mass_kg=min_stage_mass_kg)
            return gradient_staging(SAT_DV, SAT_ISP, SAT_BETA, constraints=moved)
        x = _staging_inputs(change, SAT_DV, SAT_ISP, SAT_BETA)
        return gradient_staging(x["dv"], x["isp"], x["beta"], constraints=limits)

    def check_rows(o):
        np.testing.assert_allclose(o.mass_ratios, ref.x, rtol=1e-6)
        assert float(o.total_to_payload) == pytest.approx(float(np.exp(ref.fun)), rel=1e-6)

    tol = {"mass_ratios": 1e-6 * float(np.min(ref.x)), "total_to_payload": 1e-6 * float(np.exp(ref.fun))}
    assert_rounding_robust(run, [*STAGING_CHANGES, ("payload", -ROUNDING), ("payload", ROUNDING)], _staging_quantities,
                           tol, reference=opt, check=check_rows)


def test_without_limits_the_bounded_optimum_is_the_enumeration_of_dropped_stages():
    # Exact: each subset of kept stages solved by Lagrange, the lightest feasible kept.
    exact = bounded_lagrange_staging(SAT_DV, SAT_ISP, SAT_BETA)
    opt = gradient_staging(SAT_DV, SAT_ISP, SAT_BETA)
    assert float(exact.mass_ratios[0]) == 1.0 and bool(exact.feasible)
    np.testing.assert_allclose(opt.mass_ratios, exact.mass_ratios, rtol=1e-6)
    assert float(opt.total_to_payload) == pytest.approx(float(exact.total_to_payload), rel=1e-6)
    # A stage dropped at its bound stays dropped, and the answer stays, under a
    # rounding-level change of the inputs.
    tol = {"mass_ratios": 1e-6 * float(np.max(exact.mass_ratios)), "total_to_payload": 1e-6 * float(exact.total_to_payload)}
    assert_rounding_robust(lambda c: gradient_staging(*_staging_inputs(c, SAT_DV, SAT_ISP, SAT_BETA).values()),
                           STAGING_CHANGES, _staging_quantities, tol, reference=opt)
    # Where the Lagrange optimum is feasible, it is the bounded optimum.
    general = lagrange_staging(DV, ISP, BETA)
    np.testing.assert_allclose(bounded_lagrange_staging(DV, ISP, BETA).mass_ratios, general.mass_ratios, rtol=1e-12)


def test_a_lift_off_limit_alone_does_not_keep_a_dropped_first_stage():
    # A stage of zero mass keeps its thrust in T_1/(g0 m_0): with the S-IC dropped the
    # ratio is the S-IC's thrust over the upper stack, far above 1.15 (docs/ascent.md).
    limits = StagingConstraints(SAT_PAYLOAD_KG, thrust_N=SAT_THRUST_N, min_thrust_to_weight=[1.15, 0.0, 0.0])
    opt = gradient_staging(SAT_DV, SAT_ISP, SAT_BETA, constraints=limits)
    assert float(opt.mass_ratios[0]) == pytest.approx(1.0, abs=1e-6)
