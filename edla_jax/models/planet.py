"""Planets: radius, gravitational parameter, rotation rate (lecture notes §1.2, §1.3.3),
and for an oblate planet its J2 and reference ellipsoid.

Gravity is the inverse-square field of a spherically symmetric planet,
``g = g0 (r0/r)^2 = mu / r^2`` (§1.3.3, "Gravity force"), so the surface gravity
``g0`` is derived from ``mu`` and the radius rather than stored separately. An oblate
planet adds the zonal J2 term of its potential,
``U = -(mu/r) [1 - J2 (a/r)^2 P2(sin phi_c)]`` with ``P2(x) = (3x^2 - 1)/2``, whose
gradient has a radial and a northward part (:meth:`Planet.gravity_components_mps2`); with
a flattening, altitudes and latitudes for the atmosphere, the events and the reports are
geodetic, above the ellipsoid (:mod:`edla_jax.models.ellipsoid`).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..names import PLANET_PRESETS
from ._fields import real_field
from .ellipsoid import geodetic_from_geocentric


class Planet(eqx.Module):
    """A uniformly rotating planet: a sphere, or with ``j2`` and ``flattening`` an oblate
    one.

    The state's altitude is ``h = r - radius_m`` (r the distance from the centre) and its
    latitude the geocentric one; :meth:`geodetic` converts them to the ellipsoid's.

    Attributes:
        radius_m: reference radius r0, m: the surface of a sphere; for an oblate planet the
            ellipsoid's equatorial radius a (and the reference radius of J2).
        mu_m3_s2: gravitational parameter mu = G M, m^3/s^2.
        omega_rad_s: rotation rate about the polar axis, rad/s (positive eastward).
        j2: the second zonal harmonic of the gravity field (static: a planet's constant;
            0: a central field, and the programs carry no J2 term at all).
        flattening: the reference ellipsoid's flattening f = (a - b)/a (static; 0: a
            sphere, and altitudes and latitudes are the state's own).
    """

    radius_m: Float[Array, ""] = real_field()
    mu_m3_s2: Float[Array, ""] = real_field()
    omega_rad_s: Float[Array, ""] = real_field(0.0)
    j2: float = eqx.field(static=True, default=0.0, converter=float)
    flattening: float = eqx.field(static=True, default=0.0, converter=float)

    def __check_init__(self):
        if not 0.0 <= self.j2 < 1.0:
            raise ValueError(f"Planet: j2 must be in [0, 1), got {self.j2}")
        if not 0.0 <= self.flattening < 1.0:
            raise ValueError(f"Planet: flattening must be in [0, 1), got {self.flattening}")

    @property
    def oblate(self) -> bool:
        """Whether altitudes and latitudes are geodetic (a nonzero flattening)."""
        return self.flattening != 0.0

    def gravity_components_mps2(self, radius_m: ArrayLike, lat_rad: ArrayLike) -> tuple[Array, Array]:
        """(inward radial, northward) gravity at distance ``radius_m`` and geocentric
        latitude ``lat_rad``, m/s^2: the gradient of the J2 potential::

            g_r = (mu/r^2) [1 - (3/2) J2 (a/r)^2 (3 sin^2 phi - 1)]
            g_N = -3 (mu/r^2) J2 (a/r)^2 sin phi cos phi

        (with J2 = 0: ``mu/r^2`` and 0, and no J2 operation in the program)."""
        r = jnp.asarray(radius_m)
        central = self.mu_m3_s2 / r**2
        if self.j2 == 0.0:
            return central, jnp.zeros_like(central)
        s, c = jnp.sin(lat_rad), jnp.cos(lat_rad)
        k = self.j2 * (self.radius_m / r) ** 2
        return central * (1.0 - 1.5 * k * (3.0 * s * s - 1.0)), -3.0 * central * k * s * c

    def surface_altitude_m(self, altitude_m: ArrayLike, lat_rad: ArrayLike) -> Array:
        """The height above the planet's surface that the atmosphere and the events use:
        the state's altitude on a sphere, the geodetic one over an ellipsoid, m."""
        return self.geodetic(altitude_m, lat_rad)[0] if self.oblate else jnp.asarray(altitude_m)

    def geodetic(self, altitude_m: ArrayLike, lat_rad: ArrayLike) -> tuple[Array, Array]:
        """(geodetic altitude (m), geodetic latitude (rad)) of the state's altitude
        ``h = r - radius_m`` and geocentric latitude; the same values on a sphere."""
        if not self.oblate:
            return jnp.asarray(altitude_m), jnp.asarray(lat_rad)
        lat, height = geodetic_from_geocentric(self.radius_m + altitude_m, lat_rad, self.radius_m, self.flattening)
        return height, lat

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


# The presets' fields and their sources: edla_jax.names (the configs read them without JAX).
_PRESETS = PLANET_PRESETS

def planet_preset(name: str, **overrides: float) -> Planet:
    """A preset planet (``earth``, ``mars``, ``moon``: spheres; ``earth_wgs84``,
    ``mars_iau``: oblate, with J2 and their ellipsoids) with any field overridden.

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
