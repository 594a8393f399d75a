"""The bank response and the lateral logic against closed forms."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from edla_jax import guidance as G
from edla_jax.dynamics import DYNAMICS_MODELS
from edla_jax.simulation import constant_controls, flight_condition


def _respond(command_rad, limits, dt, steps, sigma0=0.0):
    def step(carry, _):
        sigma, rate = carry
        a = G.roll_acceleration_rad_s2(sigma, rate, command_rad, limits, dt)
        sigma, rate = G.bank_after_rad(sigma, rate, a, dt)
        return (sigma, rate), (sigma, rate, a)

    _, out = jax.lax.scan(step, (jnp.asarray(sigma0), jnp.asarray(0.0)), None, length=steps)
    return [np.asarray(x) for x in out]


def test_a_reversal_respects_the_rate_and_acceleration_limits_and_settles_on_command():
    limits = G.BankLimits()  # 20 deg/s, 5 deg/s^2
    sigma, rate, accel = _respond(math.radians(-70.0), limits, 0.1, 400, sigma0=math.radians(70.0))
    assert np.max(np.abs(rate)) <= math.radians(20.0) * (1 + 1e-12)
    assert np.max(np.abs(accel)) <= math.radians(5.0) * (1 + 1e-12)
    # The time-optimal rest-to-rest roll of 140 deg: accelerate 4 s to 20 deg/s, cruise,
    # brake 4 s: 4 + 140/20 = 11 s. The discrete braking law reaches the command within a
    # step of that (0.1 s steps), without overshoot.
    arrived = (np.argmax(np.abs(sigma - math.radians(-70.0)) < math.radians(0.01)) + 1) * 0.1
    assert 11.0 - 1e-9 <= arrived <= 11.1 + 1e-9
    assert np.max(np.abs(sigma[-50:] - math.radians(-70.0))) < 1e-6
    # Rolling through wings level (lift up), never beyond the command.
    assert np.min(sigma) >= math.radians(-70.0) - 1e-9


def test_a_small_step_without_reaching_the_rate_limit_takes_the_bang_bang_time():
    limits = G.BankLimits()
    sigma, rate, _ = _respond(math.radians(10.0), limits, 0.05, 400)
    # Triangle profile: t = 2 sqrt(theta / a) = 2 sqrt(10 / 5) s = 2.83 s.
    arrived = (np.argmax(np.abs(sigma - math.radians(10.0)) < math.radians(0.01)) + 1) * 0.05
    # The optimum is within 0.01 deg sqrt(2 * 0.01 / 5) s = 0.063 s before the end.
    assert 2.0 * math.sqrt(2.0) - 0.064 <= arrived <= 2.0 * math.sqrt(2.0) + 0.1  # within two steps
    assert np.max(np.abs(rate)) < math.radians(20.0)


def test_crossrange_and_heading_error_of_a_target_due_east(apollo):
    planet = apollo.planet
    # At the equator heading north, a target 1 deg east is 111 km to the right of the track.
    state = jnp.asarray([10_000.0, 0.0, 0.0, 5000.0, 0.0, 0.0, 1000.0])
    cross = G.CrossrangeCorridor().lateral_error(state, 0.0, math.radians(1.0), planet)
    assert abs(float(cross) - planet.radius_m * math.radians(1.0)) < 1.0
    heading = G.HeadingCorridor().lateral_error(state, 0.0, math.radians(1.0), planet)
    assert abs(float(heading) - math.pi / 2) < 1e-12
    # Heading straight at the target: no lateral error.
    state_east = state.at[5].set(math.pi / 2)
    assert abs(float(G.CrossrangeCorridor().lateral_error(state_east, 0.0, math.radians(1.0), planet))) < 1e-6


def test_the_corridor_reverses_towards_the_target_only_outside_its_width():
    corridor = G.CrossrangeCorridor(width_at_zero=1000.0, width_per_mps=1.0, width_per_mps2=0.0, min_width=0.0,
                                    max_width=1e9)
    # width at 4000 m/s: 5 km. Target 6 km to the right: sigma < 0 turns right (DESIGN.md).
    assert float(corridor.bank_sign(6000.0, 4000.0, 1.0)) == -1.0
    assert float(corridor.bank_sign(-6000.0, 4000.0, -1.0)) == 1.0
    assert float(corridor.bank_sign(4000.0, 4000.0, 1.0)) == 1.0  # inside: kept
    assert float(corridor.bank_sign(4000.0, 2000.0, 1.0)) == -1.0  # narrower at 2 km/s: 3 km


def test_positive_bank_turns_the_heading_left_as_the_lateral_logic_assumes(apollo):

    state = apollo.initial_state.at[0].set(60_000.0)
    rates = []
    for bank in (math.radians(60.0), math.radians(-60.0)):
        force, _ = flight_condition(0.0, state, apollo.vehicle, constant_controls(0.0, bank), apollo.atmosphere,
                                    apollo.planet)
        rates.append(float(DYNAMICS_MODELS["nonrotating"](state, force, apollo.planet)[5]))
    assert rates[0] < 0.0 < rates[1]
