"""Planets: radius, gravitational parameter, rotation rate (lecture notes §1.2, §1.3.3).

Gravity is the inverse-square field of a spherically symmetric planet,
``g = g0 (r0/r)^2 = mu / r^2`` (§1.3.3, "Gravity force"), so the surface gravity
``g0`` is derived from ``mu`` and the radius rather than stored separately.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._fields import real_field


class Planet(eqx.Module):
    """A spherical, uniformly rotating planet.

    Attributes:
        radius_m: reference (surface) radius r0, m.
        mu_m3_s2: gravitational parameter mu = G M, m^3/s^2.
        omega_rad_s: rotation rate about the polar axis, rad/s (positive eastward).
    """

    radius_m: Float[Array, ""] = real_field()
    mu_m3_s2: Float[Array, ""] = real_field()
    omega_rad_s: Float[Array, ""] = real_field(0.0)

    @property
    def g0_mps2(self) -> Float[Array, ""]:
        """Surface gravity g0 = mu / r0^2, m/s^2."""
        return self.mu_m3_s2 / self.radius_m**2

    def gravity_mps2(self, radius_m: ArrayLike) -> Array:
        """Gravity acceleration g = mu / r^2 at distance ``radius_m`` from the centre, m/s^2."""
        return self.mu_m3_s2 / jnp.asarray(radius_m) ** 2

    def circular_speed_mps(self, radius_m: ArrayLike) -> Array:
        """Circular orbital speed sqrt(g r) = sqrt(mu / r), m/s (§2.3's reference speed)."""
        return jnp.sqrt(self.mu_m3_s2 / jnp.asarray(radius_m))


# Presets. Earth: mean radius (the value of DESIGN.md), WGS-84 mu and sidereal rate.
# Mars: the Mars Science Laboratory data set (Dutta & Braun 2014). Moon: IAU mean
# radius, GM of the DE430 ephemeris, sidereal rotation (27.32 d).
_PRESETS = {
    "earth": dict(radius_m=6371000.0, mu_m3_s2=3.986004418e14, omega_rad_s=7.2921159e-5),
    "mars": dict(radius_m=3397000.0, mu_m3_s2=4.2828e13, omega_rad_s=7.0882e-5),
    "moon": dict(radius_m=1737400.0, mu_m3_s2=4.9028e12, omega_rad_s=2.6617e-6),
}

def planet_preset(name: str, **overrides: float) -> Planet:
    """A preset planet (``earth``, ``mars``, ``moon``) with any field overridden.

    ``g0_mps2`` may be given instead of ``mu_m3_s2``: then mu = g0 r0^2.
    """
    if name not in _PRESETS:
        raise ValueError(f"planet_preset: unknown planet {name!r}; expected one of {sorted(_PRESETS)}")
    params = dict(_PRESETS[name])
    g0 = overrides.pop("g0_mps2", None)
    params.update({k: v for k, v in overrides.items() if v is not None})
    if g0 is not None:
        params["mu_m3_s2"] = g0 * params["radius_m"] ** 2
    return Planet(**params)


EARTH = planet_preset("earth")
MARS = planet_preset("mars")
MOON = planet_preset("moon")
