"""Gradients of the objective, of every constraint and of the augmented Lagrangian
(the penalty) with respect to the decision vector — the control nodes (in the squashed
coordinate) and log t_f — against central finite differences in float64.

* Fixed-step transcription: every row (objective terms incl. an epigraph peak bound,
  terminal equalities, pointwise heat-rate / load-factor / dynamic-pressure limits, the
  heat load, bank and alpha rate limits). RK4 with a fixed step count is a smooth
  function of z, so central differences with step 1e-6 are accurate to ~1e-9 relative
  (O(h^2) truncation ~1e-12, round-off ~1e-16/1e-6); tolerance rel 1e-6.
* Adaptive transcription, ending on the speed event: final latitude, terminal altitude
  and flight-path angle, and the heat rate on the save grid. The event time moves with
  the nodes and t_f; its sensitivity is in the gradient (an implicit root find). At
  rtol = atol = 1e-12 the step-sequence noise in finite differences is ~rtol/step
  ~1e-7 (see tests/simulation/test_gradients.py for the measurement); tolerance rel 1e-5.
"""

import dataclasses
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import central_difference_jacobian

from edla_jax.config import optimisation_of, parse_config, read_toml
from edla_jax.optimise import AugmentedLagrangian, fixed_step_jacobian

ROOT = Path(__file__).resolve().parents[2]


def shuttle_data(transcription: str) -> dict:
    data = read_toml(ROOT / "configs" / "shuttle_crossrange.toml")
    data["controls"]["alpha_deg"]["values"] = [20.0, 22.0, 18.0]
    data["controls"]["bank_deg"]["values"] = [45.0, 50.0, 40.0]
    data["optimiser"]["transcription"] = transcription
    if transcription == "fixed_step":
        data["optimiser"]["steps"] = 200
        data["controls"]["alpha_deg"]["values"] = [20.0, 22.0, 18.0, 20.0]
        data["controls"]["bank_deg"]["values"] = [45.0, 50.0, 40.0, 45.0]
        data["objective"] = {"terms": [
            {"kind": "max_final_latitude", "weight": 1.0},
            {"kind": "min_heat_load", "weight": 0.1},
            {"kind": "min_peak_load_factor", "weight": 0.01},
        ]}
        data["constraints"] = {
            "max_heat_rate_W_m2": 7.0e5, "max_load_factor_g": 2.0, "max_dynamic_pressure_Pa": 1.5e4,
            "max_heat_load_J_m2": 5.0e8, "max_bank_rate_deg_s": 0.05, "max_alpha_rate_deg_s": 0.02,
            "final": {"altitude_m": 24384.0, "speed_mps": 762.0, "flight_path_deg": -5.0, "heading_deg": 20.0},
        }
    else:
        # The adaptive flight ends on the speed event (v = 762 m/s); t_f is the span end.
        data["simulation"].update(rtol=1e-12, atol=1e-12, save_dt_s=20.0)
        data["constraints"] = {"max_heat_rate_W_m2": 7.0e5,
                               "final": {"altitude_m": 24384.0, "flight_path_deg": -5.0}}
    return data


def _rows(prob, z):
    return prob.evaluate(z).rows()


def _compare(jac, fd, rtol, label):
    scale = np.maximum(np.abs(fd).max(axis=1, keepdims=True), 1e-300)
    # Row-scaled comparison: each row's error relative to that row's largest entry.
    err = np.abs(jac - fd) / scale
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < rtol, (label, worst, jac[worst], fd[worst])


class Compiled:
    """A problem's evaluation and the forward-mode Jacobian of its rows, each compiled
    once for the tests that share the problem."""

    def __init__(self, prob):
        self.evaluate = eqx.filter_jit(lambda z: prob.evaluate(z))
        self.jacfwd = jax.jit(jax.jacfwd(lambda z: _rows(prob, z)))

    def rows(self, z):
        return self.evaluate(z).rows()


@pytest.fixture(scope="module")
def fixed():
    cfg = parse_config(shuttle_data("fixed_step"), "shuttle_grad.toml")
    prob, options = optimisation_of(cfg)
    z = prob.initial_z()
    z = z + 0.05 * jnp.sin(jnp.arange(z.shape[0], dtype=float))  # away from symmetric guesses
    return prob, options, z, Compiled(prob)


def test_fixed_step_every_row_matches_central_differences(fixed):
    prob, _, z, compiled = fixed
    jac = np.asarray(compiled.jacfwd(z))
    fd = central_difference_jacobian(compiled.rows, z, 1e-6)
    assert np.all(np.isfinite(fd)) and jac.shape[0] == fd.shape[0] > 800  # f, 4 terminal, 4 x 201 path, load, rates
    # Only rows that vary: constant rows (e.g. path points at t = 0) are exactly zero.
    live = np.abs(fd).max(axis=1) > 1e-12
    _compare(jac[live], fd[live], 1e-6, "fixed-step rows")
    assert np.all(np.abs(jac[~live]) < 1e-10)
    # The t_f column is in there: it moves every row through the time scale.
    assert np.abs(jac[:, prob.n_alpha + prob.n_bank]).max() > 1e-3


@pytest.mark.parametrize("bounds", [
    "squash",
    # The clip coordinate of the Shuttle configs compiles flights of its own; the squash
    # case checks the same structured Jacobian on the module's compiled flights by default.
    pytest.param("clip", marks=pytest.mark.slow),
])
def test_structured_sqp_jacobian_matches_forward_mode(fixed, bounds):
    """The SQP's Jacobian (discrete forward sensitivities, :func:`fixed_step_jacobian`)
    is the derivative of the same RK4 recursion that forward-mode AD differentiates
    (itself checked against central differences above): equal to rounding, every row
    type included (the node coordinate, squashed or clipped, enters through the same
    jacfwd of the stage controls, so the squash case checks that code path, and the clip
    of the Shuttle configs is the second variant)."""
    prob, _, z, compiled = fixed
    if bounds != prob.bounds:
        prob = dataclasses.replace(prob, bounds=bounds)
        compiled = Compiled(prob)
    z = prob.initial_z() + 0.02 * jnp.cos(jnp.arange(z.shape[0], dtype=float))
    F, jac, _ = jax.jit(lambda z: fixed_step_jacobian(prob, z))(z)
    F0 = np.asarray(compiled.rows(z))
    jac0 = np.asarray(compiled.jacfwd(z))
    np.testing.assert_allclose(np.asarray(F), F0, rtol=1e-12, atol=1e-12)
    live = np.abs(jac0).max(axis=1) > 1e-12
    _compare(np.asarray(jac)[live], jac0[live], 1e-10, "structured vs jacfwd")
    assert np.all(np.abs(np.asarray(jac)[~live]) < 1e-10)


def test_fixed_step_augmented_lagrangian_gradient_matches_central_differences(fixed):
    prob, _, z, compiled = fixed
    F = compiled.rows(z)
    me = sum(prob.final_active)
    n_ineq = F.shape[0] - 1 - me
    rng = np.random.default_rng(0)
    lam = jnp.asarray(rng.normal(size=me))
    nu = jnp.asarray(np.abs(rng.normal(size=n_ineq)))
    mu = jnp.asarray(30.0)

    def value(z):
        return AugmentedLagrangian.lagrangian(prob.evaluate(z), lam, nu, mu)

    grad = np.asarray(jax.jit(jax.grad(value))(z))
    # The differences evaluate L on the module's compiled evaluation.
    fd = central_difference_jacobian(
        lambda z: jnp.atleast_1d(AugmentedLagrangian.lagrangian(compiled.evaluate(z), lam, nu, mu)), z, 1e-6)[0]
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


@pytest.fixture(scope="module")
def adaptive():
    cfg = parse_config(shuttle_data("adaptive"), "shuttle_grad.toml")
    prob, _ = optimisation_of(cfg)
    z = prob.initial_z()
    return prob, z


@pytest.mark.slow  # the adaptive transcription's fixture, whose row check runs under -m slow too
def test_adaptive_flight_ends_on_the_speed_event(adaptive):
    from edla_jax.simulation import TrajectoryStatus, simulate

    prob, z = adaptive
    problem, _, _ = prob.unpack(z)
    traj = jax.jit(simulate)(problem)
    assert int(traj.status) == TrajectoryStatus.speed_reached
    assert abs(float(traj.final_state[3]) - 762.0) < 1e-6
    assert prob.free_final_time and prob.tie_span  # the span end t_f is a decision variable


@pytest.mark.slow  # gradients through the terminating events: tests/simulation/test_gradients.py in the default suite
def test_adaptive_event_ended_rows_match_central_differences(adaptive):
    prob, z = adaptive

    def rows(z):
        F = _rows(prob, z)
        # objective, final h, final gamma, and the heat rate at a few save points
        return jnp.concatenate([F[:3], F[3 + 20:3 + 80:10]])

    jac = np.asarray(jax.jit(jax.jacrev(rows))(z))
    fd = central_difference_jacobian(jax.jit(rows), z, 1e-5)
    _compare(jac, fd, 1e-5, "adaptive rows")
    assert np.abs(jac[:, -1]).max() > 1e-3  # t_f matters
