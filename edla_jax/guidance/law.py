"""What a guidance law is: a pure function of the navigated state and its own carried state.

The closed-loop integrator (:func:`edla_jax.guidance.simulate_guided`) calls a law once
per guidance period with the time, the navigated state and the aerodynamic
accelerations the accelerometers sense, and the law returns the commanded bank angle and
its next carried state. Every law carries the same :class:`GuidanceState` (the bank sign,
the reversal count, the in-flight estimates of the density and lift-to-drag ratios, the
law's solved parameter), so the integrator, the dispersion and the optimiser treat every
law alike.

The in-flight estimates are the fading-memory filters of FNPEG (Lu 2014, §IV.C): the ratio
of the sensed drag to the onboard model's drag at the navigated state estimates the
density ratio, the ratio of the sensed to the modelled lift-to-drag ratio the L/D ratio;
each is updated as ``r <- r + gain (measured - r)`` once the sensed drag exceeds a
threshold (0.05 g, the Apollo entry program's start of guidance), below which the
measurement is noise.
"""

from __future__ import annotations

import abc
import math

import equinox as eqx
import jax.numpy as jnp
from jax import Array

from ..models import real_field
from .lateral import AbstractCorridor
from .predictor import OnboardModel, Target

__all__ = ["AbstractGuidanceLaw", "GuidanceState", "SensedAcceleration", "estimate_ratios", "held_on_entry",
           "signed_command"]


class SensedAcceleration(eqx.Module):
    """The aerodynamic specific forces the accelerometers measure, m/s^2."""

    lift_mps2: Array = real_field()
    drag_mps2: Array = real_field()


class GuidanceState(eqx.Module):
    """The state a law carries from one guidance cycle to the next.

    Attributes:
        parameter: the law's solved parameter (the predictor-corrector's bank magnitude
            at the current energy, rad; unused by reference tracking).
        sign: the bank sign, +1 or -1.
        reversals: bank reversals flown so far (a float count, so that the state is one dtype).
        density_ratio, lift_drag_ratio: the in-flight estimates (1: the onboard model).
        command_rad: the last bank command, rad (flown from ``switch_fraction`` of the
            period on).
        command_before_rad: the command flown from the cycle's start until
            ``switch_fraction`` of the period has passed, rad (a bank reversal's old sign).
        switch_fraction: where in the period the command changes from
            ``command_before_rad`` to ``command_rad``, in [0, 1] (0: at the cycle).
        lateral_margin: the last cycle's lateral error beyond the corridor, signed so that
            a reversal is due when it is positive (see
            :meth:`edla_jax.guidance.AbstractCorridor.reversal`).
        previous_speed_mps: the last cycle's navigated speed, m/s (inf before the first).
    """

    parameter: Array = real_field()
    sign: Array = real_field()
    reversals: Array = real_field(0.0)
    density_ratio: Array = real_field(1.0)
    lift_drag_ratio: Array = real_field(1.0)
    command_rad: Array = real_field(0.0)
    command_before_rad: Array = real_field(0.0)
    switch_fraction: Array = real_field(0.0)
    lateral_margin: Array = real_field(0.0)
    previous_speed_mps: Array = real_field(math.inf)


def estimate_ratios(model: OnboardModel, state: Array, sensed: SensedAcceleration, carry: GuidanceState,
                    gain: Array, threshold_mps2: Array) -> tuple[Array, Array]:
    """The density and L/D ratio estimates after one measurement (fading memory)."""
    lift_model, drag_model = model.lift_drag_mps2(state)
    sensing = sensed.drag_mps2 > threshold_mps2
    measured_density = sensed.drag_mps2 / jnp.where(sensing, drag_model, 1.0)
    measured_ld = (sensed.lift_mps2 / jnp.where(sensing, sensed.drag_mps2, 1.0)) / jnp.where(
        sensing & (lift_model > 0), lift_model / drag_model, 1.0)
    density = jnp.where(sensing, carry.density_ratio + gain * (measured_density - carry.density_ratio), carry.density_ratio)
    ld = jnp.where(sensing & (lift_model > 0), carry.lift_drag_ratio + gain * (measured_ld - carry.lift_drag_ratio),
                   carry.lift_drag_ratio)
    return density, ld


def held_on_entry(held: Array, current: Array, previous_speed_mps: Array, speed_mps: Array,
                  hold_speed_mps: Array) -> Array:
    """The value a law holds below ``hold_speed_mps``: ``held`` (the value carried), except
    at the first cycle below it, where it is the value interpolated to the moment the
    speed crossed ``hold_speed_mps`` between the last cycle (``held``, at
    ``previous_speed_mps``) and this one (``current``, at ``speed_mps``).

    A hold that starts at the first cycle below a threshold makes the flight piecewise
    constant in the threshold (its derivative zero almost everywhere); held at the
    interpolated crossing, the value is continuous in ``hold_speed_mps`` and has its
    derivative.
    """
    entering = jnp.isfinite(previous_speed_mps) & (previous_speed_mps >= hold_speed_mps) & (previous_speed_mps > speed_mps)
    previous = jnp.where(entering, previous_speed_mps, 1.0)
    span = jnp.where(entering, previous_speed_mps - speed_mps, 1.0)
    fraction = jnp.clip((previous - hold_speed_mps) / span, 0.0, 1.0)
    return jnp.where(entering, held + fraction * (current - held), held)


def signed_command(corridor: AbstractCorridor, error: Array, speed_mps: Array, lateral_hold: Array, magnitude_rad: Array,
                   parameter: Array, density_ratio: Array, lift_drag_ratio: Array,
                   carry: GuidanceState) -> tuple[Array, GuidanceState]:
    """(bank command, next carried state) of a law that has chosen the bank magnitude
    ``magnitude_rad``: the sign from ``corridor``'s reversal check of the lateral error
    ``error`` (the sign is kept while ``lateral_hold``), a reversal flown from its switch
    fraction of the period on (:meth:`edla_jax.guidance.AbstractCorridor.reversal`)."""
    sign, fraction = corridor.reversal(error, speed_mps, carry.sign, carry.lateral_margin)
    sign = jnp.where(lateral_hold, carry.sign, sign)
    command = sign * magnitude_rad
    return command, GuidanceState(
        parameter=parameter, sign=sign, reversals=carry.reversals + (sign != carry.sign).astype(float),
        density_ratio=density_ratio, lift_drag_ratio=lift_drag_ratio, command_rad=command,
        command_before_rad=carry.sign * magnitude_rad, switch_fraction=jnp.where(lateral_hold, 0.0, fraction),
        lateral_margin=corridor.margin(error, speed_mps, sign), previous_speed_mps=speed_mps)


class AbstractGuidanceLaw(eqx.Module):
    """A closed-loop bank-angle guidance law (pure; written for one trajectory).

    Subclasses hold a ``target`` (the miss is measured from it) and implement
    :meth:`initial_state` and :meth:`__call__`.
    """

    target: eqx.AbstractVar[Target]

    @abc.abstractmethod
    def initial_state(self, t_s: Array, state: Array, bank_rad: Array) -> GuidanceState:
        """The carried state at the start of the flight (``bank_rad``: the initial bank)."""
        raise NotImplementedError

    @abc.abstractmethod
    def __call__(self, t_s: Array, state: Array, sensed: SensedAcceleration,
                 carry: GuidanceState) -> tuple[Array, GuidanceState]:
        """(bank command in rad, next carried state) at time ``t_s`` (s) and the navigated
        7-state ``state``."""
        raise NotImplementedError
