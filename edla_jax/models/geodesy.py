"""Distances on the surface of a spherical planet (lecture notes §1.2: the planet is a sphere).

One great-circle function, latitude before longitude, used by every layer: the downrange
of a trajectory, the miss distance of a landing, a summary's range angle. It is the
haversine form, accurate for the metre-scale arcs of a landing error as well as for
ranges of thousands of kilometres (the arccos of a dot product loses half its digits
near zero separation).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

__all__ = ["great_circle_angle_rad", "haversine"]

# Below this the haversine term is treated as zero: sqrt has an infinite derivative at 0,
# so the angle's gradient there is set to zero (the direction of a null arc is undefined).
_TINY = 1e-30


def haversine(lat1_rad: ArrayLike, lon1_rad: ArrayLike, lat2_rad: ArrayLike, lon2_rad: ArrayLike) -> Array:
    """``hav(theta) = sin^2(dlat/2) + cos(lat1) cos(lat2) sin^2(dlon/2)``, in [0, 1]:
    the haversine of the central angle theta between two points (rad in), so that the
    chord between them is ``2 R sqrt(hav)`` and ``theta = 2 asin(sqrt(hav))``."""
    lat1, lon1 = jnp.asarray(lat1_rad, dtype=float), jnp.asarray(lon1_rad, dtype=float)
    lat2, lon2 = jnp.asarray(lat2_rad, dtype=float), jnp.asarray(lon2_rad, dtype=float)
    return jnp.sin(0.5 * (lat2 - lat1)) ** 2 + jnp.cos(lat1) * jnp.cos(lat2) * jnp.sin(0.5 * (lon2 - lon1)) ** 2


def great_circle_angle_rad(lat1_rad: ArrayLike, lon1_rad: ArrayLike, lat2_rad: ArrayLike, lon2_rad: ArrayLike) -> Array:
    """Central angle between two points of a sphere, rad (any broadcastable shapes).

    Multiply by the radius for the great-circle distance. Differentiable; at zero
    separation the value is 0 and the gradient 0 (not NaN).

    Args:
        lat1_rad, lon1_rad: the first point's latitude and longitude, rad.
        lat2_rad, lon2_rad: the second point's, rad.
    """
    a = haversine(lat1_rad, lon1_rad, lat2_rad, lon2_rad)
    apart = a > _TINY
    a_safe = jnp.where(apart, jnp.minimum(a, 1.0), 1.0)
    return jnp.where(apart, 2.0 * jnp.arcsin(jnp.sqrt(a_safe)), 0.0)
