"""A reference ellipsoid: geodetic latitude and height from geocentric position, and back.

An oblate planet's surface is modelled as an ellipsoid of revolution of equatorial radius
``a`` and flattening ``f`` (WGS 84 for Earth; the IAU ellipsoid for Mars). A point at
distance ``r`` from the centre and geocentric latitude ``phi_c`` (the angle of its
position vector above the equator, what the state carries) has a geodetic latitude
``phi`` (the angle of the ellipsoid's normal through it) and a height ``h`` along that
normal. The forward conversion is exact::

    N(phi) = a / sqrt(1 - e^2 sin^2 phi),   e^2 = f (2 - f)
    p = (N + h) cos phi,   z = (N (1 - e^2) + h) sin phi

and the inverse is Bowring's (1976) method iterated a fixed number of times (static
shape, differentiable), which converges to 1e-15 rad within three iterations for any
point above a few kilometres below the surface.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

__all__ = ["geocentric_from_geodetic", "geodetic_from_geocentric"]

_ITERATIONS = 4


def geocentric_from_geodetic(lat_rad: ArrayLike, height_m: ArrayLike, a_m: ArrayLike,
                             flattening: ArrayLike) -> tuple[Array, Array]:
    """(distance from the centre r (m), geocentric latitude (rad)) of a point at geodetic
    latitude ``lat_rad`` and height ``height_m`` above an ellipsoid ``(a_m, flattening)``."""
    lat = jnp.asarray(lat_rad, dtype=float)
    h = jnp.asarray(height_m, dtype=float)
    e2 = flattening * (2.0 - flattening)
    s, c = jnp.sin(lat), jnp.cos(lat)
    n = a_m / jnp.sqrt(1.0 - e2 * s * s)
    p, z = (n + h) * c, (n * (1.0 - e2) + h) * s
    return jnp.hypot(p, z), jnp.arctan2(z, p)


def geodetic_from_geocentric(radius_m: ArrayLike, lat_c_rad: ArrayLike, a_m: ArrayLike,
                             flattening: ArrayLike) -> tuple[Array, Array]:
    """(geodetic latitude (rad), height above the ellipsoid (m)) of a point at distance
    ``radius_m`` from the centre and geocentric latitude ``lat_c_rad``."""
    r = jnp.asarray(radius_m, dtype=float)
    lat_c = jnp.asarray(lat_c_rad, dtype=float)
    e2 = flattening * (2.0 - flattening)
    b = a_m * (1.0 - flattening)
    ep2 = e2 / (1.0 - e2)
    p, z = r * jnp.cos(lat_c), r * jnp.sin(lat_c)

    # Bowring: the parametric latitude beta from the current geodetic latitude, then
    # tan(phi) = (z + e'^2 b sin^3 beta) / (p - e^2 a cos^3 beta).
    def step(_, lat):
        beta = jnp.arctan2((1.0 - flattening) * jnp.sin(lat), jnp.cos(lat))
        return jnp.arctan2(z + ep2 * b * jnp.sin(beta) ** 3, p - e2 * a_m * jnp.cos(beta) ** 3)

    lat = jax.lax.fori_loop(0, _ITERATIONS, step, jnp.arctan2(z, p * (1.0 - e2)))
    s, c = jnp.sin(lat), jnp.cos(lat)
    n = a_m / jnp.sqrt(1.0 - e2 * s * s)
    # The height along the normal, in the form that is well conditioned at every latitude.
    height = p * c + z * s - a_m * a_m / n
    return lat, height
