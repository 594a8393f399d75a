"""The vehicle's bank response to a command: rate- and acceleration-limited rolling.

A capsule or a winged vehicle does not bank instantly: its reaction-control system rolls
it at a bounded rate (Apollo: 20 deg/s) with a bounded angular acceleration (5 deg/s^2).
Between two integration steps the roll acceleration is held constant, so within a step
the bank angle is the exact quadratic ``sigma + omega tau + a tau^2 / 2`` and the
translational equations see a smooth control. The acceleration of each step is the
time-optimal (bang-bang) braking law of a double integrator, in discrete time: roll
towards the command no faster than the rate from which the roll can still be braked to
rest on the command (about ``sqrt(2 a_max |e|)``), nor than ``max_rate``; close to the
command, the two-step deadbeat law of the sampled double integrator.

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

    With ``e`` the error now (command minus bank) and ``w`` the roll rate, ``x = e - w dt/2``
    is the error left after the step at the mean rate. The rate wanted at the end of the
    step is ``sign(x) min(|x| / dt, b(|x|), max_rate)``, and the acceleration reaches it as
    far as ``max_acceleration`` allows:

    * far from the command, ``b`` is the largest end rate from which the roll can still
      be braked to rest on the command at ``a = max_acceleration``: ``w'`` solving
      ``w'^2 = 2 a (x - w' dt / 2)`` (the braking distance equals the error left), the
      time-optimal (bang-bang) roll in discrete time;
    * within ``a dt^2`` of it, ``|x| / dt`` is the deadbeat law of the sampled double
      integrator, ``a = e / dt^2 - 3 w / (2 dt)``, which lands on the command at rest in
      two steps: no chattering about the command.

    The wanted rate is a continuous (odd, piecewise smooth) function of ``(e, w)``, so the
    flight moves continuously with the commands: a law that switched on the sign of the
    error would make the settling of every roll, and so the landing, jump with the last
    bit of the command.
    """
    a_max, w_max = limits.max_acceleration_rad_s2, limits.max_rate_rad_s
    left = command_rad - sigma_rad - 0.5 * rate_rad_s * dt_s
    magnitude = jnp.abs(left)
    # The discriminant is positive (a, dt > 0): the square root is smooth.
    braking = 0.5 * (-a_max * dt_s + jnp.sqrt((a_max * dt_s) ** 2 + 8.0 * a_max * magnitude))
    wanted = jnp.sign(left) * jnp.minimum(jnp.minimum(magnitude / dt_s, braking), w_max)
    return jnp.clip((wanted - rate_rad_s) / dt_s, -a_max, a_max)


def bank_after_rad(sigma_rad: ArrayLike, rate_rad_s: ArrayLike, acceleration_rad_s2: ArrayLike,
                   tau_s: ArrayLike) -> tuple[Array, Array]:
    """(bank, roll rate) after ``tau_s`` seconds of constant roll acceleration."""
    return (sigma_rad + rate_rad_s * tau_s + 0.5 * acceleration_rad_s2 * tau_s * tau_s,
            rate_rad_s + acceleration_rad_s2 * tau_s)
