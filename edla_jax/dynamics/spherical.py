"""Equations of motion of a point mass over a spherical, rotating planet (lecture notes §1.3–1.4).

Every model is a pure function with the same signature::

    f(state, force, planet) -> d(state)/dt

where ``state = [h_m, lon_rad, lat_rad, v_mps, gamma_rad, psi_rad, m_kg]`` (``v`` relative
to the rotating planet, ``gamma`` positive up, ``psi`` from North, positive towards East)
and ``force`` holds the aerodynamic and propulsive forces per unit mass in the wind frame
(:class:`SpecificForce`). Gravity and the apparent forces are added here.

Mass-rate terms. §1.3.2 applies ``d(m v)/dt = f`` to a vehicle whose mass changes, which
adds ``-(dm/dt / m)(...)`` terms to ``dv/dt``, ``dgamma/dt`` and ``dpsi/dt``. That is wrong
for a rocket: thrust defined as in §3.2 (``T = mdot g0 Isp``) already carries the momentum
of the exhaust, and the propellant leaves with the vehicle's own velocity, so Newton's
law for the vehicle is ``m dv/dt = f`` — as Eq. 3.1 of chapter 3 writes it. All models here
implement ``m dv/dt = f``; the mass equation is just ``dm/dt = force.mass_rate_kg_s``.

Bank sign (§1.3.3): the normal force ``f_n`` lies in the vehicle's symmetry plane, rotated
by ``sigma`` from the vertical plane containing r and v; ``v dpsi/dt`` contains
``-f_n sin(sigma) / cos(gamma)``, so ``sigma > 0`` turns the heading towards smaller psi.

The angles' sines and cosines are :func:`edla_jax.dynamics.sincos.sin_cos`'s (to 1.2e-16
of the C library's), which XLA vectorises on a CPU where it calls the C library once per
element for ``jnp.sin``.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from ..models import Planet
from .sincos import sin_cos
from .state import STATE_SIZE, EquationsOfMotion, SpecificForce


def rotating(state: Array, force: SpecificForce, planet: Planet) -> Array:
    """General model: spherical rotating planet, thrust, bank, variable mass (§1.3.4).

    The equations of §1.3.4 with ``m dv/dt = f`` (see the module docstring)::

        dv/dt   = f_t - g sin(gamma) + w^2 r cos(phi) (cos(phi) sin(gamma) - cos(gamma) cos(psi) sin(phi))
        v dgamma/dt = f_n cos(sigma) - (g - v^2/r) cos(gamma) + 2 w v cos(phi) sin(psi)
                    + w^2 r cos(phi) (cos(gamma) cos(phi) + cos(psi) sin(gamma) sin(phi))
        v dpsi/dt = -f_n sin(sigma)/cos(gamma) + (v^2/r) cos(gamma) sin(psi) tan(phi)
                    + w^2 r cos(phi) sin(phi) sin(psi)/cos(gamma)
                    + 2 w v (sin(phi) - cos(phi) cos(psi) tan(gamma))
        dr/dt = v sin(gamma);  dlambda/dt = v cos(gamma) sin(psi)/(r cos(phi));
        dphi/dt = v cos(gamma) cos(psi)/r

    With J2 (:meth:`Planet.gravity_components_mps2`), ``g`` is the inward radial gravity
    and its northward part ``g_N`` adds ``g_N cos(gamma) cos(psi)`` to dv/dt,
    ``-g_N sin(gamma) cos(psi)`` to v dgamma/dt and ``-g_N sin(psi)/cos(gamma)`` to
    v dpsi/dt (its components on the velocity axes); J2 = 0 leaves the equations exact.

    Args:
        state: ``[h_m, lon_rad, lat_rad, v_mps, gamma_rad, psi_rad, m_kg]``.
        force: specific aerodynamic + thrust force, wind axes.
        planet: radius (m), mu (m^3/s^2), rotation rate (rad/s).

    Returns:
        d(state)/dt in the same units per second.

    Singular at the poles (cos(phi) = 0), vertical flight (cos(gamma) = 0) and v = 0,
    as the spherical coordinates are.
    """
    h, _, lat, v, gamma, psi, _ = (state[i] for i in range(STATE_SIZE))
    w = planet.omega_rad_s
    r = planet.radius_m + h
    g, g_north = planet.gravity_components_mps2(r, lat)
    sg, cg = sin_cos(gamma)
    sp, cp = sin_cos(psi)
    sl, cl = sin_cos(lat)
    fn = force.normal_mps2
    s_bank, c_bank = sin_cos(force.bank_rad)
    side = force.side_given(s_bank)
    if planet.j2 != 0.0:
        side = side + g_north * sp

    v_dot = force.tangential_mps2 - g * sg + w**2 * r * cl * (cl * sg - cg * cp * sl)
    gamma_dot = (
        fn * c_bank
        - (g - v**2 / r) * cg
        + 2.0 * w * v * cl * sp
        + w**2 * r * cl * (cg * cl + cp * sg * sl)
    ) / v
    if planet.j2 != 0.0:
        v_dot = v_dot + g_north * cg * cp
        gamma_dot = gamma_dot - g_north * sg * cp / v
    psi_dot = (
        -side / cg
        + v**2 / r * cg * sp * sl / cl
        + w**2 * r * cl * sl * sp / cg
        + 2.0 * w * v * (sl - cl * cp * sg / cg)
    ) / v
    return jnp.stack(
        [
            v * sg,
            v * cg * sp / (r * cl),
            v * cg * cp / r,
            v_dot,
            gamma_dot,
            psi_dot,
            force.mass_rate_kg_s,
        ]
    )


def free_flight(state: Array, force: SpecificForce, planet: Planet) -> Array:
    """Free flight (§1.4.1): the general model with no thrust and constant mass.

    ``force.tangential_mps2`` and ``force.normal_mps2`` are read as ``-D/m`` and ``L/m``;
    a mass rate is ignored (dm/dt = 0). Useful to state the assumption in a config: with
    ``T = 0`` it is identical to :func:`rotating`.
    """
    unpowered = SpecificForce(
        force.tangential_mps2, force.normal_mps2, force.bank_rad, jnp.zeros_like(force.mass_rate_kg_s),
        force.lateral_mps2,
    )
    return rotating(state, unpowered, planet)


def nonrotating(state: Array, force: SpecificForce, planet: Planet) -> Array:
    """Spherical, non-rotating planet (§1.4.4), kept three-dimensional.

    The general model with omega = 0: the Coriolis and transport terms vanish. The notes
    write it for a great-circle plane; here the heading and bank terms are kept, so
    banked, out-of-plane flight (the Shuttle crossrange problem) is covered too.
    """
    h, _, lat, v, gamma, psi, _ = (state[i] for i in range(STATE_SIZE))
    r = planet.radius_m + h
    g, g_north = planet.gravity_components_mps2(r, lat)
    sg, cg = sin_cos(gamma)
    sp, cp = sin_cos(psi)
    sl, cl = sin_cos(lat)
    fn = force.normal_mps2
    s_bank, c_bank = sin_cos(force.bank_rad)
    v_dot = force.tangential_mps2 - g * sg
    v_gamma_dot = fn * c_bank - (g - v**2 / r) * cg
    side = force.side_given(s_bank)
    if planet.j2 != 0.0:
        v_dot, v_gamma_dot, side = v_dot + g_north * cg * cp, v_gamma_dot - g_north * sg * cp, side + g_north * sp
    return jnp.stack(
        [
            v * sg,
            v * cg * sp / (r * cl),
            v * cg * cp / r,
            v_dot,
            v_gamma_dot / v,
            (-side / cg + v**2 / r * cg * sp * sl / cl) / v,
            force.mass_rate_kg_s,
        ]
    )


def equatorial(state: Array, force: SpecificForce, planet: Planet) -> Array:
    """Motion in the equatorial plane of a rotating planet (§1.4.2).

    phi = 0 and psi = pi/2 are held (their rates are zero); the eastward motion is
    the longitude. The normal force enters through ``f_n cos(sigma)``: its in-plane
    (vertical) part, the lateral part being dropped — with sigma = 0, as the notes
    assume, this is exactly §1.4.2 with m dv/dt = f::

        dv/dt = f_t - g sin(gamma) + w^2 r sin(gamma)
        v dgamma/dt = f_n cos(sigma) - (g - v^2/r) cos(gamma) + 2 w v + w^2 r cos(gamma)
    """
    h, _, _, v, gamma, _, _ = (state[i] for i in range(STATE_SIZE))
    w = planet.omega_rad_s
    r = planet.radius_m + h
    g = planet.gravity_components_mps2(r, jnp.zeros_like(r))[0]
    sg, cg = sin_cos(gamma)
    zero = jnp.zeros_like(h)
    return jnp.stack(
        [
            v * sg,
            v * cg / r,
            zero,
            force.tangential_mps2 - g * sg + w**2 * r * sg,
            (force.normal_mps2 * sin_cos(force.bank_rad)[1] - (g - v**2 / r) * cg + 2.0 * w * v + w**2 * r * cg) / v,
            zero,
            force.mass_rate_kg_s,
        ]
    )


def flat(state: Array, force: SpecificForce, planet: Planet) -> Array:
    """Flat, non-rotating planet (§1.4.5), for low speed and low altitude.

    All apparent forces and v^2/r are dropped. The planar position (x East, y North,
    from the initial point) is carried in the longitude and latitude slots as
    ``lon = lon0 + x / r0`` and ``lat = lat0 + y / r0``, so every model shares one state
    layout; gravity keeps
    its inverse-square variation with altitude, g = g0 (r0/(r0+h))^2::

        dv/dt = f_t - g sin(gamma);  v dgamma/dt = f_n cos(sigma) - g cos(gamma)
        v dpsi/dt = -f_n sin(sigma)/cos(gamma);  dx/dt = v cos(gamma) sin(psi);
        dy/dt = v cos(gamma) cos(psi)
    """
    h, _, _, v, gamma, psi, _ = (state[i] for i in range(STATE_SIZE))
    r0 = planet.radius_m
    g = planet.gravity_mps2(r0 + h)
    sg, cg = sin_cos(gamma)
    sp, cp = sin_cos(psi)
    fn = force.normal_mps2
    s_bank, c_bank = sin_cos(force.bank_rad)
    return jnp.stack(
        [
            v * sg,
            v * cg * sp / r0,
            v * cg * cp / r0,
            force.tangential_mps2 - g * sg,
            (fn * c_bank - g * cg) / v,
            -force.side_given(s_bank) / (cg * v),
            force.mass_rate_kg_s,
        ]
    )


#: The equations of motion by name (the ``[dynamics] model`` of a config).
DYNAMICS_MODELS: dict[str, EquationsOfMotion] = {
    "rotating": rotating,
    "free_flight": free_flight,
    "nonrotating": nonrotating,
    "equatorial": equatorial,
    "flat": flat,
}
