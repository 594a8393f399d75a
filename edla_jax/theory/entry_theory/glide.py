"""First-order equilibrium gliding entry (lecture notes §2.5, §2.7.1).

Small flight-path angle (cos gamma ~ 1, sin gamma ~ gamma), constant E = C_L/C_D, and
quasi-equilibrium normal to the path, d gamma/d theta ~ 0, in the nondimensional
equations of §2.3::

    du/dtheta = -2 Z u sqrt(r/H) - (2 - u) gamma
    dZ/dtheta = -(r/H) Z gamma
    dgamma/dtheta = sqrt(r/H) E Z + 1 - 1/u

The last one set to zero gives the equilibrium glide Zbar(u); equating du/dZ along
Zbar(u) with its value from the first two gives gamma(u); dropping (2 - u) gamma in the
first and integrating gives the range theta(u). u is v^2/(g r) (Chapman's speed
variable), Z the altitude variable; r/H is the planet's one parameter.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

# Critical speed variables of §2.7.1 (Table 2.2): peak heat flux and peak average heat flux.
GLIDE_PEAK_HEAT_FLUX_U = 2.0 / 3.0
GLIDE_PEAK_AVERAGE_HEAT_FLUX_U = 1.0 / 3.0


def _f(x: ArrayLike) -> Array:
    return jnp.asarray(x, dtype=float)


def glide_altitude_variable(u: ArrayLike, radius_over_scale_height: ArrayLike, lift_to_drag: ArrayLike) -> Array:
    """Equilibrium glide Zbar(u) = sqrt(H/r) (1 - u)/u (C_D/C_L) (§2.5, Fig. 2.1), the root of
    d gamma/d theta = 0."""
    u = _f(u)
    return (1.0 - u) / (u * _f(lift_to_drag) * jnp.sqrt(_f(radius_over_scale_height)))


def glide_speed_variable(z: ArrayLike, radius_over_scale_height: ArrayLike, lift_to_drag: ArrayLike) -> Array:
    """Inverse of :func:`glide_altitude_variable`: u = 1 / (1 + sqrt(r/H) E Z)."""
    return 1.0 / (1.0 + jnp.sqrt(_f(radius_over_scale_height)) * _f(lift_to_drag) * _f(z))


def glide_flight_path_rad(u: ArrayLike, radius_over_scale_height: ArrayLike, lift_to_drag: ArrayLike) -> Array:
    """Flight-path angle of the equilibrium glide (§2.5, Fig. 2.2), rad::

        gamma(u) = -(C_D/C_L) 2 (1 - u) / ((r/H) u (1 - u) + (2 - u))

    Tends to -1/E (the flight-mechanics glide angle) as u -> 0.
    """
    u = _f(u)
    return -2.0 * (1.0 - u) / (_f(lift_to_drag) * (_f(radius_over_scale_height) * u * (1.0 - u) + (2.0 - u)))


def glide_range_rad(u: ArrayLike, u_entry: ArrayLike, lift_to_drag: ArrayLike) -> Array:
    """Range angle flown from u_entry to u, theta(u) = (E/2) log((1 - u)/(1 - u_entry)), rad (§2.5)."""
    return 0.5 * _f(lift_to_drag) * jnp.log((1.0 - _f(u)) / (1.0 - _f(u_entry)))


def glide_deceleration_g(u: ArrayLike, lift_to_drag: ArrayLike) -> Array:
    """Tangential deceleration of the equilibrium glide, a_t/g = (1 - u)/E, in g (§2.5)."""
    return (1.0 - _f(u)) / _f(lift_to_drag)


def glide_load_factor_g(u: ArrayLike, lift_to_drag: ArrayLike) -> Array:
    """Load factor of the equilibrium glide, a/g = (1 - u) sqrt(1 + 1/E^2), in g (§2.5)."""
    return (1.0 - _f(u)) * jnp.sqrt(1.0 + 1.0 / _f(lift_to_drag) ** 2)


def glide_heat_flux_bar(u: ArrayLike, radius_over_scale_height: ArrayLike, lift_to_drag: ArrayLike) -> Array:
    """qbar = Zbar^(1/2) u^(3/2) = u (1 - u)^(1/2) / (E^(1/2) (r/H)^(1/4)) (§2.7.1)."""
    u = _f(u)
    return u * jnp.sqrt(1.0 - u) / (jnp.sqrt(_f(lift_to_drag)) * _f(radius_over_scale_height) ** 0.25)


def glide_average_heat_flux_bar(u: ArrayLike, radius_over_scale_height: ArrayLike, lift_to_drag: ArrayLike) -> Array:
    """qbar_av = Zbar u^(3/2) = (1 - u) u^(1/2) / (E (r/H)^(1/2)) (§2.7.1)."""
    u = _f(u)
    return (1.0 - u) * jnp.sqrt(u) / (_f(lift_to_drag) * jnp.sqrt(_f(radius_over_scale_height)))


def glide_max_heat_flux_bar(radius_over_scale_height: ArrayLike, lift_to_drag: ArrayLike) -> Array:
    """Peak qbar = 2 / (3 sqrt(3) E^(1/2) (r/H)^(1/4)), at u = 2/3 (v = 0.816 v_c) (§2.7.1)."""
    return 2.0 / (3.0 * jnp.sqrt(3.0) * jnp.sqrt(_f(lift_to_drag)) * _f(radius_over_scale_height) ** 0.25)


def glide_max_average_heat_flux_bar(radius_over_scale_height: ArrayLike, lift_to_drag: ArrayLike) -> Array:
    """Peak qbar_av = 2 / (3 sqrt(3) E (r/H)^(1/2)), at u = 1/3 (v = 0.577 v_c) (§2.7.1)."""
    return 2.0 / (3.0 * jnp.sqrt(3.0) * _f(lift_to_drag) * jnp.sqrt(_f(radius_over_scale_height)))


def _glide_heat_load_antiderivative(u: Array) -> Array:
    # d/du [asin(sqrt u) - sqrt(u (1 - u))] = sqrt(u / (1 - u)); 0 at u = 0, pi/2 at u = 1.
    # (The notes' footnote writes it with sinh^-1 of an imaginary argument; this is the
    # same function in real form.)
    return jnp.arcsin(jnp.sqrt(u)) - jnp.sqrt(u * (1.0 - u))


def glide_heat_load_bar(
    u_final: ArrayLike, u_entry: ArrayLike, radius_over_scale_height: ArrayLike, lift_to_drag: ArrayLike
) -> Array:
    """Qbar = int_{u_f}^{u_E} du / sqrt(Zbar(u)) = (r/H)^(1/4) E^(1/2) int u^(1/2)/(1 - u)^(1/2) du (§2.7.1).

    Closed form: (r/H)^(1/4) E^(1/2) [F(u_E) - F(u_f)], F(u) = asin(sqrt u) - sqrt(u(1 - u));
    from u_E = 1 to u_f = 0 it is (pi/2) (r/H)^(1/4) E^(1/2).
    """
    scale = _f(radius_over_scale_height) ** 0.25 * jnp.sqrt(_f(lift_to_drag))
    return scale * (_glide_heat_load_antiderivative(_f(u_entry)) - _glide_heat_load_antiderivative(_f(u_final)))


def glide_total_heat_load_bar(radius_over_scale_height: ArrayLike, lift_to_drag: ArrayLike) -> Array:
    """Qbar from orbital speed to rest, (pi/2) (r/H)^(1/4) (C_L/C_D)^(1/2) (§2.7.1)."""
    return 0.5 * jnp.pi * _f(radius_over_scale_height) ** 0.25 * jnp.sqrt(_f(lift_to_drag))


def glide_time_of_flight_s(
    u_final: ArrayLike, u_entry: ArrayLike, lift_to_drag: ArrayLike, gravity_mps2: ArrayLike, radius_m: ArrayLike
) -> Array:
    """Time to glide from u_entry to u_final, s (§2.3, "Altitude and time-of-flight").

    dt = sqrt(H/g) du / (2 Z u^(3/2)) along Zbar(u) integrates to
    E sqrt(r/g) [artanh(sqrt u_E) - artanh(sqrt u_f)] (H cancels).
    """
    return _f(lift_to_drag) * jnp.sqrt(_f(radius_m) / _f(gravity_mps2)) * (
        jnp.arctanh(jnp.sqrt(_f(u_entry))) - jnp.arctanh(jnp.sqrt(_f(u_final)))
    )
