"""An atmosphere given as a table of density and temperature against altitude.

Measured or modelled profiles (a lander's reconstructed atmosphere, a Mars-GRAM or
Venus-GRAM output, a sounding) come as tables. :class:`TabulatedAtmosphere` interpolates
the logarithm of the density and the temperature in altitude with the shape-preserving
cubic of :func:`edla_jax.models.aero.pchip` (Fritsch & Carlson 1980):

* ``ln rho`` is the quantity an atmosphere is nearly linear in (lecture notes §2.2: an
  exponential between breakpoints is a straight line): USSA 1976 tabulated every 2 km
  (0.2-0.3 scale heights) and at its layer bases is reproduced to 1e-4 between
  breakpoints where it is smooth, to 0.3 % and 1 K next to a kink of its temperature
  profile (a C1 interpolant rounds a kink: give a profile's kinks as breakpoints);
* the interpolant never leaves the range of the two breakpoints around it, so a density
  that falls with altitude in the table falls between its breakpoints too (no spurious
  inversion of the density, which an entry's drag and a guidance law's density estimate
  would feel), and the temperature has no overshoot;
* it is C1 in altitude (the integrator's error control and the scale height
  ``H = -rho / (drho/dh)`` of :func:`edla_jax.models.scale_height_m` want a continuous
  derivative) and differentiable with respect to the table.

Outside the table, ``ln rho`` continues linearly with the interpolant's own end slope
(an exponential atmosphere with the end's scale height, so the density stays C1 across
the ends) and the temperature is held. The pressure is the ideal-gas ``p = rho R T`` and
the speed of sound ``sqrt(gamma R T)``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._fields import real_field
from .aero import _concrete, pchip
from .atmosphere import AbstractAtmosphere, AtmosphereState, _as_float_array

__all__ = ["TabulatedAtmosphere"]


class TabulatedAtmosphere(AbstractAtmosphere):
    """Density and temperature tabulated against geometric altitude (see the module docstring).

    Attributes:
        altitude_m: (n,) strictly increasing geometric altitudes, m (n >= 2).
        density_kg_m3: (n,) densities, kg/m^3 (> 0).
        temperature_K: (n,) temperatures, K (> 0).
        gas_constant_J_kgK: specific gas constant R, J/(kg K).
        heat_capacity_ratio: gamma (dimensionless).
    """

    altitude_m: Float[Array, " n"] = real_field(vector=True)
    density_kg_m3: Float[Array, " n"] = real_field(vector=True)
    temperature_K: Float[Array, " n"] = real_field(vector=True)
    gas_constant_J_kgK: Float[Array, ""] = real_field()
    heat_capacity_ratio: Float[Array, ""] = real_field()

    def __check_init__(self):
        n = self.altitude_m.shape[0] if self.altitude_m.ndim == 1 else 0
        if n < 2:
            raise ValueError(f"TabulatedAtmosphere: altitude_m must be a 1-D sequence of >= 2 values, got shape {self.altitude_m.shape}")
        for name in ("density_kg_m3", "temperature_K"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"TabulatedAtmosphere: {name} must have the shape of altitude_m ({n},), "
                                 f"got {getattr(self, name).shape}")
        checks = (("altitude_m", lambda v: np.all(np.isfinite(v)) and np.all(np.diff(v) > 0), "finite and strictly increasing"),
                  ("density_kg_m3", lambda v: np.all(np.isfinite(v)) and np.all(v > 0), "finite and > 0"),
                  ("temperature_K", lambda v: np.all(np.isfinite(v)) and np.all(v > 0), "finite and > 0"),
                  ("gas_constant_J_kgK", lambda v: np.isfinite(v) and v > 0, "finite and > 0"),
                  ("heat_capacity_ratio", lambda v: np.isfinite(v) and v > 1, "finite and > 1"))
        for name, ok, expected in checks:
            values = _concrete(getattr(self, name))
            if values is not None and not ok(values):
                raise ValueError(f"TabulatedAtmosphere: {name} must be {expected}, got {values}")

    def _continued(self, values: Array, h: Array, extrapolate: bool) -> Array:
        """PCHIP of ``values`` at the flat altitudes ``h``; outside the table continued
        linearly with the interpolant's end slopes (``extrapolate``) or held."""
        z = self.altitude_m
        inside = pchip(z, values, h)
        if not extrapolate:
            return inside
        slope = jax.grad(lambda x: pchip(z, values, x[None])[0])
        below = values[0] + slope(z[0]) * (h - z[0])
        above = values[-1] + slope(z[-1]) * (h - z[-1])
        return jnp.where(h < z[0], below, jnp.where(h > z[-1], above, inside))

    def log_density_kg_m3(self, altitude_m: ArrayLike) -> Array:
        h = _as_float_array(altitude_m)
        return self._continued(jnp.log(self.density_kg_m3), h.reshape(-1), True).reshape(h.shape)

    def __call__(self, altitude_m: ArrayLike) -> AtmosphereState:
        h = _as_float_array(altitude_m)
        rho = jnp.exp(self.log_density_kg_m3(h))
        T = self._continued(self.temperature_K, h.reshape(-1), False).reshape(h.shape)
        p = rho * self.gas_constant_J_kgK * T
        a = jnp.sqrt(self.heat_capacity_ratio * self.gas_constant_J_kgK * T)
        return AtmosphereState(temperature_K=T, pressure_Pa=p, density_kg_m3=rho, speed_of_sound_mps=a)
