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

import equinox as eqx
import jax.numpy as jnp
from jax import Array

from ..models import real_field
from .predictor import OnboardModel, Target

__all__ = ["AbstractGuidanceLaw", "GuidanceState", "SensedAcceleration", "estimate_ratios"]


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
        command_rad: the last bank command, rad.
    """

    parameter: Array = real_field()
    sign: Array = real_field()
    reversals: Array = real_field(0.0)
    density_ratio: Array = real_field(1.0)
    lift_drag_ratio: Array = real_field(1.0)
    command_rad: Array = real_field(0.0)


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
