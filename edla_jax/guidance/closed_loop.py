"""The closed loop: a guidance law flown inside the integration of the true trajectory.

:func:`simulate_guided` integrates the problem's equations of motion (the true planet,
atmosphere and vehicle: a dispersed problem is the truth) with classical RK4 at a fixed
step, and every guidance period (a whole number of steps):

1. the navigation gives the navigated state (the true state plus a navigation error);
2. the accelerometers give the sensed lift and drag (true, per unit mass);
3. the law returns the bank command and its next carried state;
4. over the period's steps the bank follows the command through the rate- and
   acceleration-limited attitude response of :mod:`edla_jax.guidance.attitude`; a law
   may change its command within the period (a bank reversal flown from the fraction
   ``switch_fraction`` of the period on, :class:`edla_jax.guidance.GuidanceState`): the
   step containing the switch flies the two commands' roll accelerations weighted by
   the time under each.

The flight ends at the problem's events (altitude, speed, skip-out, non-finite state,
max time: the codes of :class:`edla_jax.simulation.TrajectoryStatus`), each located
inside its step by linear interpolation of the event function. The result,
:class:`GuidedFlight`, is a :class:`edla_jax.simulation.FlightOutcome` (the same
peaks, heat load, final state and envelope as the fixed-step integrator's) with the miss distance from the
law's target, the reversal count and a summary of the bank history; with
``history=True`` it also holds the per-cycle history (NaN after the end).

The loop is a bounded ``lax.while_loop`` over guidance cycles around a ``fori_loop`` over
the period's steps: jit- and vmap-compatible; forward-mode derivatives (``jax.jvp``,
``jax.jacfwd``) go through it, and through the law's implicit solve.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from ..dynamics import DYNAMICS_MODELS, GAMMA, LAT, LON, MASS, PSI, STATE_SIZE, H, V
from ..models import great_circle_angle_rad
from ..simulation import (
    EntryProblem,
    FlightOutcome,
    Schedule,
    TrajectoryStatus,
    check_initial_state,
    flight_condition,
    peak_fields,
    require_simple_environment,
    rk4_step,
)
from ..simulation.jit_entry import jit_when_concrete
from .attitude import BankLimits, bank_after_rad, roll_acceleration_rad_s2
from .lateral import bearing_rad
from .law import AbstractGuidanceLaw, GuidanceState, SensedAcceleration
from .predictor import AbstractBankControls

__all__ = ["GuidanceHistory", "GuidedFlight", "GuidedSimulation", "miss_components_m", "simulate_guided"]


class _RollingBank(AbstractBankControls):
    """Controls within one step: the schedule's angle of attack and the bank of a
    constant roll acceleration from ``(sigma, rate)`` at ``t0``."""

    alpha: Schedule
    sigma_rad: Array
    rate_rad_s: Array
    acceleration_rad_s2: Array
    t0_s: Array

    def bank_rad(self, t_s, state, planet):
        return bank_after_rad(self.sigma_rad, self.rate_rad_s, self.acceleration_rad_s2, t_s - self.t0_s)[0]


class GuidanceHistory(eqx.Module):
    """Per guidance cycle (C cycles; NaN after the flight ended).

    Attributes:
        t_s: time of the cycle, s. command_rad: the bank command, rad. bank_rad: the
        flown bank at the cycle, rad. altitude_m, speed_mps: the true altitude and speed.
        latitude_rad, longitude_rad, heading_rad, flight_path_rad: the true position,
        heading and flight-path angle. mass_kg, heat_load_J_m2: the true mass and heat load.
        density_ratio, lift_drag_ratio: the law's estimates.
    """

    t_s: Array
    command_rad: Array
    bank_rad: Array
    altitude_m: Array
    speed_mps: Array
    latitude_rad: Array
    longitude_rad: Array
    heading_rad: Array
    flight_path_rad: Array
    mass_kg: Array
    heat_load_J_m2: Array
    density_ratio: Array
    lift_drag_ratio: Array


class GuidedFlight(FlightOutcome):
    """The end of a guided flight: the fields of :class:`edla_jax.simulation.FlightOutcome`
    (final state, peaks, heat load, status, steps, envelope altitudes) and

    Attributes:
        miss_m: great-circle distance from the end point to the law's target, m.
        miss_downrange_m, miss_crossrange_m: the end point relative to the target along
            the final heading (positive: beyond the target) and across it (positive:
            right of the track), m.
        reversals: bank reversals flown.
        mean_abs_bank_rad, max_abs_bank_rad: time mean and maximum of |bank|, rad.
        final_command_rad: the last bank command, rad.
        density_ratio, lift_drag_ratio: the law's final estimates.
        history: the per-cycle :class:`GuidanceHistory`, or None.
    """

    miss_m: Array
    miss_downrange_m: Array
    miss_crossrange_m: Array
    reversals: Array
    mean_abs_bank_rad: Array
    max_abs_bank_rad: Array
    final_command_rad: Array
    density_ratio: Array
    lift_drag_ratio: Array
    history: GuidanceHistory | None = None


def miss_components_m(final_state: Array, target_lat_rad, target_lon_rad, radius_m) -> tuple[Array, Array, Array]:
    """(miss, downrange, crossrange) of an end point from a target, m (see :class:`GuidedFlight`)."""
    lat, lon, psi = final_state[LAT], final_state[LON], final_state[PSI]
    miss = radius_m * great_circle_angle_rad(lat, lon, target_lat_rad, target_lon_rad)
    relative = bearing_rad(lat, lon, target_lat_rad, target_lon_rad) - psi
    return miss, -miss * jnp.cos(relative), -miss * jnp.sin(relative)


def _events(y: Array, problem: EntryProblem) -> Array:
    term = problem.termination
    return jnp.stack([y[H] - term.altitude_m, y[V] - term.speed_mps, term.skip_altitude_m - y[H]])


_EVENT_CODES = (TrajectoryStatus.altitude_reached, TrajectoryStatus.speed_reached, TrajectoryStatus.skip_out)


def simulate_guided(
    problem: EntryProblem,
    law: AbstractGuidanceLaw,
    *,
    period_s: float = 2.0,
    dt_s: float = 1.0,
    limits: BankLimits = BankLimits(),
    navigation_error: Array | None = None,
    envelope_speeds_mps: Array | None = None,
    history: bool = False,
) -> GuidedFlight:
    """Fly ``problem`` with ``law`` closing the loop (see the module docstring).

    Args:
        problem: the true trajectory: its initial state, environment, vehicle, angle of
            attack schedule and events (its bank schedule gives the initial bank only).
        law: the guidance law.
        period_s: guidance period, s (static; rounded to a whole number of steps).
        dt_s: integration step, s (static; at most the period).
        limits: the roll rate and acceleration limits.
        navigation_error: (7,) constant error added to the true state to give the
            navigated one (default none).
        envelope_speeds_mps: (L,) speed levels for ``envelope_altitude_m``, m/s.
        history: keep the per-cycle history (static).
    """
    check_initial_state(problem.initial_state, "simulate_guided: problem.initial_state")
    require_simple_environment(problem, "simulate_guided")
    return _simulate_guided(problem, law, period_s, dt_s, limits, navigation_error, envelope_speeds_mps, history)


# Compiled once per problem structure when called on concrete values: the loop's functions
# are made afresh on each call, so an uncompiled call would trace and compile the loop
# again every time.
@jit_when_concrete
def _simulate_guided(problem: EntryProblem, law: AbstractGuidanceLaw, period_s: float, dt_s: float,
                     limits: BankLimits, navigation_error: Array | None, envelope_speeds_mps: Array | None,
                     history: bool) -> GuidedFlight:
    steps_per_cycle = max(1, round(period_s / dt_s))
    dt = period_s / steps_per_cycle
    max_time = problem.termination.max_time_s
    n_cycles = max(1, math.ceil(max_time / period_s - 1e-9))
    field = DYNAMICS_MODELS[problem.settings.dynamics]
    alpha = problem.controls.alpha
    nav_error = jnp.zeros(STATE_SIZE) if navigation_error is None else jnp.asarray(navigation_error, dtype=float)
    levels = jnp.zeros((0,)) if envelope_speeds_mps is None else jnp.asarray(envelope_speeds_mps, dtype=float)

    def condition(t, y, controls):
        return flight_condition(t, y[:STATE_SIZE], problem.vehicle, controls, problem.atmosphere, problem.planet)

    def rhs(controls):
        def f(t, y):
            force, c = condition(t, y, controls)
            return jnp.concatenate([field(y[:STATE_SIZE], force, problem.planet), c.heat_rate_W_m2[None]])
        return f

    def loads(t, y, sigma):
        c = condition(t, y, _RollingBank(alpha, sigma, 0.0, 0.0, t))[1]
        return jnp.stack([c.heat_rate_W_m2, c.load_factor_g, c.dynamic_pressure_Pa]), c

    t0 = jnp.asarray(0.0)
    y0 = jnp.concatenate([problem.initial_state, jnp.zeros(1)])
    sigma0 = problem.controls.bank(problem.controls.bank.independent_value(t0, problem.initial_state, problem.planet))
    loads0, _ = loads(t0, y0, sigma0)
    g0 = law.initial_state(t0, problem.initial_state + nav_error, sigma0)
    nan_c = jnp.full((n_cycles if history else 0,), jnp.nan)
    hist0 = GuidanceHistory(*([nan_c] * len(GuidanceHistory.__dataclass_fields__)))

    def step(_, s):
        t, y, sigma, rate, code, (cmd_before, cmd, t_switch), peak, t_peak, bank_int, bank_max, k, env = s
        # A command that changes within the step (a reversal flown from its switch time)
        # blends the two commands' roll accelerations by the time flown under each, so
        # that the bank, and the flight, move continuously with the switch time.
        after = jnp.clip((t + dt - t_switch) / dt, 0.0, 1.0)
        a = ((1.0 - after) * roll_acceleration_rad_s2(sigma, rate, cmd_before, limits, dt)
             + after * roll_acceleration_rad_s2(sigma, rate, cmd, limits, dt))
        y_new = rk4_step(rhs(_RollingBank(alpha, sigma, rate, a, t)), t, y, dt)
        sigma_new, rate_new = bank_after_rad(sigma, rate, a, dt)
        g_old, g_new = _events(y, problem), _events(y_new, problem)
        crossed = (g_new <= 0.0) & (g_old > 0.0)
        frac = jnp.where(crossed, g_old / jnp.where(crossed, g_old - g_new, 1.0), jnp.inf)
        first = jnp.argmin(frac)
        finite = jnp.all(jnp.isfinite(y_new))
        new_code = jnp.where(~finite, TrajectoryStatus.non_finite,
                             jnp.where(jnp.any(crossed), jnp.asarray(_EVENT_CODES, dtype=jnp.int32)[first], -1))
        s_end = jnp.where(jnp.any(crossed) & finite, jnp.clip(frac[first], 0.0, 1.0), 1.0)
        y_end = jnp.where(finite, y + s_end * (y_new - y), y_new)
        t_end = t + s_end * dt
        sigma_end, rate_end = bank_after_rad(sigma, rate, a, s_end * dt)
        sigma_end = jnp.where(s_end < 1.0, sigma_end, sigma_new)
        rate_end = jnp.where(s_end < 1.0, rate_end, rate_new)
        value, _ = loads(t_end, y_end, sigma_end)
        flying = code < 0
        better = flying & (value > peak)
        down = flying & (y[V] > levels) & (y_end[V] <= levels) & jnp.isnan(env)
        dv = y[V] - y_end[V]
        env = jnp.where(down, y[H] + (y[V] - levels) / jnp.where(dv != 0.0, dv, 1.0) * (y_end[H] - y[H]), env)
        out = (
            jnp.where(flying, t_end, t),
            jnp.where(flying, y_end, y),
            jnp.where(flying, sigma_end, sigma),
            jnp.where(flying, rate_end, rate),
            jnp.where(flying, new_code, code).astype(jnp.int32),
            (cmd_before, cmd, t_switch),
            jnp.where(better, value, peak),
            jnp.where(better, t_end, t_peak),
            bank_int + jnp.where(flying, 0.5 * (jnp.abs(sigma) + jnp.abs(sigma_end)) * (t_end - t), 0.0),
            jnp.where(flying, jnp.maximum(bank_max, jnp.abs(sigma_end)), bank_max),
            k + flying.astype(k.dtype),
            env,
        )
        return out

    def cycle(carry):
        c, t, y, sigma, rate, code, guidance, peak, t_peak, bank_int, bank_max, k, env, hist = carry
        _, sensed_c = loads(t, y, sigma)
        m = y[6]
        sensed = SensedAcceleration(lift_mps2=sensed_c.lift_N / m, drag_mps2=sensed_c.drag_N / m)
        cmd, guidance = law(t, y[:STATE_SIZE] + nav_error, sensed, guidance)
        if history:
            row = (t, cmd, sigma, y[H], y[V], y[LAT], y[LON], y[PSI], y[GAMMA], y[MASS], y[STATE_SIZE], guidance.density_ratio, guidance.lift_drag_ratio)
            hist = GuidanceHistory(*(getattr(hist, name).at[c].set(value)
                                     for name, value in zip(GuidanceHistory.__dataclass_fields__, row)))
        command = (guidance.command_before_rad, cmd, t + guidance.switch_fraction * period_s)
        s = jax.lax.fori_loop(0, steps_per_cycle, step,
                              (t, y, sigma, rate, code, command, peak, t_peak, bank_int, bank_max, k, env))
        t, y, sigma, rate, code, _, peak, t_peak, bank_int, bank_max, k, env = s
        return c + 1, t, y, sigma, rate, code, guidance, peak, t_peak, bank_int, bank_max, k, env, hist

    def flying(carry):
        return (carry[5] < 0) & (carry[0] < n_cycles)

    init = (jnp.asarray(0), t0, y0, sigma0, jnp.asarray(0.0), jnp.asarray(-1, dtype=jnp.int32), g0, loads0,
            jnp.zeros(3), jnp.asarray(0.0), jnp.abs(sigma0), jnp.asarray(0), jnp.full(levels.shape, jnp.nan), hist0)
    _, t, y, _, _, code, guidance, peak, t_peak, bank_int, bank_max, k, env, hist = jax.lax.while_loop(flying, cycle, init)
    status = TrajectoryStatus.at_end(code, y)
    target = law.target
    miss, down, cross = miss_components_m(y, target.latitude_rad, target.longitude_rad, problem.planet.radius_m)
    return GuidedFlight(
        t_final_s=t,
        final_state=y,
        status=status,
        num_steps=k,
        heat_load_J_m2=y[STATE_SIZE],
        **peak_fields(peak, jax.lax.stop_gradient(t_peak)),
        miss_m=miss,
        miss_downrange_m=down,
        miss_crossrange_m=cross,
        reversals=guidance.reversals,
        mean_abs_bank_rad=bank_int / jnp.where(t > 0, t, 1.0),
        max_abs_bank_rad=bank_max,
        final_command_rad=guidance.command_rad,
        density_ratio=guidance.density_ratio,
        lift_drag_ratio=guidance.lift_drag_ratio,
        envelope_altitude_m=env,
        history=hist if history else None,
    )


class GuidedSimulation(eqx.Module):
    """A guidance law with its loop settings: what a guided dispersion flies per sample.

    Attributes:
        law: the guidance law.
        limits: the roll rate and acceleration limits.
        navigation_sigma: (7,) standard deviation of each sample's constant navigation
            error on ``[h_m, lon_rad, lat_rad, v_mps, gamma_rad, psi_rad, m_kg]``
            (zeros: perfect navigation).
        period_s: guidance period, s (static). dt_s: integration step, s (static).
    """

    law: AbstractGuidanceLaw
    limits: BankLimits = BankLimits()
    navigation_sigma: Array = eqx.field(converter=lambda x: jnp.broadcast_to(jnp.asarray(x, dtype=float), (STATE_SIZE,)),
                                        default=0.0)
    period_s: float = eqx.field(static=True, default=2.0)
    dt_s: float = eqx.field(static=True, default=1.0)

    def __check_init__(self):
        if not (self.dt_s > 0 and self.period_s >= self.dt_s):
            raise ValueError(f"dt_s must be > 0 and period_s >= dt_s, got dt_s={self.dt_s}, period_s={self.period_s}")

    def __call__(self, problem: EntryProblem, navigation_error: Array | None = None,
                 envelope_speeds_mps: Array | None = None, history: bool = False) -> GuidedFlight:
        """:func:`simulate_guided` with these settings."""
        return simulate_guided(problem, self.law, period_s=self.period_s, dt_s=self.dt_s, limits=self.limits,
                               navigation_error=navigation_error, envelope_speeds_mps=envelope_speeds_mps, history=history)
