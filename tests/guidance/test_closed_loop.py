"""The predictor and the closed-loop integrator against the adaptive diffrax solution of
the same equations (an independent integration: Tsit5 with error control and exact
events, against fixed-step RK4 with interpolated ends)."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax import guidance as G
from edla_jax.dynamics import LAT, LON, PSI
from edla_jax.models import great_circle_angle_rad
from edla_jax.simulation import ControlSchedules, Schedule, SolverSettings, Termination, simulate, specific_energy_J_kg


class ConstantLaw(G.AbstractGuidanceLaw):
    """Commands one bank angle: the closed loop must then fly the open-loop flight."""

    target: G.Target
    bank_rad: jax.Array

    def initial_state(self, t_s, state, bank_rad):
        return G.GuidanceState(parameter=jnp.abs(bank_rad), sign=jnp.sign(bank_rad), command_rad=bank_rad)

    def __call__(self, t_s, state, sensed, carry):
        return self.bank_rad, carry


def _distance_m(a, b, radius_m):
    return float(radius_m * great_circle_angle_rad(a[LAT], a[LON], b[LAT], b[LON]))


#: The adaptive reference flights, compiled once: the tests give it problems of one
#: structure (an energy bank schedule of two nodes, the same settings).
simulate_adaptive = jax.jit(simulate)


def _energy_schedule(problem, target, start_rad, end_rad):
    """A bank linear in specific energy from the entry to the target's energy."""
    e0, ef = specific_energy_J_kg(problem.initial_state, problem.planet), target.energy_J_kg(problem.planet)
    return Schedule([start_rad, end_rad], start=e0, end=ef, lower_rad=-math.pi, upper_rad=math.pi, independent="energy")


def test_the_predictor_lands_where_the_adaptive_solver_does(apollo, apollo_target):
    """The energy-linear bank profile flown by the predictor (RK4, 2 s and 8 s) and by
    :func:`simulate` (the same profile as an energy schedule, rtol 1e-10)."""
    model = G.onboard_model(apollo)
    state = apollo.initial_state
    s0, sf = math.radians(60.0), math.radians(40.0)
    bank = _energy_schedule(apollo, apollo_target, s0, sf)
    reference = eqx.tree_at(lambda p: (p.controls, p.termination, p.settings), apollo,
                            (ControlSchedules(apollo.controls.alpha, bank),
                             Termination(apollo_target.altitude_m, apollo_target.speed_mps, max_time_s=2000.0),
                             SolverSettings(rtol=1e-10, atol=1e-10)))
    exact = simulate_adaptive(reference).final_state
    profile = G.EnergyBankProfile(model.alpha, s0, sf, bank.start, bank.end, jnp.asarray(1.0))
    # The step is an argument of the one compiled prediction (it enters only as a number).
    predict = jax.jit(lambda dt: G.predict_final_state(model, 0.0, state, profile, apollo_target, dt, 2000))
    errors = []
    for dt in (8.0, 2.0):
        final, reached = predict(jnp.asarray(dt))
        assert bool(reached)
        errors.append(_distance_m(final, exact, apollo.planet.radius_m))
    # RK4's O(dt^4) error is far below the end interpolation's, O(dt^2) (linear in the
    # last step); at 2 s the landing point is within 100 m, at least 4x closer than at 8 s.
    assert errors[1] < 100.0, errors
    assert errors[1] < errors[0] / 4.0, errors


def test_a_constant_command_flies_the_open_loop_flight(apollo, apollo_target):
    bank = math.radians(60.0)
    limits = G.BankLimits(max_rate_rad_s=1e3, max_acceleration_rad_s2=1e6)
    # A constant bank as an energy schedule of two equal nodes: the adaptive program of
    # the predictor's test.
    open_loop = eqx.tree_at(lambda p: (p.controls, p.settings), apollo,
                            (ControlSchedules(apollo.controls.alpha, _energy_schedule(apollo, apollo_target, bank, bank)),
                             SolverSettings(rtol=1e-10, atol=1e-10)))
    exact = simulate_adaptive(open_loop)
    law = ConstantLaw(apollo_target, jnp.asarray(bank))
    flight = jax.jit(lambda p, l: G.simulate_guided(p, l, limits=limits, history=True))(open_loop, law)
    assert int(flight.status) == int(exact.status)
    # 1 s RK4 steps: metres of global error; the end is the linear interpolant of its step.
    assert _distance_m(flight.final_state, exact.final_state, apollo.planet.radius_m) < 50.0
    assert abs(float(flight.t_final_s - exact.t_final_s)) < 0.05
    # Peaks over 1 s step points: within (0.5 s / 30 s)^2 ~ 3e-4 of a peak ~30 s wide.
    np.testing.assert_allclose(flight.peak_load_factor_g, exact.peak_load_factor_g, rtol=1e-3)
    np.testing.assert_allclose(flight.heat_load_J_m2, exact.heat_load_J_m2, rtol=1e-3)
    assert float(flight.reversals) == 0.0
    np.testing.assert_allclose(flight.mean_abs_bank_rad, bank, rtol=1e-12)
    cycles = np.isfinite(np.asarray(flight.history.t_s))
    assert cycles.sum() == math.ceil(float(flight.t_final_s) / 2.0)


def test_simulate_flies_a_guidance_loop_instead_of_the_schedule(apollo, apollo_target):
    bank = math.radians(60.0)
    loop = G.GuidedSimulation(ConstantLaw(apollo_target, jnp.asarray(bank)),
                              limits=G.BankLimits(max_rate_rad_s=1e3, max_acceleration_rad_s2=1e6))
    flight = simulate(apollo, guidance=loop)
    assert isinstance(flight, G.GuidedFlight)
    assert flight.history is not None
    # The schedule's 55 deg at t = 0 rolls to the command within two steps (the deadbeat
    # settling of the sampled roll): the mean |bank| is short of it by at most 5 deg x 2 s
    # over the flight.
    np.testing.assert_allclose(flight.max_abs_bank_rad, bank, rtol=1e-12)
    assert 0.0 <= bank - float(flight.mean_abs_bank_rad) <= math.radians(5.0) * 2.0 / float(flight.t_final_s)


class ReversingLaw(G.AbstractGuidanceLaw):
    """Commands +bank until ``reverse_at_s``, then -bank flown from ``switch_fraction`` of
    the period on (the way a reversal's switch time reaches the loop)."""

    target: G.Target
    bank_rad: jax.Array
    reverse_at_s: jax.Array
    switch_fraction: jax.Array

    def initial_state(self, t_s, state, bank_rad):
        return G.GuidanceState(parameter=self.bank_rad, sign=jnp.asarray(1.0), command_rad=self.bank_rad)

    def __call__(self, t_s, state, sensed, carry):
        reversing = (t_s >= self.reverse_at_s) & (carry.sign > 0)
        sign = jnp.where(t_s >= self.reverse_at_s, -1.0, 1.0)
        carry = eqx.tree_at(lambda c: (c.sign, c.command_rad, c.command_before_rad, c.switch_fraction), carry,
                            (sign, sign * self.bank_rad, carry.sign * self.bank_rad,
                             jnp.where(reversing, self.switch_fraction, 0.0)))
        return sign * self.bank_rad, carry


@pytest.mark.slow  # a closed loop of its own compiled; the loop's timing is also checked by the constant-command test
def test_a_switch_within_the_period_flies_as_a_command_given_at_that_moment(apollo, apollo_target):
    """Half-way through a 2 s period (on a step boundary) the switch is the command given
    one 1 s step later by a 1 s loop; between step boundaries the flight is continuous in
    the switch time and has its derivative (the step containing the switch blends the two
    roll accelerations by the time flown under each)."""
    bank, at = math.radians(60.0), 100.0
    fly = jax.jit(lambda law, period: G.simulate_guided(apollo, law, period_s=period, dt_s=1.0).final_state,
                  static_argnums=1)
    halfway = fly(ReversingLaw(apollo_target, bank, at, 0.5), 2.0)
    one_step_later = fly(ReversingLaw(apollo_target, bank, at + 1.0, 0.0), 1.0)
    assert _distance_m(halfway, one_step_later, apollo.planet.radius_m) < 1e-6
    # The landing point moves continuously through the step boundary at f = 0.5 ...
    radius = apollo.planet.radius_m
    lat = lambda f: fly(ReversingLaw(apollo_target, bank, at, f), 2.0)[LAT]  # noqa: E731
    below, above = float(lat(0.5 - 1e-9)), float(lat(0.5 + 1e-9))
    assert abs(above - below) * radius < 1e-3
    # ... and its derivative inside a step is the central difference. Over the reversal's
    # first two periods (the roll takes 11 s: no settling on the command, where the
    # discrete braking law is not smooth), the mean |bank| (above the sensible atmosphere:
    # the heading barely turns yet).
    short = eqx.tree_at(lambda p: p.termination, apollo, Termination(apollo.termination.altitude_m,
                                                                      apollo.termination.speed_mps, max_time_s=4.0))
    end = jax.jit(lambda f: (lambda fl: jnp.stack([fl.mean_abs_bank_rad, fl.final_state[PSI]]))(
        G.simulate_guided(short, ReversingLaw(apollo_target, bank, 2.0, f), period_s=2.0, dt_s=1.0)))
    derivative = jax.jit(jax.jacfwd(end))  # forward mode: the loop is a while loop
    for f in (0.25, 0.75):
        exact = np.asarray(derivative(jnp.asarray(f)))
        h = 1e-6
        fd = (np.asarray(end(jnp.asarray(f + h))) - np.asarray(end(jnp.asarray(f - h)))) / (2 * h)
        # A later switch keeps the old bank longer: mean |bank| up.
        assert exact[0] > 1e-2, exact
        # Central differences in float64 at h = 1e-6: truncation ~h^2, rounding ~1e-16 / h.
        np.testing.assert_allclose(exact, fd, rtol=1e-6, atol=1e-9)
