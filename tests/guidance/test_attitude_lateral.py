"""The bank response and the lateral logic against closed forms."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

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
    # The last cycle's margin was positive too (no crossing to interpolate): at once.
    def sign(error, speed, current):
        flown, fraction = corridor.reversal(error, speed, current, 1000.0)
        assert float(fraction) == 0.0
        return float(flown)

    assert sign(6000.0, 4000.0, 1.0) == -1.0
    assert sign(-6000.0, 4000.0, -1.0) == 1.0
    assert float(corridor.reversal(4000.0, 4000.0, 1.0, -2000.0)[0]) == 1.0  # inside and falling: kept
    assert sign(4000.0, 2000.0, 1.0) == -1.0  # narrower at 2 km/s: 3 km


def _predicted(plus_m, minus_m):
    return G.PredictedLateralMiss(plus_m, minus_m)


def test_the_predictive_logic_reverses_when_the_other_sign_lands_within_the_corridor():
    corridor = G.PredictedCrossrangeCorridor(width_at_zero=2000.0, width_per_mps=0.0, min_width=0.0)
    # Flying +1 the end drifts left (target 30 km to its right); reversed now it would
    # end 5 km right of the target: outside the 2 km corridor, kept.
    assert float(corridor.margin(_predicted(30e3, -5e3), 0.0, 1.0)) == pytest.approx(-3000.0)
    # Reversed now it would end 1.5 km right: within, and keeping misses by 30 km: due.
    assert float(corridor.margin(_predicted(30e3, -1.5e3), 0.0, 1.0)) == pytest.approx(500.0)
    # Even reversed it would end on the same side (late): due.
    assert float(corridor.margin(_predicted(30e3, 1e3), 0.0, 1.0)) > 0.0
    # Keeping the sign misses by less than the width: kept whatever the other sign does.
    assert float(corridor.margin(_predicted(1.5e3, -0.5e3), 0.0, 1.0)) == pytest.approx(-500.0)
    # The mirror image with the other sign.
    assert float(corridor.margin(_predicted(1.5e3, -30e3), 0.0, -1.0)) == pytest.approx(500.0)


def test_the_predictive_logic_never_reverses_straight_back():
    """At a reversal the new sign's margin is minus the old second term: for any pair of
    predicted misses, the margins with the two signs are never both positive."""
    corridor = G.PredictedCrossrangeCorridor(width_at_zero=2000.0, width_per_mps=0.0, min_width=0.0)
    rng = np.random.default_rng(5)
    pairs = rng.uniform(-50e3, 50e3, size=(2000, 2))
    plus = jax.vmap(lambda p: corridor.margin(_predicted(p[0], p[1]), 0.0, 1.0))(pairs)
    minus = jax.vmap(lambda p: corridor.margin(_predicted(p[0], p[1]), 0.0, -1.0))(pairs)
    assert not np.any((np.asarray(plus) > 0) & (np.asarray(minus) > 0))
    assert np.any(np.asarray(plus) > 0) and np.any(np.asarray(minus) > 0)


def test_only_a_law_with_a_predictor_flies_the_predictive_logic(apollo):
    with pytest.raises(TypeError, match="predictor"):
        G.PredictedCrossrangeCorridor().lateral_error(apollo.initial_state, 0.0, 0.0, apollo.planet)
    table = jnp.linspace(0.0, 1.0, 3)
    with pytest.raises(TypeError, match="predictor"):
        G.ReferenceTracking(G.onboard_model(apollo), G.Target(0.0, 0.0, 5000.0, 100.0), G.PredictedCrossrangeCorridor(),
                            *([table] * 8))


def test_positive_bank_turns_the_heading_left_as_the_lateral_logic_assumes(apollo):

    state = apollo.initial_state.at[0].set(60_000.0)
    rates = []
    for bank in (math.radians(60.0), math.radians(-60.0)):
        force, _ = flight_condition(0.0, state, apollo.vehicle, constant_controls(0.0, bank), apollo.atmosphere,
                                    apollo.planet)
        rates.append(float(DYNAMICS_MODELS["nonrotating"](state, force, apollo.planet)[5]))
    assert rates[0] < 0.0 < rates[1]


def _constant_corridor(width_m=1000.0, delay_periods=0.5):
    return G.CrossrangeCorridor(width_at_zero=width_m, width_per_mps=0.0, width_per_mps2=0.0, min_width=width_m,
                                max_width=width_m, delay_periods=delay_periods)


def test_a_reversal_is_flown_the_delay_after_the_crossing_estimated_from_two_cycles():
    corridor = _constant_corridor()
    # Margins -200 m then -50 m (error 800 m then 950 m, sign +1): 150 m per period, zero
    # a third of a period from now; flown half a period later, 5/6 into the coming period.
    sign, fraction = corridor.reversal(950.0, 5000.0, 1.0, -200.0)
    assert float(sign) == -1.0 and abs(float(fraction) - 5.0 / 6.0) < 1e-12
    # Zero half a period from now: the reversal falls at the next cycle, not this one.
    sign, fraction = corridor.reversal(900.0, 5000.0, 1.0, -300.0)
    assert float(sign) == 1.0 and float(fraction) == 0.0
    # Outside and no longer rising (the crossing was missed, or a hold has ended): at once.
    sign, fraction = corridor.reversal(1500.0, 5000.0, 1.0, 600.0)
    assert float(sign) == -1.0 and float(fraction) == 0.0
    # Inside and falling: kept. The same on the other side with the other sign.
    assert float(corridor.reversal(950.0, 5000.0, 1.0, -10.0)[0]) == 1.0
    sign, fraction = corridor.reversal(-950.0, 5000.0, -1.0, -200.0)
    assert float(sign) == 1.0 and abs(float(fraction) - 5.0 / 6.0) < 1e-12


def test_the_switch_time_moves_continuously_with_the_crossing_across_cycle_boundaries():
    """A lateral error rising linearly through the corridor's edge: for every crossing
    time, the reversal is flown exactly the delay after it, whichever cycle takes it, so
    the switch time is continuous (a first-outside rule would step by whole periods)."""
    for delay in (0.0, 0.5, 0.9):
        corridor = _constant_corridor(delay_periods=delay)
        for crossing in np.linspace(2.0, 4.0, 37):  # in periods
            error = lambda k: 1000.0 + 300.0 * (k - crossing)  # noqa: E731
            previous = float(corridor.margin(error(0), 0.0, 1.0))
            switch = None
            for k in range(1, 8):
                sign, fraction = corridor.reversal(error(k), 0.0, 1.0, previous)
                if float(sign) < 0:
                    switch = k + float(fraction)
                    break
                previous = float(corridor.margin(error(k), 0.0, 1.0))
            assert switch is not None and abs(switch - (crossing + delay)) < 1e-9, (delay, crossing, switch)


def test_the_held_bank_is_the_value_at_the_moment_the_hold_speed_is_crossed():
    # Speeds 320 then 280 m/s about a 300 m/s hold: half-way between the two cycles' values.
    assert abs(float(G.held_on_entry(40.0, 60.0, 320.0, 280.0, 300.0)) - 50.0) < 1e-12
    # Not entering (held already, or the first cycle): the carried value.
    assert float(G.held_on_entry(40.0, 60.0, 290.0, 280.0, 300.0)) == 40.0
    assert float(G.held_on_entry(40.0, 60.0, math.inf, 280.0, 300.0)) == 40.0
    # A value linear in speed, sampled every 20 m/s: whatever the hold speed, the held value
    # is the value at the hold speed (continuous in it, not stepping with the cycles).
    speeds = 400.0 - 20.0 * np.arange(12)
    for hold in np.linspace(250.0, 350.0, 41):
        held = None
        for k in range(1, len(speeds)):
            if speeds[k] < hold:
                held = float(G.held_on_entry(speeds[k - 1], speeds[k], speeds[k - 1], speeds[k], hold))
                break
        assert held is not None and abs(held - hold) < 1e-9
    # Its derivative with respect to the hold speed is the interpolation's.
    d = jax.grad(lambda h: G.held_on_entry(40.0, 60.0, 320.0, 280.0, h))(300.0)
    assert abs(float(d) - (-20.0 / 40.0)) < 1e-12


def test_within_a_dt_squared_of_the_command_the_roll_settles_at_rest_in_two_steps():
    """The deadbeat region of the attitude law (|e - w dt/2| <= a_max dt^2): from any error
    and rate inside it the sampled double integrator lands on the command at rest after
    exactly two steps, and stays there (no chattering about the command)."""
    limits = G.BankLimits()  # a_max dt^2 = 5 deg at dt = 1 s
    dt = 1.0
    for e_deg, w_deg_s in ((2.0, 0.0), (-1.5, 0.5), (0.3, -0.4), (1.0, 1.0)):
        command = math.radians(10.0)
        sigma, rate = command - math.radians(e_deg), math.radians(w_deg_s)
        for _ in range(2):
            a = G.roll_acceleration_rad_s2(sigma, rate, command, limits, dt)
            assert abs(float(a)) <= math.radians(5.0)  # inside the deadbeat region: unsaturated
            sigma, rate = G.bank_after_rad(sigma, rate, a, dt)
        assert abs(float(sigma) - command) < 1e-12 and abs(float(rate)) < 1e-12, (e_deg, w_deg_s)
        a = G.roll_acceleration_rad_s2(sigma, rate, command, limits, dt)
        assert abs(float(a)) < 1e-12
