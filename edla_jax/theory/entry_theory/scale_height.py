"""Density scale height H of an atmosphere from its temperature profile (lecture notes §2.2).

Hydrostatic equilibrium dp/dr = -rho g of a perfect gas p = rho R Theta gives
d rho / rho = -dr / H with::

    H = ( (1/Theta) dTheta/dr + g / (R Theta) )^(-1)

* constant H: the strictly exponential atmosphere (an oversimplification over a wide range);
* isothermal (dTheta/dr = 0): H = R Theta / g, so g H = R Theta is exactly constant;
* the US Standard Atmosphere 1976: Theta piecewise linear in geopotential altitude, so
  dTheta/dr = L (r0/(r0+h))^2 with L the layer's lapse rate (Table 2.1), and
  g = g0 (r0/(r0+h))^2 on the standard's own r0 = 6356.766 km.

These are written from the temperature alone; :func:`edla_jax.models.scale_height_m`
differentiates a model's *density* instead, which is the independent check the tests use.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ...models.atmosphere import (
    USSA_EARTH_RADIUS_M,
    USSA_G0_MPS2,
    USSA_GAS_CONSTANT_J_KGK,
    USSA_TOP_ALTITUDE_M,
    ussa1976,
)


def _f(x: ArrayLike) -> Array:
    return jnp.asarray(x, dtype=float)


def scale_height_from_temperature_m(
    temperature_K: ArrayLike,
    temperature_gradient_K_m: ArrayLike,
    gravity_mps2: ArrayLike,
    gas_constant_J_kgK: ArrayLike = USSA_GAS_CONSTANT_J_KGK,
) -> Array:
    """H = ((1/Theta) dTheta/dr + g/(R Theta))^(-1), m (§2.2).

    Args:
        temperature_K: Theta, K. temperature_gradient_K_m: dTheta/dr, K/m (a lapse rate
            with the sign of the increase upwards). gravity_mps2: g, m/s^2.
        gas_constant_J_kgK: R, J/(kg K).
    """
    theta = _f(temperature_K)
    return 1.0 / (_f(temperature_gradient_K_m) / theta + _f(gravity_mps2) / (_f(gas_constant_J_kgK) * theta))


def constant_scale_height_m(scale_height_m: ArrayLike, altitude_m: ArrayLike) -> Array:
    """The strictly exponential atmosphere: H(h) = H, m, broadcast to the altitude's shape."""
    return _f(scale_height_m) * jnp.ones_like(_f(altitude_m))


def isothermal_scale_height_m(
    temperature_K: ArrayLike,
    altitude_m: ArrayLike,
    surface_radius_m: ArrayLike,
    surface_gravity_mps2: ArrayLike,
    gas_constant_J_kgK: ArrayLike = USSA_GAS_CONSTANT_J_KGK,
) -> Array:
    """Isothermal atmosphere in inverse-square gravity: H = R Theta / g(h), m, with
    g(h) = g0 (r0/(r0 + h))^2; g H = R Theta is constant (§2.2)."""
    r0 = _f(surface_radius_m)
    g = _f(surface_gravity_mps2) * (r0 / (r0 + _f(altitude_m))) ** 2
    return scale_height_from_temperature_m(temperature_K, 0.0, g, gas_constant_J_kgK)


def ussa1976_scale_height_m(altitude_m: ArrayLike) -> Array:
    """Scale height of the US Standard Atmosphere 1976 from its temperature profile, m
    (§2.2, Table 2.1), at geometric altitudes from -5 to 86 km.

    dTheta/dr is the derivative of the standard's (molecular-scale) temperature with
    respect to geometric altitude, taken by forward-mode differentiation of the
    temperature (piecewise linear in geopotential altitude); the density is not used.
    Above 86 km the module's atmosphere is a continuation, not the standard, so this
    function is defined only up to 86 km (values above it are ``nan``).
    """
    h = _f(altitude_m)
    theta, dtheta_dh = jax.jvp(lambda x: ussa1976(x).temperature_K, (h,), (jnp.ones_like(h),))
    g = USSA_G0_MPS2 * (USSA_EARTH_RADIUS_M / (USSA_EARTH_RADIUS_M + h)) ** 2
    H = scale_height_from_temperature_m(theta, dtheta_dh, g, USSA_GAS_CONSTANT_J_KGK)
    return jnp.where(h <= USSA_TOP_ALTITUDE_M, H, jnp.nan)


def radius_over_scale_height(radius_m: ArrayLike, scale_height_m: ArrayLike) -> Array:
    """r/H, the one planet parameter of the nondimensional equations of §2.3 (Earth: 750 to
    1300 in the notes, 900 on average)."""
    return _f(radius_m) / _f(scale_height_m)
