"""Order of magnitude of the terms of the equations of motion against gravity (lecture notes
§1.4.3, Fig. 1.1).

For flight at speed v (relative to the planet) at altitude h over a planet rotating at
omega, the accelerations the simplified models drop or keep are

* transport (centripetal of the planet's rotation)  omega^2 r
* Coriolis, at its largest (v perpendicular to omega)  2 omega v
* centrifugal of the curved path over a spherical planet  v^2 / r
* the change of gravity with altitude  g0 - g(h)

each returned in m/s^2 and as a fraction of the local gravity g(h) = mu / r^2.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ...models import Planet


class AccelerationTerms(eqx.Module):
    """Accelerations of §1.4.3, m/s^2 (``*_mps2``), and as fractions of g (``*_over_g``)."""

    gravity_mps2: Array
    transport_mps2: Array
    coriolis_mps2: Array
    centrifugal_mps2: Array
    gravity_variation_mps2: Array

    @property
    def transport_over_g(self) -> Array:
        return self.transport_mps2 / self.gravity_mps2

    @property
    def coriolis_over_g(self) -> Array:
        return self.coriolis_mps2 / self.gravity_mps2

    @property
    def centrifugal_over_g(self) -> Array:
        return self.centrifugal_mps2 / self.gravity_mps2

    @property
    def gravity_variation_over_g(self) -> Array:
        return self.gravity_variation_mps2 / self.gravity_mps2


def acceleration_terms(speed_mps: ArrayLike, altitude_m: ArrayLike, planet: Planet) -> AccelerationTerms:
    """The §1.4.3 acceleration terms at speed ``speed_mps`` (m/s) and altitude ``altitude_m`` (m)."""
    v = jnp.asarray(speed_mps, dtype=float)
    r = planet.radius_m + jnp.asarray(altitude_m, dtype=float)
    g = planet.gravity_mps2(r)
    w = planet.omega_rad_s
    shape = jnp.broadcast_shapes(v.shape, r.shape)
    b = lambda x: jnp.broadcast_to(x, shape)
    return AccelerationTerms(
        gravity_mps2=b(g),
        transport_mps2=b(w**2 * r),
        coriolis_mps2=b(2.0 * w * jnp.abs(v)),
        centrifugal_mps2=b(v**2 / r),
        gravity_variation_mps2=b(planet.g0_mps2 - g),
    )


def orbital_speed_mps(altitude_m: ArrayLike, planet: Planet) -> Array:
    """Circular orbital speed at altitude ``altitude_m``, sqrt(mu/r), m/s (the v_orb of Fig. 1.1)."""
    return planet.circular_speed_mps(planet.radius_m + jnp.asarray(altitude_m, dtype=float))
