"""Exact derivatives through the closed loop, against central differences in float64.

The predictor-corrector's solve is differentiated by the implicit function theorem
(:func:`jax.lax.custom_root`), the flight by forward mode through its loops; the result
must be the derivative of the flown miss. The corrector is run to convergence here (six
Newton iterations per cycle): the implicit derivative is that of the converged solve (with
three, one derivative of eight is 2e-4 off: the iterate's residual).

A sampled-data loop is piecewise smooth: a parameter change moves a reversal, or the last
cycle before the final-phase hold, from one guidance cycle to the next, and the miss jumps
(by centimetres to metres). The derivative is the derivative between the jumps; a central
difference that straddles a jump is off by jump / 2h. The rounding of the flight makes
such jumps too: a last-bit change (another CPU, another XLA fusion) moves isolated
points of the flown miss by 0.01-0.3 m, about one point in nine on a 5e-7 grid. Each
derivative is therefore compared with the central differences of five steps, from 1e-6
to 1e-4, and must match one of them: a difference is spoiled when one of its two points
is, about 2 times in 9, so all five are spoiled about once in 2,000 (if independent),
while a wrong derivative would have to agree with one of five differences to 1e-4. (Two
steps, as this test had, failed once when the rounding changed.)
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import CONFIGS, central_difference_jacobian

from edla_jax import guidance as G
from edla_jax.config import load_config, parse_dispersion
from edla_jax.dispersion import nominal_problem
from edla_jax.optimise.robust_stats import smooth_quantile

SAMPLES = 4
#: The central differences' steps (rad of final bank, and of filter gain): at 1e-4 the
#: truncation error (h^2 / 6 times the third derivative) is still ~1e-6 relative.
STEPS = (1e-6, 2e-6, 5e-6, 2e-5, 1e-4)
#: The miss's smoothing scale in the smoothed 99th percentile, m.
TAU_M = 200.0


@pytest.fixture(scope="module")
def dispersed(apollo):
    """Four samples of the shipped Apollo 10 dispersion (inertial entry, aero, density)."""
    _, model = parse_dispersion(load_config(CONFIGS / "apollo10_dispersion.toml"))
    wrapped = nominal_problem(apollo, model)
    inputs = model.sample_batch(jnp.arange(SAMPLES))
    return jax.vmap(lambda x: model.apply(wrapped, x))(inputs)


@pytest.fixture(scope="module")
def misses_of(apollo, apollo_target, dispersed):
    """theta = (final bank rad, filter gain) -> (4,) misses of the four samples, m."""
    base = G.PredictorCorrector(model=G.onboard_model(apollo), target=apollo_target, newton_iterations=6)

    def misses(theta):
        law = eqx.tree_at(lambda l: (l.final_bank_rad, l.filter_gain), base, (theta[0], theta[1]))
        return jax.vmap(lambda q: G.simulate_guided(q, law).miss_m)(dispersed)

    return misses


@pytest.fixture(scope="module")
def derivatives(misses_of):
    theta = np.asarray([math.radians(50.0), 0.1])
    exact = np.asarray(jax.jit(jax.jacfwd(misses_of))(jnp.asarray(theta)))
    flown = jax.jit(misses_of)
    # The misses are ~1e3 m with derivatives ~1e4 m/rad: at h = 1e-6 the truncation error
    # O(h^2 f''') is ~1e-8 relative, the rounding O(eps f / h) ~1e-7 m/rad.
    fds = [central_difference_jacobian(lambda t: flown(jnp.asarray(t)), theta, h) for h in STEPS]
    return theta, exact, fds, flown


def _matches(exact, fds, rtol, atol=0.0):
    """Per element: the exact derivative matches the central difference of one step."""
    return np.any([np.abs(exact - fd) <= atol + rtol * np.abs(fd) for fd in fds], axis=0)


def test_the_miss_derivatives_with_respect_to_two_guidance_parameters_match_central_differences(derivatives):
    _, exact, fds, _ = derivatives
    assert np.all(np.isfinite(exact))
    assert np.all(np.abs(exact) > 1.0)  # both parameters move every landing point
    # 1e-4: well above the differences' own error (above), well below a missed term.
    assert np.all(_matches(exact, fds, rtol=1e-4, atol=1e-2)), (exact, fds)


def test_a_smoothed_99th_percentile_of_the_dispersed_miss_has_the_chain_rule_derivative(misses_of, derivatives):
    theta, exact, fds, flown = derivatives
    stat = lambda m: smooth_quantile(m, 0.99, TAU_M)  # noqa: E731
    weights = np.asarray(jax.grad(stat)(flown(jnp.asarray(theta))))
    # End to end: forward mode through the four flights and the statistic's implicit root.
    d_stat = np.asarray(jax.jit(jax.jacfwd(lambda t: stat(misses_of(t))))(jnp.asarray(theta)))
    np.testing.assert_allclose(d_stat, weights @ exact, rtol=1e-8)
    # Against differences of the flights: per element the step that straddles no jump
    # (the one that matches), through the statistic's own derivative (tested against
    # differences in tests/optimise/test_robust_stats.py).
    matching = np.stack([np.abs(exact - fd) <= 1e-2 + 1e-4 * np.abs(fd) for fd in fds])
    clean = np.choose(np.argmax(matching, axis=0), fds)
    np.testing.assert_allclose(d_stat, weights @ clean, rtol=1e-4)



#: The load limit of the limiter's derivative test, g.
LIMIT_G = 7.5


@pytest.fixture(scope="module")
def limiter_derivatives(apollo, apollo_target, dispersed):
    """theta = (constraint margin, time constant s) -> the four samples' peak loads (g)
    with the load limiter on; the exact Jacobian, two central differences and the peaks."""
    base = G.PredictorCorrector(model=G.onboard_model(apollo), target=apollo_target, newton_iterations=6,
                                max_load_factor_g=LIMIT_G)

    def peaks(theta):
        law = eqx.tree_at(lambda l: (l.constraint_margin, l.constraint_time_constant_s), base, (theta[0], theta[1]))
        return jax.vmap(lambda q: G.simulate_guided(q, law).peak_load_factor_g)(dispersed)

    theta = np.asarray([0.95, 7.0])
    exact = np.asarray(jax.jit(jax.jacfwd(peaks))(jnp.asarray(theta)))
    flown = jax.jit(peaks)
    fds = [central_difference_jacobian(lambda t: flown(jnp.asarray(t)), theta, h) for h in STEPS]
    return exact, fds, np.asarray(flown(jnp.asarray(theta)))


def test_the_limiter_parameters_have_the_derivatives_of_the_limited_peak_load(limiter_derivatives):
    """The peak load is what the limiter shapes. Where the bank is already lift-up at the
    peak (the limiter saturated) the derivative is zero; where the limiter holds the flight
    at its boundary, a larger margin raises the peak. The miss is not compared here: with
    the limiter on, a 1e-6 change of either parameter moves a reversal from one cycle to
    the next on some samples (jumps of tens of metres), which spoils every difference."""
    exact, fds, peaks = limiter_derivatives
    assert np.all(np.isfinite(exact))
    assert np.all(peaks < LIMIT_G), peaks
    binding = exact[:, 0] > 1.0  # g per unit margin: the boundary moves with the margin
    assert binding.any(), exact
    assert np.all(_matches(exact, fds, rtol=1e-4, atol=1e-9)), (exact, fds)
