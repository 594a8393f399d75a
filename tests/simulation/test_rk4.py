"""The one RK4 of the project: its order (the log-log slope of the error against the step,
as diffrax's tests check their tableaux), the tuple-of-scalars form of the batch
integrator, and the per-stage form of the optimiser's transcription."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.simulation import RK4, rk4_step, rk4_step_with_rate, rk4_steps, stage_coefficients


def kepler(t, y):
    """A planar orbit, mu = 1: state (x, y, vx, vy)."""
    x, yy, vx, vy = y[0], y[1], y[2], y[3]
    r3 = (x * x + yy * yy) ** 1.5
    return jnp.stack([vx, vy, -x / r3, -yy / r3])


def _integrate(f, y0, t1, steps, state=lambda y: y):
    h = t1 / steps

    def body(k, y):
        return rk4_step(f, k * h, y, h)

    return jax.lax.fori_loop(0, steps, body, state(y0))


def test_convergence_order_is_four():
    # An eccentric orbit (e = 0.5) over one period: the exact end state is the start.
    e = 0.5
    y0 = jnp.asarray([1.0 - e, 0.0, 0.0, np.sqrt((1.0 + e) / (1.0 - e))])
    period = 2.0 * np.pi  # semi-major axis 1
    # From 800 steps per orbit the error is in its asymptotic range (the step-halving
    # ratios are within 5% of 2^4; at 200 steps the h^5 term still lifts the slope to
    # 4.14) and stays far above rounding (~1e-12 at 6400 steps).
    steps = np.asarray([800, 1600, 3200, 6400])
    errors = [float(jnp.max(jnp.abs(jax.jit(_integrate, static_argnums=(0, 3))(kepler, y0, period, int(n)) - y0)))
              for n in steps]
    slope = np.polyfit(np.log(period / steps), np.log(errors), 1)[0]
    # The asymptotic slope is the order: 4 for RK4 (2nd or 3rd order would be off by 1+).
    assert slope == pytest.approx(RK4.order, abs=0.1), (slope, errors)


def test_tuple_state_takes_the_same_steps_as_the_array_state():
    # The batch integrator carries its state as a tuple of scalars (one array per
    # component when vmapped): the same step on a different pytree. XLA may fuse and
    # contract the array and the scalar forms differently (an ulp or so per operation),
    # so over 50 steps they agree to rounding, 1e-13 relative, not to the bit; a wrong
    # stage or weight would be off by far more than rounding.
    y0 = jnp.asarray([0.5, 0.0, 0.0, np.sqrt(3.0)])

    def tuple_field(t, y):
        return tuple(kepler(t, jnp.stack(y)))

    a = _integrate(kepler, y0, 3.0, 50)
    b = _integrate(tuple_field, y0, 3.0, 50, state=lambda y: tuple(y))
    np.testing.assert_allclose(np.asarray(jnp.stack(b)), np.asarray(a), rtol=1e-13, atol=1e-15)


def test_stage_form_is_the_same_step():
    """One stage per pass (``y + c_i dt k_{i-1}``, weights ``w_i / W``), as the optimiser's
    transcription loops, is the tableau's step."""
    c = stage_coefficients()
    y = jnp.asarray([0.5, 0.1, 0.2, 1.5])
    h = 0.05
    k_prev = jnp.zeros_like(y)
    acc = jnp.zeros_like(y)
    for i in range(4):
        k_prev = kepler(c.input_fraction[i] * h, y + c.input_fraction[i] * h * k_prev)
        acc = acc + c.weight_numerator[i] * k_prev
    staged = y + h / c.weight_denominator * acc
    np.testing.assert_allclose(np.asarray(staged), np.asarray(rk4_step(kepler, 0.0, y, h)), rtol=1e-15, atol=1e-16)


def test_the_tableau_is_consistent():
    # sum b = 1 and c_i = sum_j a_ij: a consistent explicit method.
    assert sum(n / d for n, d in RK4.b) == pytest.approx(1.0, abs=1e-15)
    for ci, row in zip(RK4.c, RK4.a):
        assert ci[0] / ci[1] == pytest.approx(sum(n / d for n, d in row), abs=1e-15)


def test_stagewise_steps_are_rk4_steps_to_rounding():
    """rk4_steps (one stage per loop pass) takes the same steps as rk4_step in a loop,
    forward and backward in time: the two differ only in the order the stage weights are
    summed, a few ulps of the state over 40 steps of an eccentric orbit."""
    e = 0.5
    y0 = jnp.asarray([1.0 - e, 0.0, 0.0, np.sqrt((1.0 + e) / (1.0 - e))])
    for t1 in (2.0, -2.0):
        stepped = jax.jit(_integrate, static_argnums=(0, 3))(kepler, y0, t1, 40)
        stagewise = jax.jit(rk4_steps, static_argnums=(0, 4))(kepler, 0.0, y0, t1 / 40, 40)
        np.testing.assert_allclose(np.asarray(stagewise), np.asarray(stepped), rtol=1e-13, atol=1e-13)


def test_step_with_rate_is_the_step_and_the_rate_at_its_end():
    """rk4_step_with_rate (stages 2-4 and the end point's rate as four passes of one loop,
    as the batch integrator steps) gives rk4_step's step, to the rounding of the summed
    stage weights, and the vector field's rate and other outputs at the new point; the
    start's rate is the one given (first same as last), on a tuple-of-scalars state, forward
    and backward in time."""
    y = (0.5, 0.1, 0.2, 1.5)
    y = tuple(jnp.asarray(v) for v in y)

    def field(t, y):
        rate = tuple(kepler(t, jnp.stack(y)))
        return rate, jnp.stack([t, jnp.hypot(y[0], y[1])])

    for h in (0.05, -0.05):
        y_next, (rate, aux) = jax.jit(rk4_step_with_rate, static_argnums=0)(field, 0.3, y, h, field(0.3, y))
        expected = rk4_step(lambda t, y_: field(t, y_)[0], 0.3, y, h)
        np.testing.assert_allclose(np.asarray(jnp.stack(y_next)), np.asarray(jnp.stack(expected)), rtol=1e-15, atol=1e-16)
        rate_end, aux_end = field(0.3 + h, y_next)
        np.testing.assert_allclose(np.asarray(jnp.stack(rate)), np.asarray(jnp.stack(rate_end)), rtol=1e-15, atol=1e-16)
        np.testing.assert_allclose(np.asarray(aux), np.asarray(aux_end), rtol=1e-15, atol=0.0)
    # The given start rate is the first stage: a wrong one moves the step.
    wrong = (tuple(2.0 * k for k in field(0.3, y)[0]), field(0.3, y)[1])
    moved, _ = rk4_step_with_rate(field, 0.3, y, 0.05, wrong)
    right = rk4_step(lambda t, y_: field(t, y_)[0], 0.3, y, 0.05)
    assert float(jnp.max(jnp.abs(jnp.stack(moved) - jnp.stack(right)))) > 1e-6
