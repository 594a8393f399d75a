"""Numerical predictor-corrector entry guidance in the manner of FNPEG.

Lu, "Entry Guidance: A Unified Method", JGCD 37(3), 2014 (FNPEG), and the NPCG toolbox
(Iowa State): the bank magnitude is a profile linear in the specific energy
``e = v^2/2 - mu/r`` from its value ``sigma_0`` now (energy ``e_0``) to ``sigma_f`` at the
terminal energy ``e_f`` of the target (altitude and speed)::

    |sigma|(e) = sigma_0 + (sigma_f - sigma_0) (e_0 - e) / (e_0 - e_f)

Every guidance cycle the *predictor* (:func:`edla_jax.guidance.predict_final_state`)
flies that profile from the navigated state to the terminal altitude, and the
*corrector* drives the range error ``z(sigma_0)`` (predicted distance flown minus the
distance to the target, :func:`edla_jax.guidance.range_error_m`) to zero by Newton's
method. The derivative ``dz/dsigma_0`` is exact (a forward-mode JVP through the
predictor) or, as an option, a secant over a second prediction; every Newton step is
bounded and the iteration count fixed, so the program has static shape; the iteration
is warm-started from the previous cycle's ``sigma_0``.

The solve is wrapped in :func:`jax.lax.custom_root`, so derivatives of anything
downstream with respect to the guidance parameters, the target or the vehicle are those
of the *solution* by the implicit function theorem,
``d sigma_0*/d theta = -(dz/d theta) / (dz/d sigma_0)``, not of the unrolled iteration.

The bank sign comes from the lateral corridor (:class:`edla_jax.guidance.CrossrangeCorridor`
by default, or :class:`edla_jax.guidance.HeadingCorridor`), or from the predictive lateral
logic (:class:`edla_jax.guidance.PredictedCrossrangeCorridor`: two more predictions per
cycle, the profile flown with either sign, compare the lateral misses they end with). Path constraints (load factor,
heat rate) are enforced as FNPEG does, by limiting the bank magnitude so that the flight
stays above the constraint boundary ``h_b(v)`` of the h-v plane. At fixed speed a load
``n ~ rho`` and a heat rate ``q ~ sqrt(rho)`` fall exponentially with altitude, so the
altitude above the boundary where the load reaches ``margin * limit`` is read from the
sensed value itself, ``dh = k H ln(margin * limit / value)`` (``k = 1`` for the load
factor, 2 for the heat rate; ``H`` the density scale height), and the boundary descends
at ``dh_b/dt = c H (dv/dt) / v`` (``c = 2``: ``rho v^2`` constant, ``c = 6``:
``sqrt(rho) v^3`` constant, the exponents of a Sutton-Graves heat rate). The magnitude is
kept below the one whose vertical lift gives the gap at least the critically damped
approach ``dh'' + 2 w dh' + w^2 dh >= 0`` (``w = 1 / constraint_time_constant_s``): it
anticipates a fast dive towards the boundary from its rate, not only from the load
reached, which is what a capsule's first pull-out needs. Below ``hold_speed_mps`` the magnitude is held
(the prediction loses its authority over the last kilometres and Newton's derivative
vanishes).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from ..names import CORRECTOR_DERIVATIVES  # the configs check it without JAX
from ..dynamics import GAMMA, LAT, LON, H, V
from ..models import load_factor_g, real_field, scale_height_m
from ..simulation import Schedule, specific_energy_J_kg
from .lateral import (AbstractCorridor, CrossrangeCorridor, PredictedCrossrangeCorridor, PredictedLateralMiss, bearing_rad,
                      crossrange_m)
from .law import (AbstractGuidanceLaw, GuidanceState, SensedAcceleration, estimate_ratios, held_on_entry,
                  signed_command)
from .predictor import AbstractBankControls, OnboardModel, Target, predict_final_state, range_error_m

__all__ = ["CORRECTOR_DERIVATIVES", "EnergyBankProfile", "PredictorCorrector"]


# Arguments of arccos are kept this far inside [-1, 1] (its slope is infinite at the ends).
_COS_EDGE = 1.0 - 1e-12


class EnergyBankProfile(AbstractBankControls):
    """The predictor's controls: the angle-of-attack schedule and a bank magnitude linear
    in energy from ``sigma_0`` at ``energy_0`` to ``sigma_f`` at ``energy_f`` (held
    beyond), with the sign ``sign``."""

    alpha: Schedule
    sigma_0_rad: Array
    sigma_f_rad: Array
    energy_0_J_kg: Array
    energy_f_J_kg: Array
    sign: Array

    def bank_rad(self, t_s, state, planet):
        span = self.energy_0_J_kg - self.energy_f_J_kg
        fraction = jnp.clip((self.energy_0_J_kg - specific_energy_J_kg(state, planet)) / jnp.where(span > 0, span, 1.0), 0.0, 1.0)
        return self.sign * jnp.clip(self.sigma_0_rad + (self.sigma_f_rad - self.sigma_0_rad) * fraction, 0.0, jnp.pi)


class PredictorCorrector(AbstractGuidanceLaw):
    """FNPEG-style numerical predictor-corrector bank guidance (see the module docstring).

    Attributes:
        model: the onboard model (:func:`edla_jax.guidance.onboard_model` of the nominal).
        target: the target point and terminal condition.
        corridor: the lateral corridor of the bank reversals.
        final_bank_rad: ``sigma_f``, the bank magnitude at the terminal energy, rad.
        initial_guess_rad: ``sigma_0`` of the first cycle's iteration, rad.
        min_bank_rad, max_bank_rad: bounds of the commanded magnitude, rad.
        max_newton_step_rad: bound of one Newton step, rad.
        filter_gain: fading-memory gain of the density and L/D estimates per cycle, in
            [0, 1] (0: no estimation).
        sensing_threshold_mps2: sensed drag above which the estimates update, m/s^2.
        hold_speed_mps: below this speed the magnitude is held, m/s.
        max_load_factor_g, max_heat_rate_W_m2: path limits (``inf``: not enforced).
        constraint_margin: the limiter's boundary is at this fraction of a limit (room for
            the roll's lag and the sampled commands).
        constraint_time_constant_s: time constant ``1 / w`` of the limiter's critically
            damped approach to the boundary, s.
        predictor_dt_s: predictor step, s (static).
        max_predictor_steps: predictor step budget (static).
        newton_iterations: corrector iterations per cycle (static).
        derivative: ``"exact"`` (JVP) or ``"secant"`` (static).
        secant_step_rad: the secant's increment of ``sigma_0``, rad.
    """

    model: OnboardModel
    target: Target
    corridor: AbstractCorridor = CrossrangeCorridor()
    final_bank_rad: Array = real_field(math.radians(50.0))
    initial_guess_rad: Array = real_field(math.radians(50.0))
    min_bank_rad: Array = real_field(0.0)
    max_bank_rad: Array = real_field(math.pi)
    max_newton_step_rad: Array = real_field(math.radians(30.0))
    filter_gain: Array = real_field(0.1)
    sensing_threshold_mps2: Array = real_field(0.05 * 9.80665)
    hold_speed_mps: Array = real_field(300.0)
    max_load_factor_g: Array = real_field(math.inf)
    max_heat_rate_W_m2: Array = real_field(math.inf)
    constraint_margin: Array = real_field(0.95)
    constraint_time_constant_s: Array = real_field(7.0)
    predictor_dt_s: float = eqx.field(static=True, default=4.0)
    max_predictor_steps: int = eqx.field(static=True, default=1000)
    newton_iterations: int = eqx.field(static=True, default=1)
    derivative: str = eqx.field(static=True, default="exact")
    secant_step_rad: Array = real_field(math.radians(1.0))

    def __check_init__(self):
        if self.derivative not in CORRECTOR_DERIVATIVES:
            raise ValueError(f"derivative: expected one of {CORRECTOR_DERIVATIVES}, got {self.derivative!r}")
        if not (self.predictor_dt_s > 0 and self.max_predictor_steps >= 1 and self.newton_iterations >= 1):
            raise ValueError("predictor_dt_s must be > 0, max_predictor_steps and newton_iterations >= 1")

    def initial_state(self, t_s, state, bank_rad) -> GuidanceState:
        sign = jnp.where(jnp.asarray(bank_rad) < 0, -1.0, 1.0)
        return GuidanceState(parameter=self.initial_guess_rad, sign=sign, command_rad=bank_rad)

    def predicted_final_state(self, sigma_0_rad: Array, t_s: Array, state: Array, carry: GuidanceState,
                              sign: Array) -> Array:
        """The end of the flight predicted from ``state`` with the profile starting at
        ``sigma_0_rad`` and the bank sign ``sign``, on the onboard model rescaled by the
        carried estimates (7-state)."""
        model = self.model.rescaled(carry.density_ratio, carry.lift_drag_ratio)
        profile = EnergyBankProfile(model.alpha, sigma_0_rad, self.final_bank_rad,
                                    specific_energy_J_kg(state, model.planet), self.target.energy_J_kg(model.planet),
                                    sign)
        final, _ = predict_final_state(model, t_s, state, profile, self.target, self.predictor_dt_s,
                                       self.max_predictor_steps)
        return final

    def range_error(self, sigma_0_rad: Array, t_s: Array, state: Array, carry: GuidanceState) -> Array:
        """The predicted range error (m) of the profile starting at ``sigma_0_rad``."""
        final = self.predicted_final_state(sigma_0_rad, t_s, state, carry, carry.sign)
        return range_error_m(state, final, self.target, self.model.planet)

    def predicted_lateral_miss(self, sigma_0_rad: Array, t_s: Array, state: Array,
                               carry: GuidanceState) -> PredictedLateralMiss:
        """The target's cross-track distance from the predicted end, flying the profile
        from ``sigma_0_rad`` with either bank sign from now on, m (the lateral error of
        :class:`edla_jax.guidance.PredictedCrossrangeCorridor`)."""
        planet, target = self.model.planet, self.target
        to_target = bearing_rad(state[LAT], state[LON], target.latitude_rad, target.longitude_rad)

        def miss(sign):
            # The end's distance from the great circle through the vehicle and the
            # target, with the sign of the target's side (positive: the end is left of
            # that circle, the target right of the end). Measured from the vehicle, not
            # along the end's heading: a predicted flight that turns far would otherwise
            # put a target abeam behind the end's heading.
            end = self.predicted_final_state(sigma_0_rad, t_s, state, carry, sign)
            return -crossrange_m(state[LAT], state[LON], to_target, end[LAT], end[LON], planet.radius_m)

        return PredictedLateralMiss(miss(jnp.asarray(1.0)), miss(jnp.asarray(-1.0)))

    def solve(self, t_s: Array, state: Array, carry: GuidanceState) -> Array:
        """``sigma_0`` with zero predicted range error (bounded Newton, warm-started),
        differentiable by the implicit function theorem."""
        lo, hi, max_step = self.min_bank_rad, self.max_bank_rad, self.max_newton_step_rad

        def z(s):
            return self.range_error(s, t_s, state, carry)

        def newton(f, s0):
            def step(_, s):
                if self.derivative == "exact":
                    value, slope = jax.jvp(f, (s,), (jnp.ones_like(s),))
                else:
                    value = f(s)
                    slope = (f(s + self.secant_step_rad) - value) / self.secant_step_rad
                # More bank, less range: the slope is negative. Where it is not (a flat
                # or folded prediction), step by the bound towards a smaller error.
                usable = slope < -1e-9
                delta = jnp.where(usable, -value / jnp.where(usable, slope, -1.0), jnp.sign(value) * max_step)
                return jnp.clip(s + jnp.clip(delta, -max_step, max_step), lo, hi)

            return jax.lax.fori_loop(0, self.newton_iterations, step, jnp.clip(s0, lo, hi))

        def tangent_solve(g, y):
            slope = g(jnp.ones_like(y))
            return y / jnp.where(slope != 0.0, slope, 1.0)

        return jax.lax.custom_root(z, jax.lax.stop_gradient(carry.parameter), newton, tangent_solve)

    def magnitude_limit_rad(self, state: Array, sensed: SensedAcceleration, carry: GuidanceState) -> Array:
        """The largest bank magnitude the path limits allow now, rad (pi: no limit active).

        See the module docstring: the vertical lift ``L cos(sigma)`` must give the altitude
        acceleration ``h'' = v' sin(gamma) + cos(gamma) (L cos(sigma) - (g - v^2/r) cos(gamma))``
        with which the gap to the boundary approaches zero no faster than critically
        damped; the boundary's own curvature (the rate of change of ``dh_b/dt``) is
        neglected beside the gap's.
        """
        model = self.model
        h, v, gamma = state[H], state[V], state[GAMMA]
        r = model.planet.radius_m + h
        g = model.planet.gravity_mps2(r)
        drag, lift = sensed.drag_mps2, sensed.lift_mps2
        load = load_factor_g(lift, drag, 1.0)
        heat = model.vehicle.heating(model.atmosphere(h).density_kg_m3 * carry.density_ratio, v, model.alpha_rad(0.0, state),
                                     model.planet.circular_speed_mps(r))
        scale_h = scale_height_m(model.atmosphere, h)
        v_dot = -drag - g * jnp.sin(gamma)
        omega = 1.0 / self.constraint_time_constant_s
        cos_limit = jnp.asarray(-1.0)
        for value, limit, c, k in ((load, self.max_load_factor_g, 2.0, 1.0), (heat, self.max_heat_rate_W_m2, 6.0, 2.0)):
            usable = jnp.isfinite(limit) & (value > 0) & (lift > 0)
            safe_value = jnp.where(usable, value, 1.0)
            safe_limit = jnp.where(usable, limit, 1.0)
            gap = k * scale_h * jnp.log(self.constraint_margin * safe_limit / safe_value)
            gap_rate = v * jnp.sin(gamma) - c * scale_h * v_dot / v
            h_ddot = -2.0 * omega * gap_rate - omega**2 * gap
            needed = (h_ddot - v_dot * jnp.sin(gamma)) / jnp.cos(gamma) + (g - v**2 / r) * jnp.cos(gamma)
            cos_needed = needed / jnp.where(usable, lift, 1.0)
            cos_limit = jnp.where(usable, jnp.maximum(cos_limit, cos_needed), cos_limit)
        # arccos has an infinite slope at +-1: keep its argument inside, and take it only
        # where a limit binds, so that derivatives stay finite.
        binding = cos_limit > -_COS_EDGE
        return jnp.where(binding, jnp.arccos(jnp.clip(jnp.where(binding, cos_limit, 0.0), -_COS_EDGE, _COS_EDGE)), jnp.pi)

    def __call__(self, t_s, state, sensed, carry):
        density, ld = estimate_ratios(self.model, state, sensed, carry, self.filter_gain, self.sensing_threshold_mps2)
        carry = eqx.tree_at(lambda c: (c.density_ratio, c.lift_drag_ratio), carry, (density, ld))
        v = state[V]
        hold = v < self.hold_speed_mps
        solved = self.solve(t_s, state, carry)
        sigma_0 = jnp.where(hold, held_on_entry(carry.parameter, solved, carry.previous_speed_mps, v, self.hold_speed_mps),
                            solved)
        magnitude = jnp.minimum(sigma_0, self.magnitude_limit_rad(state, sensed, carry))
        if isinstance(self.corridor, PredictedCrossrangeCorridor):
            error = self.predicted_lateral_miss(sigma_0, t_s, state, carry)
        else:
            error = self.corridor.lateral_error(state, self.target.latitude_rad, self.target.longitude_rad,
                                                self.model.planet)
        return signed_command(self.corridor, error, v, hold, magnitude, sigma_0, density, ld, carry)
