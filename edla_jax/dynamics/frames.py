"""Conversions between the inertial and the planet-relative velocity (§1.2, §1.3.2).

The inertial velocity is ``w + omega x r``: in LVLH axes (up, east, north) the transport
velocity ``omega x r`` is ``(0, omega r cos(phi), 0)``. Published entry states are often
inertial (Apollo, MSL); the equations of motion use the relative ones.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike


def lvlh_components(speed, gamma, psi):
    """(up, east, north) components of a velocity of magnitude ``speed`` (m/s) with
    flight-path angle ``gamma`` and heading ``psi`` (rad) in local vertical axes."""
    return (
        speed * jnp.sin(gamma),
        speed * jnp.cos(gamma) * jnp.sin(psi),
        speed * jnp.cos(gamma) * jnp.cos(psi),
    )


def _angles(up, east, north):
    speed = jnp.sqrt(up**2 + east**2 + north**2)
    return speed, jnp.arcsin(up / speed), jnp.arctan2(east, north)


def inertial_to_relative(
    speed_mps: ArrayLike,
    flight_path_rad: ArrayLike,
    heading_rad: ArrayLike,
    radius_m: ArrayLike,
    lat_rad: ArrayLike,
    omega_rad_s: ArrayLike,
) -> tuple[Array, Array, Array]:
    """Inertial speed, flight-path angle and heading -> relative to the rotating planet.

    Args:
        speed_mps, flight_path_rad, heading_rad: inertial velocity (m/s, rad, rad; heading
            from North, positive East).
        radius_m: distance from the planet's centre, m. lat_rad: latitude, rad.
        omega_rad_s: planet rotation rate, rad/s.

    Returns:
        (speed_mps, flight_path_rad, heading_rad) relative to the planet.
    """
    up, east, north = lvlh_components(speed_mps, flight_path_rad, heading_rad)
    return _angles(up, east - omega_rad_s * radius_m * jnp.cos(lat_rad), north)


def relative_to_inertial(
    speed_mps: ArrayLike,
    flight_path_rad: ArrayLike,
    heading_rad: ArrayLike,
    radius_m: ArrayLike,
    lat_rad: ArrayLike,
    omega_rad_s: ArrayLike,
) -> tuple[Array, Array, Array]:
    """Inverse of :func:`inertial_to_relative` (same arguments, relative velocity in)."""
    up, east, north = lvlh_components(speed_mps, flight_path_rad, heading_rad)
    return _angles(up, east + omega_rad_s * radius_m * jnp.cos(lat_rad), north)
