"""The vehicle's bank response to a command: rate- and acceleration-limited rolling.

A capsule or a winged vehicle does not bank instantly: its reaction-control system rolls
it at a bounded rate (Apollo: 20 deg/s) with a bounded angular acceleration (5 deg/s^2).
Between two integration steps the roll acceleration is held constant, so within a step
the bank angle is the exact quadratic ``sigma + omega tau + a tau^2 / 2`` and the
translational equations see a smooth control. The acceleration of each step is the
time-optimal (bang-bang) braking law of a double integrator: roll towards the command
no faster than the rate that can still be braked to rest at the command,
``sqrt(2 a_max |e|)``, nor than ``max_rate``, nor than covers the error in one step.

The bank is a signed angle in (-180, 180] deg: a reversal from +sigma to -sigma rolls
through wings level (lift up), as the Apollo and Shuttle entry programs do.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ..models import real_field

__all__ = ["BankLimits", "bank_after_rad", "roll_acceleration_rad_s2"]


class BankLimits(eqx.Module):
    """Roll limits of the attitude response.

    Attributes:
        max_rate_rad_s: largest roll rate, rad/s (default 20 deg/s).
        max_acceleration_rad_s2: largest roll acceleration, rad/s^2 (default 5 deg/s^2).
    """

    max_rate_rad_s: Array = real_field(math.radians(20.0))
    max_acceleration_rad_s2: Array = real_field(math.radians(5.0))


def roll_acceleration_rad_s2(sigma_rad: ArrayLike, rate_rad_s: ArrayLike, command_rad: ArrayLike,
                             limits: BankLimits, dt_s: float) -> Array:
    """The roll acceleration held over the next step of ``dt_s`` seconds, rad/s^2.

    The wanted rate at the end of the step is ``sign(e) min(max_rate, sqrt(2 a_max |e|),
    |e| / dt)`` with ``e`` the error left after coasting half the step; the acceleration
    reaches it as far as ``max_acceleration`` allows.
    """
    a_max, w_max = limits.max_acceleration_rad_s2, limits.max_rate_rad_s
    error = command_rad - (sigma_rad + 0.5 * rate_rad_s * dt_s)
    magnitude = jnp.abs(error)
    # sqrt has an infinite slope at zero: the braking rate is taken where the error is not
    # zero only, so that derivatives of the flight stay finite when the bank is on command.
    moving = magnitude > 0.0
    braking = jnp.where(moving, jnp.sqrt(2.0 * a_max * jnp.where(moving, magnitude, 1.0)), 0.0)
    wanted = jnp.sign(error) * jnp.minimum(jnp.minimum(w_max, braking), magnitude / dt_s)
    return jnp.clip((wanted - rate_rad_s) / dt_s, -a_max, a_max)


def bank_after_rad(sigma_rad: ArrayLike, rate_rad_s: ArrayLike, acceleration_rad_s2: ArrayLike,
                   tau_s: ArrayLike) -> tuple[Array, Array]:
    """(bank, roll rate) after ``tau_s`` seconds of constant roll acceleration."""
    return (sigma_rad + rate_rad_s * tau_s + 0.5 * acceleration_rad_s2 * tau_s * tau_s,
            rate_rad_s + acceleration_rad_s2 * tau_s)
