"""Chapman's nondimensional entry variables and the loads written in them (lecture notes §2.3).

The altitude/density variable and the speed variable of §2.3 (Chapman, NASA TR R-11, 1959)::

    Z = (rho S C_D / (2 m)) sqrt(r H)        u = v^2 / (g r)

with r the distance from the planet's centre, H the density scale height (§2.2) and g
the gravity at r (so g r = mu / r and u is the squared ratio of the speed to the local
circular speed). In these variables the loads of a vehicle of constant C_D split, as in
the notes, into a planet factor, a vehicle factor and a nondimensional trajectory factor:

* tangential deceleration  -(1/g) dv/dt = sqrt(r/H) Z u + sin(gamma)
* load factor               a/g = sqrt(r/H) Z u sqrt(1 + (C_L/C_D)^2)
* dynamic pressure          rho v^2 / 2 = (m g / (S C_D)) sqrt(r/H) Z u
* stagnation heat flux      q_s = [K / (rho0^2 r0 H)^(1/4)] [2 m / (R_n S C_D)]^(1/2) Z^(1/2) u^(3/2)
* average heat flux         q_av = C_F rho v^3 / 4, proportional to Z u^(3/2)
* heat load                 Q_s = int q_s dt = [(K/2) (H / (g0^2 rho0^2 r0))^(1/4)] [2 m / (R_n S C_D)]^(1/2) Qbar,
                            Qbar = int_u^{u_E} du / sqrt(Z)

The heat flux uses the stagnation-point law ``q_s = (K / sqrt(R_n)) (rho/rho0)^(1/2)
(v / sqrt(g r))^3`` of §2.3 (laminar: n = 1/2, m = 3); Sutton–Graves,
``q_s = k sqrt(rho / R_n) v^3``, is the same law with ``K = k sqrt(rho0) (g r)^(3/2)``
(:func:`chapman_constant`). The OCR of the notes drops exponents in the planet factors;
they are re-derived here (and checked in ``tests/test_entry_theory.py``).

Units: SI. Loads "in g" are multiples of the local gravity g of the definition of u (the
notes' g), not of the standard 9.80665 m/s^2.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike


def _f(x: ArrayLike) -> Array:
    return jnp.asarray(x, dtype=float)


def altitude_variable(
    density_kg_m3: ArrayLike,
    mass_kg: ArrayLike,
    reference_area_m2: ArrayLike,
    drag_coefficient: ArrayLike,
    radius_m: ArrayLike,
    scale_height_m: ArrayLike,
) -> Array:
    """Chapman's altitude variable Z = (rho S C_D / 2m) sqrt(r H), dimensionless (§2.3).

    Args:
        density_kg_m3: rho, kg/m^3. mass_kg: m, kg. reference_area_m2: S, m^2.
        drag_coefficient: C_D. radius_m: r (from the planet's centre), m.
        scale_height_m: H, m.
    """
    return (
        _f(density_kg_m3) * _f(reference_area_m2) * _f(drag_coefficient) / (2.0 * _f(mass_kg))
        * jnp.sqrt(_f(radius_m) * _f(scale_height_m))
    )


def density_from_altitude_variable(
    z: ArrayLike,
    mass_kg: ArrayLike,
    reference_area_m2: ArrayLike,
    drag_coefficient: ArrayLike,
    radius_m: ArrayLike,
    scale_height_m: ArrayLike,
) -> Array:
    """Inverse of :func:`altitude_variable`: rho = 2 m Z / (S C_D sqrt(r H)), kg/m^3 (§2.3)."""
    return (
        2.0 * _f(mass_kg) * _f(z)
        / (_f(reference_area_m2) * _f(drag_coefficient) * jnp.sqrt(_f(radius_m) * _f(scale_height_m)))
    )


def altitude_from_altitude_variable(z: ArrayLike, z_surface: ArrayLike, scale_height_m: ArrayLike) -> Array:
    """Altitude h = H log(Z0 / Z), m, in an exponential atmosphere (§2.3, "Altitude and
    time-of-flight"), with Z0 the value of Z at the surface (:func:`altitude_variable`
    of rho0 at r0). The notes take r ~ r0 inside sqrt(r H), so this is exact only for
    h << r0 (the error in h is H/2 log((r0 + h)/r0), about 30 m at 60 km on Earth)."""
    return _f(scale_height_m) * jnp.log(_f(z_surface) / _f(z))


def speed_variable(speed_mps: ArrayLike, gravity_mps2: ArrayLike, radius_m: ArrayLike) -> Array:
    """Chapman's speed variable u = v^2 / (g r), dimensionless (§2.3).

    Args:
        speed_mps: v, m/s. gravity_mps2: g at r, m/s^2. radius_m: r, m.
    """
    return _f(speed_mps) ** 2 / (_f(gravity_mps2) * _f(radius_m))


def speed_from_speed_variable(u: ArrayLike, gravity_mps2: ArrayLike, radius_m: ArrayLike) -> Array:
    """Inverse of :func:`speed_variable`: v = sqrt(u g r), m/s."""
    return jnp.sqrt(_f(u) * _f(gravity_mps2) * _f(radius_m))


def tangential_deceleration_g(
    z: ArrayLike, u: ArrayLike, radius_over_scale_height: ArrayLike, flight_path_rad: ArrayLike = 0.0
) -> Array:
    """Tangential deceleration -(1/g) dv/dt = sqrt(r/H) Z u + sin(gamma), in g (§2.3).

    The first term is the drag, D/(m g); the second the component of gravity along the
    path (negative when descending: gravity speeds the vehicle up). For small flight-path
    angles a_t/g ~ sqrt(r/H) Z u.
    """
    return jnp.sqrt(_f(radius_over_scale_height)) * _f(z) * _f(u) + jnp.sin(_f(flight_path_rad))


def load_factor_g(z: ArrayLike, u: ArrayLike, radius_over_scale_height: ArrayLike, lift_to_drag: ArrayLike = 0.0) -> Array:
    """Aerodynamic load factor sqrt(L^2 + D^2)/(m g) = sqrt(r/H) Z u sqrt(1 + E^2), in g (§2.3),
    with E = C_L/C_D."""
    e = _f(lift_to_drag)
    return jnp.sqrt(_f(radius_over_scale_height)) * _f(z) * _f(u) * jnp.sqrt(1.0 + e**2)


def dynamic_pressure_Pa(
    z: ArrayLike,
    u: ArrayLike,
    radius_over_scale_height: ArrayLike,
    mass_kg: ArrayLike,
    reference_area_m2: ArrayLike,
    drag_coefficient: ArrayLike,
    gravity_mps2: ArrayLike,
) -> Array:
    """Dynamic pressure rho v^2/2 = (m g / (S C_D)) sqrt(r/H) Z u, Pa (§2.3)."""
    vehicle = _f(mass_kg) * _f(gravity_mps2) / (_f(reference_area_m2) * _f(drag_coefficient))
    return vehicle * jnp.sqrt(_f(radius_over_scale_height)) * _f(z) * _f(u)


def chapman_constant(sutton_graves_k: ArrayLike, rho0_kg_m3: ArrayLike, circular_speed_mps: ArrayLike) -> Array:
    """The K of the §2.3 heat-flux law equal to Sutton–Graves' k: K = k sqrt(rho0) v_c^3,
    W m^-3/2, with v_c = sqrt(g r) the reference (circular) speed, m/s."""
    return _f(sutton_graves_k) * jnp.sqrt(_f(rho0_kg_m3)) * _f(circular_speed_mps) ** 3


def heat_flux_planet_factor(
    chapman_K: ArrayLike, rho0_kg_m3: ArrayLike, surface_radius_m: ArrayLike, scale_height_m: ArrayLike
) -> Array:
    """Planet factor of the heat flux, K / (rho0^2 r0 H)^(1/4) (§2.3, §2.7).

    Units: W m^-3/2 / (kg^2 m^-4)^(1/4) = W m^-1/2 kg^-1/2; with the vehicle factor
    (kg/m)^(1/2) the product is W/m^2.
    """
    return _f(chapman_K) / (_f(rho0_kg_m3) ** 2 * _f(surface_radius_m) * _f(scale_height_m)) ** 0.25


def heat_vehicle_factor(
    mass_kg: ArrayLike, nose_radius_m: ArrayLike, reference_area_m2: ArrayLike, drag_coefficient: ArrayLike
) -> Array:
    """Vehicle factor of the heat flux and heat load, [2 m / (R_n S C_D)]^(1/2), (kg/m)^(1/2) (§2.3)."""
    return jnp.sqrt(
        2.0 * _f(mass_kg) / (_f(nose_radius_m) * _f(reference_area_m2) * _f(drag_coefficient))
    )


def nondimensional_heat_flux(z: ArrayLike, u: ArrayLike) -> Array:
    """Trajectory factor of the stagnation heat flux, qbar = Z^(1/2) u^(3/2) (§2.3, §2.7)."""
    return jnp.sqrt(_f(z)) * _f(u) ** 1.5


def nondimensional_average_heat_flux(z: ArrayLike, u: ArrayLike) -> Array:
    """Trajectory factor of the average heat flux, qbar_av = Z u^(3/2) (§2.7)."""
    return _f(z) * _f(u) ** 1.5


def heat_flux_W_m2(
    z: ArrayLike, u: ArrayLike, planet_factor: ArrayLike, vehicle_factor: ArrayLike, fraction: ArrayLike = 1.0
) -> Array:
    """Heat flux q = k [planet] [vehicle] Z^(1/2) u^(3/2), W/m^2 (§2.3).

    Args:
        planet_factor: :func:`heat_flux_planet_factor`. vehicle_factor:
            :func:`heat_vehicle_factor`. fraction: k = q/q_s of the similarity law
            (1 at the stagnation point).
    """
    return _f(fraction) * _f(planet_factor) * _f(vehicle_factor) * nondimensional_heat_flux(z, u)


def average_heat_flux_W_m2(
    z: ArrayLike,
    u: ArrayLike,
    skin_friction_coefficient: ArrayLike,
    mass_kg: ArrayLike,
    reference_area_m2: ArrayLike,
    drag_coefficient: ArrayLike,
    gravity_mps2: ArrayLike,
    radius_m: ArrayLike,
    scale_height_m: ArrayLike,
) -> Array:
    """Average heat flux q_av = C_F rho v^3 / 4, W/m^2, written as
    (C_F/4) (2 m/(S C_D)) (g r)^(3/2) / sqrt(r H) * Z u^(3/2) (§2.7)."""
    gr = _f(gravity_mps2) * _f(radius_m)
    factor = 0.25 * _f(skin_friction_coefficient) * 2.0 * _f(mass_kg) / (_f(reference_area_m2) * _f(drag_coefficient))
    return factor * gr**1.5 / jnp.sqrt(_f(radius_m) * _f(scale_height_m)) * nondimensional_average_heat_flux(z, u)


def heat_load_planet_factor(
    chapman_K: ArrayLike,
    rho0_kg_m3: ArrayLike,
    surface_radius_m: ArrayLike,
    scale_height_m: ArrayLike,
    surface_gravity_mps2: ArrayLike,
) -> Array:
    """Planet factor of the heat load, (K/2) (H / (g0^2 rho0^2 r0))^(1/4) (§2.3).

    It is the heat-flux planet factor times (1/2) sqrt(H/g0): the change of variable
    dt = -sqrt(H/g) du / (2 Z u^(3/2)) of §2.3 (which holds for any flight-path angle:
    the cos(gamma) of du/dtheta and dtheta/dt cancel). Units W s m^-1/2 kg^-1/2.
    """
    return 0.5 * _f(chapman_K) * (
        _f(scale_height_m) / (_f(surface_gravity_mps2) ** 2 * _f(rho0_kg_m3) ** 2 * _f(surface_radius_m))
    ) ** 0.25


def heat_load_J_m2(
    qbar_load: ArrayLike, planet_factor: ArrayLike, vehicle_factor: ArrayLike, shape_factor: ArrayLike = 1.0
) -> Array:
    """Heat absorbed per unit area, Q/A = c [planet] [vehicle] Qbar, J/m^2 (§2.3).

    Args:
        qbar_load: Qbar = int du / sqrt(Z) (:func:`edla_jax.entry_theory.glide_heat_load_bar`,
            :func:`edla_jax.entry_theory.ballistic_heat_load_bar`).
        planet_factor: :func:`heat_load_planet_factor`. vehicle_factor: :func:`heat_vehicle_factor`.
        shape_factor: c = (1/A) int (q/q_s) dA (1: the stagnation-point heat load; ~0.5
            averaged over a hemisphere). Multiply by the wetted area A for the total, J.
    """
    return _f(shape_factor) * _f(planet_factor) * _f(vehicle_factor) * _f(qbar_load)
