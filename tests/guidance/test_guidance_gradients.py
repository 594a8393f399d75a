"""Exact derivatives through the closed loop, against central differences in float64.

The predictor-corrector's solve is differentiated by the implicit function theorem
(:func:`jax.lax.custom_root`), the flight by forward mode through its loops; the result
must be the derivative of the flown miss. The corrector is run to convergence here (six
Newton iterations per cycle): the implicit derivative is that of the converged solve (with
three, one derivative of eight is 2e-4 off: the iterate's residual).

The discrete decisions of the loop move continuously with the parameters: a bank reversal
is flown a fixed delay after the estimated moment the lateral error left the corridor,
and the final-phase hold holds the bank interpolated to the moment the hold speed was
crossed, so the corridor's width and the hold speed have derivatives like the final bank
and the filter gain. The flown miss is piecewise smooth: the attitude response's regimes (braking curve,
deadbeat settling, rate and acceleration limits) and the corrector's bounds are kinks that
the sampled flight crosses as a parameter changes, and a reversal whose switch moves from
one cycle's estimate to the next cycle's makes a small step. Measured on a sample of the
final bank: a quadratic through eleven flights 5e-7 rad apart has the forward-mode slope
to 6e-7, with residuals of 1.5e-8 m; 5e-6 apart, it spans a kink and its slope is 3.5e-4
off. Each derivative is therefore compared with the slope of a robust line through
eleven flights at ``theta + k h`` (k = -5..5, h = 5e-7 in the units of SCALES): the
Theil-Sen slope, then a least-squares line through the points within 3 mm of it (a jump
that a point took would be centimetres; the change between neighbours is a few mm), with
at least seven points kept. A wrong derivative cannot hide in that fit; a point that
jumped cannot spoil it.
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
#: The parameters differentiated, and the unit of each in which the steps are taken.
PARAMETERS = ("final_bank_rad", "filter_gain", "corridor.width_at_zero", "hold_speed_mps")
SCALES = np.asarray([1.0, 1.0, 1000.0, 1000.0])  # rad, -, m, m/s
#: The line fit's spacing in those units, and its offsets.
LINE_STEP = 5e-7
OFFSETS = np.arange(-5, 6)
#: A point farther than this from the robust line is an outlier (see the module docstring), m.
OUTLIER_M = 3e-3
#: The limiter test's central differences' steps: at 1e-4 the truncation error (h^2 / 6
#: times the third derivative) is still ~1e-6 relative.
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
    """u = PARAMETERS / SCALES -> (4,) misses of the four samples, m."""
    base = G.PredictorCorrector(model=G.onboard_model(apollo), target=apollo_target, newton_iterations=6)

    def misses(u):
        theta = u * SCALES
        law = eqx.tree_at(lambda l: (l.final_bank_rad, l.filter_gain, l.corridor.width_at_zero, l.hold_speed_mps),
                          base, tuple(theta[k] for k in range(len(PARAMETERS))))
        return jax.vmap(lambda q: G.simulate_guided(q, law).miss_m)(dispersed)

    return misses


def robust_slope(x: np.ndarray, y: np.ndarray) -> tuple[float, int]:
    """(slope, points kept): the least-squares line through the points within
    ``OUTLIER_M`` of the Theil-Sen line of ``(x, y)``."""
    i, j = np.triu_indices(len(x), k=1)
    slope = np.median((y[j] - y[i]) / (x[j] - x[i]))
    keep = np.abs(y - slope * x - np.median(y - slope * x)) < OUTLIER_M
    return float(np.polyfit(x[keep], y[keep], 1)[0]), int(keep.sum())


@pytest.fixture(scope="module")
def derivatives(misses_of):
    """theta (scaled), the exact Jacobian (samples x parameters), the robust line slopes and
    the points each kept, and the compiled flight."""
    theta = np.asarray([math.radians(50.0), 0.1, 500.0, 300.0]) / SCALES
    exact = np.asarray(jax.jit(jax.jacfwd(misses_of))(jnp.asarray(theta)))
    flown = jax.jit(misses_of)
    x = LINE_STEP * OFFSETS
    slopes, kept = np.zeros_like(exact), np.zeros(exact.shape, dtype=int)
    for k in range(theta.size):
        ys = np.stack([np.asarray(flown(jnp.asarray(theta).at[k].add(dx))) for dx in x])  # (points, samples)
        for n in range(ys.shape[1]):
            slopes[n, k], kept[n, k] = robust_slope(x, ys[:, n])
    return theta, exact, slopes, kept, flown


def _matches(exact, fds, rtol, atol=0.0):
    """Per element: the exact derivative matches the central difference of one step."""
    return np.any([np.abs(exact - fd) <= atol + rtol * np.abs(fd) for fd in fds], axis=0)


@pytest.mark.slow
def test_the_miss_derivatives_with_respect_to_four_guidance_parameters_match_central_differences(derivatives):
    _, exact, slopes, kept, _ = derivatives
    assert np.all(np.isfinite(exact))
    # Every parameter moves every landing point (more than a metre per unit of SCALES):
    # the corridor and the hold speed too, whose decisions are continuous in them.
    assert np.all(np.abs(exact) > 1.0), exact
    assert np.all(kept >= 7), kept
    # 1e-4: well above the line's own error (points ~1e-8 m off a line of ~1e3 m per unit
    # over a 5e-6 span: 1e-5 relative), well below a missed term.
    np.testing.assert_allclose(exact, slopes, rtol=1e-4, atol=1e-2)


@pytest.mark.slow
def test_a_smoothed_99th_percentile_of_the_dispersed_miss_has_the_chain_rule_derivative(misses_of, derivatives):
    theta, exact, slopes, _, flown = derivatives
    stat = lambda m: smooth_quantile(m, 0.99, TAU_M)  # noqa: E731
    weights = np.asarray(jax.grad(stat)(flown(jnp.asarray(theta))))
    # End to end: forward mode through the four flights and the statistic's implicit root.
    d_stat = np.asarray(jax.jit(jax.jacfwd(lambda t: stat(misses_of(t))))(jnp.asarray(theta)))
    np.testing.assert_allclose(d_stat, weights @ exact, rtol=1e-8)
    # Against the flights' robust slopes, through the statistic's own derivative (tested
    # against differences in tests/optimise/test_robust_stats.py).
    np.testing.assert_allclose(d_stat, weights @ slopes, rtol=1e-4)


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


@pytest.mark.slow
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


#: The predictive lateral logic's parameters differentiated, and their units' scales.
PREDICTIVE_PARAMETERS = ("corridor.width_at_zero", "corridor.width_per_mps2")
PREDICTIVE_SCALES = np.asarray([1000.0, 1e-3])  # m, m/(m/s)^2


@pytest.mark.slow  # about 200 s on two shared cores: a jacfwd and 44 flights of a program of its own
def test_the_predictive_lateral_logic_has_the_derivatives_of_the_flown_miss(apollo, apollo_target, dispersed):
    """The predictive logic's margin (the predicted misses with both signs, two more
    predictions a cycle) is continuous and its reversals go through the same interpolated
    switch, so the miss has derivatives with respect to its widths: the forward-mode
    slope against the robust line of eleven flights, as above."""
    base = G.PredictorCorrector(model=G.onboard_model(apollo), target=apollo_target, newton_iterations=6,
                                corridor=G.PredictedCrossrangeCorridor())

    def misses(u):
        theta = u * PREDICTIVE_SCALES
        law = eqx.tree_at(lambda l: (l.corridor.width_at_zero, l.corridor.width_per_mps2), base, (theta[0], theta[1]))
        return jax.vmap(lambda q: G.simulate_guided(q, law).miss_m)(dispersed)

    theta = np.asarray([800.0, 1e-3]) / PREDICTIVE_SCALES
    exact = np.asarray(jax.jit(jax.jacfwd(misses))(jnp.asarray(theta)))
    flown = jax.jit(misses)
    x = LINE_STEP * OFFSETS
    slopes, kept = np.zeros_like(exact), np.zeros(exact.shape, dtype=int)
    for k in range(theta.size):
        ys = np.stack([np.asarray(flown(jnp.asarray(theta).at[k].add(dx))) for dx in x])
        for n in range(ys.shape[1]):
            slopes[n, k], kept[n, k] = robust_slope(x, ys[:, n])
    assert np.all(np.isfinite(exact))
    assert np.all(kept >= 7), kept
    # The widths move the landings (more than a metre per unit of the scales) on most
    # samples; a sample whose reversals all fall where the margin's other term binds
    # may not feel one of them.
    assert np.mean(np.abs(exact) > 1.0) >= 0.5, exact
    np.testing.assert_allclose(exact, slopes, rtol=1e-4, atol=1e-2)
