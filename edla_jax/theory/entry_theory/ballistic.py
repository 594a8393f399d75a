"""First-order ballistic entry: Allen–Eggers (lecture notes §2.6, §2.7.2).

No lift, drag much larger than gravity, and a constant flight-path angle gamma_E: the
nondimensional equations of §2.3 reduce to d u / d Z = 2 u sqrt(H/r) / sin(gamma_E), so::

    u(Z) = u_E exp(2 (Z - Z_E) sqrt(H/r) / sin(gamma_E)),   v/v_E = exp((Z - Z_E) sqrt(H/r) / sin(gamma_E))

(Z_E ~ 0 at the entry interface; it is kept as an optional argument because with it the
result is the *exact* solution of a drag-only, straight-line descent through an
exponential atmosphere — the limit the tests check with the full equations of motion).
gamma_E < 0 (descending), in radians.

Deceleration a/g = sqrt(r/H) Z u peaks at Z* = -sin(gamma_E) sqrt(r/H)/2 (u* = u_E/e,
v* = v_E/sqrt(e)), where (a/g)_max = -u_E (r/H) sin(gamma_E)/(2 e), i.e.
a_max = -v_E^2 sin(gamma_E) / (2 e H) whatever the vehicle. (The notes' text prints the
factor as sqrt(r/H); Fig. 2.4's axis, aH/(u_E g r) peaking at -sin(gamma_E)/(2e), and
Table 2.3's (Zu)_max = -u_E sqrt(r/H) sin(gamma_E)/(2e) both give r/H.)
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jax.scipy.special import erf
from jax.typing import ArrayLike

E_NUMBER = float(jnp.e)


def _f(x: ArrayLike) -> Array:
    return jnp.asarray(x, dtype=float)


def _s(radius_over_scale_height: ArrayLike) -> Array:
    """sqrt(H/r)."""
    return 1.0 / jnp.sqrt(_f(radius_over_scale_height))


def ballistic_speed_variable(
    z: ArrayLike,
    u_entry: ArrayLike,
    radius_over_scale_height: ArrayLike,
    gamma_entry_rad: ArrayLike,
    z_entry: ArrayLike = 0.0,
) -> Array:
    """u(Z) = u_E exp(2 (Z - Z_E) sqrt(H/r) / sin(gamma_E)) (§2.6, Fig. 2.3)."""
    return _f(u_entry) * jnp.exp(
        2.0 * (_f(z) - _f(z_entry)) * _s(radius_over_scale_height) / jnp.sin(_f(gamma_entry_rad))
    )


def ballistic_speed_ratio(
    z: ArrayLike, radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike, z_entry: ArrayLike = 0.0
) -> Array:
    """v/v_E = exp((Z - Z_E) sqrt(H/r) / sin(gamma_E)) (§2.6)."""
    return jnp.exp((_f(z) - _f(z_entry)) * _s(radius_over_scale_height) / jnp.sin(_f(gamma_entry_rad)))


def ballistic_altitude_variable(
    speed_ratio: ArrayLike, radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike, z_entry: ArrayLike = 0.0
) -> Array:
    """Inverse of :func:`ballistic_speed_ratio`: Z = Z_E + sin(gamma_E) sqrt(r/H) log(v/v_E)."""
    return _f(z_entry) + jnp.sin(_f(gamma_entry_rad)) * jnp.sqrt(_f(radius_over_scale_height)) * jnp.log(
        _f(speed_ratio)
    )


def ballistic_deceleration_g(
    z: ArrayLike,
    u_entry: ArrayLike,
    radius_over_scale_height: ArrayLike,
    gamma_entry_rad: ArrayLike,
    z_entry: ArrayLike = 0.0,
) -> Array:
    """Drag deceleration a/g = sqrt(r/H) Z u(Z), in g (§2.6, Fig. 2.4)."""
    u = ballistic_speed_variable(z, u_entry, radius_over_scale_height, gamma_entry_rad, z_entry)
    return jnp.sqrt(_f(radius_over_scale_height)) * _f(z) * u


def ballistic_critical_altitude_variable(radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike) -> Array:
    """Z* = -sin(gamma_E) sqrt(r/H) / 2, where the deceleration peaks (§2.6)."""
    return -0.5 * jnp.sin(_f(gamma_entry_rad)) * jnp.sqrt(_f(radius_over_scale_height))


def ballistic_max_deceleration_g(
    u_entry: ArrayLike, radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike
) -> Array:
    """(a/g)_max = -u_E (r/H) sin(gamma_E) / (2 e), in g (§2.6; see the module docstring)."""
    return -_f(u_entry) * _f(radius_over_scale_height) * jnp.sin(_f(gamma_entry_rad)) / (2.0 * E_NUMBER)


def ballistic_max_deceleration_mps2(
    speed_entry_mps: ArrayLike, scale_height_m: ArrayLike, gamma_entry_rad: ArrayLike
) -> Array:
    """Allen–Eggers peak deceleration a_max = -v_E^2 sin(gamma_E) / (2 e H), m/s^2 (§2.6):
    independent of the vehicle (its ballistic coefficient only sets the altitude)."""
    return -_f(speed_entry_mps) ** 2 * jnp.sin(_f(gamma_entry_rad)) / (2.0 * E_NUMBER * _f(scale_height_m))


def ballistic_peak_deceleration_speed_mps(speed_entry_mps: ArrayLike) -> Array:
    """Speed at the peak deceleration, v* = v_E / sqrt(e) ~ 0.607 v_E, m/s (§2.6)."""
    return _f(speed_entry_mps) * jnp.exp(-0.5)


def ballistic_peak_parameter(
    rho0_kg_m3: ArrayLike,
    reference_area_m2: ArrayLike,
    drag_coefficient: ArrayLike,
    scale_height_m: ArrayLike,
    mass_kg: ArrayLike,
    gamma_entry_rad: ArrayLike,
) -> Array:
    """rho0 S C_D H / (m |sin(gamma_E)|) (§2.6): the deceleration peak is reached above the
    ground (rho* = -sin(gamma_E) m / (S C_D H) <= rho0) when this is >= 1; otherwise the
    deceleration grows until impact."""
    return (
        _f(rho0_kg_m3) * _f(reference_area_m2) * _f(drag_coefficient) * _f(scale_height_m)
        / (_f(mass_kg) * jnp.abs(jnp.sin(_f(gamma_entry_rad))))
    )


def ballistic_peak_is_above_ground(*args: ArrayLike) -> Array:
    """``ballistic_peak_parameter(*args) >= 1`` (same arguments)."""
    return ballistic_peak_parameter(*args) >= 1.0


def ballistic_peak_deceleration_altitude_m(peak_parameter: ArrayLike, scale_height_m: ArrayLike) -> Array:
    """Altitude of the peak deceleration, h* = H log(rho0/rho*) = H log(peak parameter), m,
    in an exponential atmosphere (negative: the peak would be below ground)."""
    return _f(scale_height_m) * jnp.log(_f(peak_parameter))


# ---- heating, §2.7.2 --------------------------------------------------------------------


def ballistic_heat_flux_bar(
    z: ArrayLike, u_entry: ArrayLike, radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike
) -> Array:
    """qbar = Z^(1/2) u_E^(3/2) exp(3 Z sqrt(H/r) / sin(gamma_E)) (§2.7.2)."""
    z = _f(z)
    return jnp.sqrt(z) * _f(u_entry) ** 1.5 * jnp.exp(3.0 * z * _s(radius_over_scale_height) / jnp.sin(_f(gamma_entry_rad)))


def ballistic_average_heat_flux_bar(
    z: ArrayLike, u_entry: ArrayLike, radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike
) -> Array:
    """qbar_av = Z u_E^(3/2) exp(3 Z sqrt(H/r) / sin(gamma_E)) (§2.7.2)."""
    z = _f(z)
    return z * _f(u_entry) ** 1.5 * jnp.exp(3.0 * z * _s(radius_over_scale_height) / jnp.sin(_f(gamma_entry_rad)))


def ballistic_max_heat_flux_altitude_variable(radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike) -> Array:
    """Z* = -sin(gamma_E) sqrt(r/H) / 6 of the peak heat flux (u* = u_E e^(-1/3),
    v* = v_E e^(-1/6)) (§2.7.2)."""
    return -jnp.sin(_f(gamma_entry_rad)) * jnp.sqrt(_f(radius_over_scale_height)) / 6.0


def ballistic_max_heat_flux_bar(u_entry: ArrayLike, radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike) -> Array:
    """qbar_max = u_E^(3/2) (r/H)^(1/4) (-sin(gamma_E)/(6 e))^(1/2) (§2.7.2, Table 2.3)."""
    return (
        _f(u_entry) ** 1.5 * _f(radius_over_scale_height) ** 0.25
        * jnp.sqrt(-jnp.sin(_f(gamma_entry_rad)) / (6.0 * E_NUMBER))
    )


def ballistic_max_average_heat_flux_altitude_variable(
    radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike
) -> Array:
    """Z*_av = -sin(gamma_E) sqrt(r/H) / 3 of the peak average heat flux (v* = v_E e^(-1/3)) (§2.7.2)."""
    return -jnp.sin(_f(gamma_entry_rad)) * jnp.sqrt(_f(radius_over_scale_height)) / 3.0


def ballistic_max_average_heat_flux_bar(
    u_entry: ArrayLike, radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike
) -> Array:
    """qbar_av,max = -u_E^(3/2) (r/H)^(1/2) sin(gamma_E) / (3 e) (§2.7.2, Table 2.3)."""
    return (
        -_f(u_entry) ** 1.5 * jnp.sqrt(_f(radius_over_scale_height)) * jnp.sin(_f(gamma_entry_rad)) / (3.0 * E_NUMBER)
    )


def ballistic_heat_load_bar(
    z_final: ArrayLike, u_entry: ArrayLike, radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike
) -> Array:
    """Qbar = int du / sqrt(Z) from entry (Z = 0) to Z_F through the error function (§2.7.2)::

        Qbar = u_E sqrt(2 pi sqrt(H/r) / (-sin gamma_E)) erf(y_F),   y_F^2 = -2 Z_F sqrt(H/r) / sin(gamma_E)

    (y_F^2 = log(u_E/u_F)); ``z_final = inf`` gives the whole entry, erf = 1.
    """
    s = _s(radius_over_scale_height)
    minus_sin = -jnp.sin(_f(gamma_entry_rad))
    y_final = jnp.sqrt(2.0 * _f(z_final) * s / minus_sin)
    return _f(u_entry) * jnp.sqrt(2.0 * jnp.pi * s / minus_sin) * erf(y_final)


def ballistic_peak_heat_flux_W_m2(
    speed_entry_mps: ArrayLike,
    gamma_entry_rad: ArrayLike,
    scale_height_m: ArrayLike,
    ballistic_coefficient_kg_m2: ArrayLike,
    nose_radius_m: ArrayLike,
    sutton_graves_k: ArrayLike,
) -> Array:
    """Peak stagnation heat flux of the Allen–Eggers entry with Sutton–Graves heating, W/m^2.

    At Z* of :func:`ballistic_max_heat_flux_altitude_variable`, rho* = -sin(gamma_E) beta/(3 H)
    (beta = m/(S C_D), kg/m^2) and v* = v_E e^(-1/6), so q_max = k sqrt(rho*/R_n) v*^3.
    """
    rho_star = -jnp.sin(_f(gamma_entry_rad)) * _f(ballistic_coefficient_kg_m2) / (3.0 * _f(scale_height_m))
    v_star = _f(speed_entry_mps) * jnp.exp(-1.0 / 6.0)
    return _f(sutton_graves_k) * jnp.sqrt(rho_star / _f(nose_radius_m)) * v_star**3


def ballistic_heat_load_J_m2(
    speed_entry_mps: ArrayLike,
    gamma_entry_rad: ArrayLike,
    scale_height_m: ArrayLike,
    ballistic_coefficient_kg_m2: ArrayLike,
    nose_radius_m: ArrayLike,
    sutton_graves_k: ArrayLike,
    speed_final_mps: ArrayLike = 0.0,
) -> Array:
    """Stagnation heat load of the Allen–Eggers entry with Sutton–Graves heating, J/m^2 (§2.7.2).

    The planet x vehicle x Qbar product of §2.3 with K = k sqrt(rho0) (g r)^(3/2); every
    planet constant cancels and it reduces to

        Q = k v_E^2 sqrt(pi H beta / (R_n |sin gamma_E|)) erf(sqrt(2 log(v_E/v_F)))

    (beta = m/(S C_D)); v_F = 0 gives the whole entry.
    """
    ratio = _f(speed_entry_mps) / jnp.maximum(_f(speed_final_mps), 1e-300)
    y_final = jnp.sqrt(2.0 * jnp.log(ratio))
    return (
        _f(sutton_graves_k) * _f(speed_entry_mps) ** 2
        * jnp.sqrt(jnp.pi * _f(scale_height_m) * _f(ballistic_coefficient_kg_m2)
                   / (_f(nose_radius_m) * jnp.abs(jnp.sin(_f(gamma_entry_rad)))))
        * erf(y_final)
    )
