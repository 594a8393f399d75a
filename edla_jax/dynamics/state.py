"""The state vector of a point-mass trajectory and the force that drives it (§1.3).

``state = [h_m, lon_rad, lat_rad, v_mps, gamma_rad, psi_rad, m_kg]``: altitude, longitude,
latitude, speed relative to the rotating planet, flight-path angle (positive up),
heading (from North, positive towards East) and mass. Every equation of motion is a pure
function ``f(state, force, planet) -> d(state)/dt`` (:data:`EquationsOfMotion`).
"""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..models import Planet
from .sincos import sin_cos

__all__ = ["GAMMA", "H", "LAT", "LON", "MASS", "PSI", "STATE_NAMES", "STATE_SIZE", "V", "EquationsOfMotion", "SpecificForce"]

# Indices into the state vector.
H, LON, LAT, V, GAMMA, PSI, MASS = range(7)
STATE_NAMES = ("h_m", "lon_rad", "lat_rad", "v_mps", "gamma_rad", "psi_rad", "m_kg")
STATE_SIZE = len(STATE_NAMES)


class SpecificForce(eqx.Module):
    """Aerodynamic plus propulsive force per unit mass, in wind axes (§1.3.3).

    Attributes:
        tangential_mps2: along the relative velocity, ``(T cos(eps) - D) / m``, m/s^2.
        normal_mps2: normal to the velocity in the symmetry plane,
            ``(T sin(eps) + L) / m``, m/s^2.
        bank_rad: bank (velocity roll) angle sigma of the normal force about the
            velocity, rad.
        mass_rate_kg_s: dm/dt, kg/s (``-T / (g0 Isp)``; zero without thrust).
        lateral_mps2: a horizontal force normal to the velocity, positive where
            ``normal_mps2 sin(bank_rad)`` is (it adds to it), m/s^2: the part of the
            aerodynamic force that a wind turns out of the (normal, bank) form, since in a
            wind the air-relative velocity, along which drag acts, differs from the
            planet-relative one the state carries. None (no term) without wind.
    """

    tangential_mps2: Float[Array, ""]
    normal_mps2: Float[Array, ""]
    bank_rad: Float[Array, ""]
    mass_rate_kg_s: Float[Array, ""]
    lateral_mps2: Float[Array, ""] | None = None

    @property
    def side_mps2(self) -> Array:
        """The horizontal part of the force normal to the velocity, ``f_n sin(sigma)``
        plus ``lateral_mps2`` where there is one, m/s^2."""
        return self.side_given(sin_cos(self.bank_rad)[0])

    def side_given(self, sin_bank: Array) -> Array:
        """:attr:`side_mps2` from ``sin(bank_rad)``, for equations of motion that have the
        bank's sine already, m/s^2."""
        side = self.normal_mps2 * sin_bank
        return side if self.lateral_mps2 is None else side + self.lateral_mps2


EquationsOfMotion = Callable[[Array, SpecificForce, Planet], Array]
