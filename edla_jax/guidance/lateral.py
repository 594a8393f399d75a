"""Lateral guidance: the sign of the bank, from a corridor of the lateral error (bank reversals).

A lifting entry steers its range with the bank *magnitude*; the bank *sign* turns the
heading, so the lateral error is kept small by reversing the sign whenever the error
leaves a corridor (the Apollo entry program's lateral logic; Lu, "Entry Guidance: A
Unified Method", JGCD 37(3), 2014, §IV; the NPCG toolbox). Two measures of the error:

* :class:`CrossrangeCorridor`: the target's cross-track distance from the great circle
  the vehicle is heading along, ``R asin(sin d sin(beta - psi))`` (``d`` the angle to the
  target, ``beta`` its bearing), m — Apollo's lateral range;
* :class:`HeadingCorridor`: the bearing of the target relative to the heading,
  ``beta - psi`` wrapped to [-pi, pi), rad — FNPEG's heading error;
* :class:`PredictedCrossrangeCorridor`: the *predicted* lateral miss, the end of the
  predicted flight's distance from the great circle through the vehicle and the target
  (positive: the target to the right of the end), flown with either bank sign
  from now on (the predictive lateral logic of Smith, "Predictive Lateral Logic for
  Numerical Entry Guidance Algorithms", AAS 16-216, 2016). Only a law with a predictor
  (:class:`edla_jax.guidance.PredictorCorrector`) can fly it.

Both are positive with the target to the right of the track. With this project's sign
convention (DESIGN.md: sigma > 0 turns the heading towards smaller psi, to the left) an
error beyond ``+width`` calls for sigma < 0 and one beyond ``-width`` for sigma > 0.
The corridor narrows as the vehicle slows, ``width(v) = width_at_zero + width_per_mps v
+ width_per_mps2 v^2`` (clipped to ``[min_width, max_width]``; Apollo's was quadratic in
the velocity, FNPEG's linear), so the error is nulled by the end while few reversals are
flown at high speed, where each costs range.
"""

from __future__ import annotations

import abc
import math

import equinox as eqx
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ..dynamics import LAT, LON, PSI
from ..models import Planet, great_circle_angle_rad, real_field

__all__ = ["AbstractCorridor", "CrossrangeCorridor", "HeadingCorridor", "PredictedCrossrangeCorridor",
           "PredictedLateralMiss", "bearing_rad", "crossrange_m", "heading_error_rad", "wrap_angle_rad"]


def wrap_angle_rad(angle_rad: ArrayLike) -> Array:
    """An angle wrapped to [-pi, pi), rad."""
    return jnp.mod(jnp.asarray(angle_rad, dtype=float) + jnp.pi, 2.0 * jnp.pi) - jnp.pi


def bearing_rad(lat_rad: ArrayLike, lon_rad: ArrayLike, target_lat_rad: ArrayLike, target_lon_rad: ArrayLike) -> Array:
    """Initial great-circle bearing from a point to the target, rad (0 = North, East positive)."""
    dlon = target_lon_rad - lon_rad
    y = jnp.sin(dlon) * jnp.cos(target_lat_rad)
    x = jnp.cos(lat_rad) * jnp.sin(target_lat_rad) - jnp.sin(lat_rad) * jnp.cos(target_lat_rad) * jnp.cos(dlon)
    return jnp.arctan2(y, x)


def heading_error_rad(lat_rad: ArrayLike, lon_rad: ArrayLike, psi_rad: ArrayLike,
                      target_lat_rad: ArrayLike, target_lon_rad: ArrayLike) -> Array:
    """Bearing of the target relative to the heading, ``beta - psi`` wrapped to [-pi, pi),
    rad (positive: the target is to the right)."""
    return wrap_angle_rad(bearing_rad(lat_rad, lon_rad, target_lat_rad, target_lon_rad) - psi_rad)


def crossrange_m(lat_rad: ArrayLike, lon_rad: ArrayLike, psi_rad: ArrayLike, target_lat_rad: ArrayLike,
                 target_lon_rad: ArrayLike, radius_m: ArrayLike) -> Array:
    """Cross-track distance of the target from the great circle along the heading, m
    (positive: the target is to the right)."""
    d = great_circle_angle_rad(lat_rad, lon_rad, target_lat_rad, target_lon_rad)
    relative = bearing_rad(lat_rad, lon_rad, target_lat_rad, target_lon_rad) - psi_rad
    return radius_m * jnp.arcsin(jnp.clip(jnp.sin(d) * jnp.sin(relative), -1.0, 1.0))


class AbstractCorridor(eqx.Module):
    """A lateral-error corridor linear in the relative speed (see the module docstring)."""

    width_at_zero: eqx.AbstractVar[Array]
    width_per_mps: eqx.AbstractVar[Array]
    width_per_mps2: eqx.AbstractVar[Array]
    min_width: eqx.AbstractVar[Array]
    max_width: eqx.AbstractVar[Array]
    delay_periods: eqx.AbstractVar[Array]

    @abc.abstractmethod
    def lateral_error(self, state: Array, target_lat_rad: Array, target_lon_rad: Array, planet: Planet) -> Array:
        """The lateral error of the 7-state ``state`` (positive: target to the right)."""
        raise NotImplementedError

    def width(self, speed_mps: ArrayLike) -> Array:
        """The corridor half-width at ``speed_mps`` (the error's unit)."""
        v = jnp.asarray(speed_mps, dtype=float)
        return jnp.clip(self.width_at_zero + (self.width_per_mps + self.width_per_mps2 * v) * v, self.min_width,
                        self.max_width)

    def margin(self, error, speed_mps: ArrayLike, sign: ArrayLike) -> Array:
        """``sign error - width``: positive once the error has left the corridor on the
        side that the bank sign ``sign`` turns away from (a reversal is due).

        ``error`` is what :meth:`lateral_error` returns (a subclass may measure it
        otherwise, and override this)."""
        return sign * jnp.asarray(error, dtype=float) - self.width(speed_mps)

    def reversal(self, error, speed_mps: ArrayLike, sign: ArrayLike,
                 previous_margin: ArrayLike) -> tuple[Array, Array]:
        """The check of one guidance cycle: (sign, switch fraction).

        The moment ``s_c`` (in periods from now) at which the :meth:`margin` crosses zero
        is estimated on the line through the last cycle's margin (``previous_margin``,
        taken with the current sign) and this one's; the reversal is flown
        ``delay_periods`` after it, at ``s = s_c + delay_periods``, if that falls within
        the coming period (``0 <= s < 1``), or at once if the margin is positive already
        and that moment has passed. The switch fraction is ``s`` (0 when no reversal).

        A reversal taken at the cycle that first sees the error outside would move by
        whole periods as a width or the flight changes, and the landing would be
        piecewise constant in the corridor; flown at the estimated crossing plus a fixed
        delay, it moves continuously, and the miss has derivatives with respect to the
        widths. A delay of half a period flies reversals, on average, when the
        first-outside rule does.
        """
        margin = self.margin(error, speed_mps, sign)
        slope = margin - previous_margin  # per period
        rising = slope > 0.0
        crossing = jnp.where(rising, -margin / jnp.where(rising, slope, 1.0), -jnp.inf)
        when = crossing + self.delay_periods
        reverse = (margin > 0.0) | (rising & (when < 1.0))
        fraction = jnp.where(reverse, jnp.clip(jnp.where(rising, when, 0.0), 0.0, 1.0), 0.0)
        return jnp.where(reverse, -sign, sign), fraction


class CrossrangeCorridor(AbstractCorridor):
    """Reversals on the target's cross-track distance (m; widths in m, m/(m/s), m/(m/s)^2)."""

    width_at_zero: Array = real_field(500.0)
    width_per_mps: Array = real_field(4.0)
    width_per_mps2: Array = real_field(0.0)
    min_width: Array = real_field(500.0)
    max_width: Array = real_field(60000.0)
    delay_periods: Array = real_field(0.5)

    def lateral_error(self, state, target_lat_rad, target_lon_rad, planet):
        return crossrange_m(state[LAT], state[LON], state[PSI], target_lat_rad, target_lon_rad, planet.radius_m)


class HeadingCorridor(AbstractCorridor):
    """Reversals on the heading error (rad; widths in rad, rad/(m/s), rad/(m/s)^2)."""

    width_at_zero: Array = real_field(math.radians(1.0))
    width_per_mps: Array = real_field(math.radians(9.0) / 11000.0)
    width_per_mps2: Array = real_field(0.0)
    min_width: Array = real_field(math.radians(1.0))
    max_width: Array = real_field(math.radians(20.0))
    delay_periods: Array = real_field(0.5)

    def lateral_error(self, state, target_lat_rad, target_lon_rad, planet):
        return heading_error_rad(state[LAT], state[LON], state[PSI], target_lat_rad, target_lon_rad)


class PredictedLateralMiss(eqx.Module):
    """The lateral error of the predictive logic: the end of the predicted flight's
    distance from the great circle through the vehicle and the target (m, positive: the
    end left of it, so the target to the right, as for :func:`crossrange_m`), flown from
    now on with the bank sign ``+1`` (``plus_m``) and ``-1`` (``minus_m``)."""

    plus_m: Array = real_field()
    minus_m: Array = real_field()

    def with_sign(self, sign: ArrayLike) -> tuple[Array, Array]:
        """(the miss flying ``sign``, the miss flying the other sign), m."""
        positive = jnp.asarray(sign) > 0
        return jnp.where(positive, self.plus_m, self.minus_m), jnp.where(positive, self.minus_m, self.plus_m)


class PredictedCrossrangeCorridor(AbstractCorridor):
    """Predictive lateral logic (Smith 2016): reversals on the predicted lateral miss,
    comparing the two bank signs (widths in m, m/(m/s), m/(m/s)^2).

    Every cycle the law predicts the rest of the flight twice, with its current bank
    magnitude profile and either sign (:class:`PredictedLateralMiss`). Flying the sign
    ``s`` the end drifts to the side ``s`` turns to: the target ends ``c_s`` to its right
    (``s c_s > 0``), and a reversal now would end with the target ``c_-s`` to the right
    (``s c_-s < 0`` while the other sign still overcorrects). As the sign is kept, the
    reversed prediction comes back towards the target; the reversal is flown when it
    lands within the corridor on the other side, provided that keeping the sign would
    miss beyond it::

        margin = min(s c_s - width(v), s c_-s + width(v))

    so each reversal leaves a predicted miss of at most ``width(v)``, and the width
    narrowing with speed brings the last one in. At a reversal the new sign's first term
    is minus the old second, so the logic never reverses straight back (hysteresis
    without a memory). Unlike the present cross-track error of :class:`CrossrangeCorridor`,
    the predicted miss holds what the rest of the flight will do to it (the heading's
    drift, the planet's rotation, the lateral authority left). The margin is continuous,
    and the reversal is flown at its interpolated crossing as for every corridor
    (:meth:`AbstractCorridor.reversal`).

    The default width is quadratic in the speed, ``800 m + 1e-3 v^2`` (50 km at 7 km/s,
    9.8 km at 3 km/s, 1.8 km at 1 km/s, 890 m at 300 m/s): wide while much lateral
    authority is left, so the first reversal waits until the reversed flight lands near
    the target, and narrow at the end.
    """

    width_at_zero: Array = real_field(800.0)
    width_per_mps: Array = real_field(0.0)
    width_per_mps2: Array = real_field(1e-3)
    min_width: Array = real_field(800.0)
    max_width: Array = real_field(100000.0)
    delay_periods: Array = real_field(0.5)

    def lateral_error(self, state, target_lat_rad, target_lon_rad, planet):
        raise TypeError("PredictedCrossrangeCorridor measures the predicted lateral miss: only a law with a "
                        "predictor (PredictorCorrector) can fly it")

    def margin(self, error: PredictedLateralMiss, speed_mps, sign):
        keep, other = error.with_sign(sign)
        sign = jnp.asarray(sign, dtype=float)
        width = self.width(speed_mps)
        return jnp.minimum(sign * keep - width, sign * other + width)
