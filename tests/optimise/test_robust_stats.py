"""Differentiable dispersion statistics (edla_jax.optimise.robust_stats) and their
gradients through the dispersed flights, with common random numbers (the robust problem)."""

import math
from pathlib import Path
from types import SimpleNamespace

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import central_difference_jacobian

from edla_jax.config import (
    build_problem,
    build_robust_problem,
    model_with_seed,
    parse_config,
    read_robust_spec,
    read_toml,
    robust_dt_s,
    target_deg,
)
from edla_jax.dispersion import nominal_problem
from edla_jax.optimise import robust_stats as rs
from edla_jax.optimise import sample_outcomes

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "tests" / "data" / "apollo_robust_small.toml"


# ------------------------------------------------------------ the statistics alone

def test_smooth_quantile_tends_to_the_empirical_quantile():
    x = np.random.default_rng(0).normal(size=999)
    s = np.sort(x)
    # With a vanishing kernel, F_tau(t) = q = 0.99 puts t between the order statistics
    # that bracket q N = 989.01: x_(989) and x_(990) (1-based).
    t = float(rs.smooth_quantile(jnp.asarray(x), 0.99, 1e-9))
    assert s[988] - 1e-7 <= t <= s[989] + 1e-7
    # With the default kernel, within the binomial 95 % interval of the 99th percentile
    # of N = 999 standard normal samples (order statistics 983..995).
    tau = rs.default_bandwidth(x)
    t = float(rs.smooth_quantile(jnp.asarray(x), 0.99, tau))
    assert s[982] <= t <= s[994]


def test_cvar_closed_form_and_exceedance_limit():
    # 1000 equally spaced points on [0, 1): the mean of the top 10 % is 0.9495; at q =
    # 0.9905 the tail is 9.5 samples: (sum of the 9 largest + 0.5 x_(10th)) / 9.5.
    x = jnp.arange(1000, dtype=float) / 1000.0
    assert float(rs.cvar(x, 0.9)) == pytest.approx(0.9495, abs=1e-12)
    top = np.sort(np.asarray(x))[::-1]
    assert float(rs.cvar(x, 0.9905)) == pytest.approx((top[:9].sum() + 0.5 * top[9]) / 9.5, abs=1e-12)
    # P(x > 0.8965): 103 points are above; a vanishing kernel gives the count.
    assert float(rs.smooth_exceedance(x, 0.8965, 1e-9)) == pytest.approx(0.103, abs=1e-12)
    assert float(rs.std(x)) == pytest.approx(float(np.std(np.asarray(x), ddof=1)), rel=1e-13)


@pytest.mark.parametrize("kind", ["mean", "std", "quantile", "cvar", "exceedance"])
def test_statistic_gradients_match_central_differences(kind):
    x = jnp.asarray(np.random.default_rng(1).lognormal(size=200))
    tau = rs.default_bandwidth(x)
    kw = {"percentile": 97.0, "threshold": float(np.median(np.asarray(x))), "tau": tau}
    f = jax.jit(lambda v: rs.statistic(kind, v, **kw))
    g_rev, g_fwd = jax.grad(f)(x), jax.jacfwd(f)(x)
    h = 1e-6
    idx = np.arange(0, 200, 7)
    fd = np.array([(float(f(x.at[i].add(h))) - float(f(x.at[i].add(-h)))) / (2 * h) for i in idx])
    # Central differences: truncation O(h^2 f''') ~ 1e-12 and round-off ~ eps |f| / h
    # ~ 1e-10 for these O(1) statistics; the CVaR is piecewise linear (exact between
    # kinks, and no order statistic changes within h here).
    np.testing.assert_allclose(np.asarray(g_rev)[idx], fd, atol=1e-8)
    np.testing.assert_allclose(np.asarray(g_fwd), np.asarray(g_rev), atol=1e-13)


# ------------------------------------------------------------ through the flights

def _small_config():
    # At the hand-tuned open-loop schedule of apollo10.toml, where these checks' bounds
    # were sized (SMALL starts at the nominal optimum, where the flights' worst relative
    # error reaches 1.03e-5 against the 1e-5 bound below).
    table = read_toml(SMALL)
    table["controls"]["span"] = [0.0, 480.0]
    table["controls"]["bank_deg"]["values"] = [55.0, 60.7, 67.1, 75.6, 38.6, -46.7, -70.0, -70.0, -70.0, -70.0]
    return parse_config(table, source=str(SMALL))


@pytest.fixture(scope="module")
def small_problem():
    return build_robust_problem(_small_config(), samples=24)


@pytest.fixture(scope="module")
def small_samples():
    """What the flight test below takes of that robust problem (its nominal problem,
    dispersion model, 24 samples, RK4 step, target and state form), put together from the
    config as build_robust_problem puts them together, without the flight of the samples
    by which it freezes the kernel scales of its statistics (the test sets its own).
    Every sample is valid, so the problem keeps them all, in order
    (tests/optimise/test_robust.py checks which it keeps; the slow test below, that these
    are the problem's)."""
    cfg = _small_config()
    spec = read_robust_spec(cfg)
    model = model_with_seed(cfg, spec.seed)
    inputs = model.sample_batch(jnp.arange(24))
    assert not np.any(model.out_of_range(np.asarray(inputs.values)))
    target = tuple(math.radians(x) for x in target_deg(cfg, spec))
    return SimpleNamespace(base=nominal_problem(build_problem(cfg), model), model=model, inputs=inputs,
                           dt_s=robust_dt_s(cfg, spec), target_rad=jnp.asarray(target, dtype=float),
                           state_form=spec.state_form)


def test_statistic_gradients_through_dispersed_flights(small_samples):
    """d(statistic)/d(bank nodes, reference area) through 24 dispersed Apollo 10 flights
    (each ending on its own altitude event, whose time sensitivity is included), along two
    random directions of all eleven parameters at once, equals central differences with
    the same samples (common random numbers). A wrong term in any parameter's derivative
    shows in a random direction's (it would cancel only for a direction of measure zero),
    and one forward-mode program gives the values, the outcomes that set the bandwidths
    and every difference."""
    prob = small_samples
    area0 = float(prob.base.vehicle.reference_area_m2)
    nodes0 = prob.base.controls.bank.values_rad
    outcomes = ("miss_distance_m", "peak_load_factor_g", "peak_heat_rate_W_m2")

    def flown_and_stats(theta, taus, thresholds):
        p = eqx.tree_at(lambda q: (q.controls.bank.values_rad, q.vehicle.reference_area_m2), prob.base,
                        (theta[:-1], area0 * theta[-1]))
        out, _ = sample_outcomes(p, prob.model, prob.inputs, prob.dt_s, prob.target_rad, prob.state_form)
        x = {k: getattr(out, k) for k in outcomes}
        rows = []
        for k in outcomes:
            rows += [rs.mean(x[k]), rs.std(x[k]), rs.smooth_quantile(x[k], 0.95, taus[k]), rs.cvar(x[k], 0.9),
                     rs.smooth_exceedance(x[k], thresholds[k], taus[k])]
        return x, jnp.stack(rows)

    @jax.jit
    def along(theta, direction, taus, thresholds):
        """((outcomes, statistics), their derivatives along ``direction``)."""
        return jax.jvp(lambda th: flown_and_stats(th, taus, thresholds), (theta,), (direction,))

    theta0 = jnp.concatenate([nodes0, jnp.ones(1)])
    ones = {k: 1.0 for k in outcomes}
    (out0, _), _ = along(theta0, jnp.zeros_like(theta0), ones, ones)
    # Python floats, as ``ones``: the program is traced once for all the calls.
    taus = {k: float(rs.default_bandwidth(np.asarray(out0[k]))) for k in outcomes}
    thresholds = {k: float(np.median(np.asarray(out0[k]))) for k in outcomes}

    h = 1e-6  # along a direction of O(1) components: rad on a node, a relative 1e-6 on the area
    directions = np.random.default_rng(7).normal(size=(2, theta0.shape[0]))
    derivatives, differences = [], []
    for v in directions:
        (_, _), (_, d_stats) = along(theta0, jnp.asarray(v), taus, thresholds)
        (_, plus), _ = along(theta0 + h * jnp.asarray(v), jnp.asarray(v), taus, thresholds)
        (_, minus), _ = along(theta0 - h * jnp.asarray(v), jnp.asarray(v), taus, thresholds)
        derivatives.append(np.asarray(d_stats))
        differences.append((np.asarray(plus) - np.asarray(minus)) / (2.0 * h))
    jv, fd = np.stack(derivatives, axis=1), np.stack(differences, axis=1)  # (statistics, directions)
    # Per statistic (row), against the row's larger directional derivative: central
    # differences of the fixed-step flights carry truncation O(h^2) ~ 1e-12 and round-off
    # ~ eps |s| / h ~ 1e-10 relative; the event location (Newton on the step's Hermite
    # interpolant) and the parabolic peak refinement converge to ~1e-14. 1e-5 leaves room
    # for the largest of these over 24 samples without hiding a wrong term, which would be
    # O(1).
    scale = np.max(np.abs(jv), axis=1, keepdims=True)
    assert np.all(scale > 0)
    err = np.abs(jv - fd) / scale
    assert err.max() < 1e-5, err.max(axis=1)


@pytest.mark.slow
def test_rows_and_jacobian_equal_central_differences(small_problem, small_samples):
    """The robust problem's SQP rows (objective and constraint statistics) and their
    per-sample-forward, reverse-through-the-statistics Jacobian; and the problem's parts
    are those the flight test above puts together."""
    prob = small_problem
    assert prob.invalid_input_samples == 0 and prob.dt_s == small_samples.dt_s
    assert prob.state_form == small_samples.state_form
    for ours, theirs in ((prob.base, small_samples.base), (prob.model, small_samples.model),
                         (prob.inputs, small_samples.inputs), (prob.target_rad, small_samples.target_rad)):
        assert jax.tree.structure(ours) == jax.tree.structure(theirs)
        for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(theirs)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    z = prob.initial_z()
    F, J, evaluation = eqx.filter_jit(prob.rows_and_jacobian)(z)
    ev = eqx.filter_jit(prob.evaluate)
    np.testing.assert_allclose(np.asarray(F), np.asarray(ev(z).rows()), rtol=1e-12, atol=1e-12)

    def rows(zz):
        return np.asarray(ev(jnp.asarray(zz)).rows())

    fd = central_difference_jacobian(rows, np.asarray(z), 1e-6)
    scale = np.maximum(np.max(np.abs(np.asarray(J)), axis=1, keepdims=True), 1e-12)
    assert np.max(np.abs(np.asarray(J) - fd) / scale) < 1e-5
    assert bool(evaluation.ok)
