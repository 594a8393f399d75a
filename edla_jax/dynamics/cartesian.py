"""The equations of motion in planet-fixed Cartesian coordinates (§1.3.2), for batches.

The spherical state of :mod:`edla_jax.dynamics` (``h, lon, lat, v, gamma, psi``) needs
eight sines and cosines per evaluation of the vector field; on a CPU a float64 sine costs
about ten multiply-adds, and a Monte Carlo batch spends most of its time there. The same
point-mass motion written in vectors in the planet-fixed (rotating) frame needs none::

    dr/dt = w
    dw/dt = f_t w/|w| + f_n (cos(sigma) n + sin(sigma) s) - mu r/|r|^3
            - 2 Omega x w - Omega x (Omega x r)

with ``Omega = (0, 0, omega)``, ``n`` the unit normal to ``w`` in the vertical plane
(pointing up) and ``s = r x w / |r x w|`` the unit vector to the left of the velocity
(the side a positive bank turns to: ``v dpsi/dt`` contains ``-f_n sin(sigma)/cos(gamma)``,
and from North, positive psi is East). With ``u = r/|r|`` and ``w^ = w/|w|``,
``|u x w^| = cos(gamma)``, ``u . w^ = sin(gamma)`` and ``n = (u - sin(gamma) w^)/cos(gamma)``.
Only square roots and divisions remain; the bank angle's sine and cosine are the two
transcendental functions left. The tests check the spherical
equations against an independent vector integration, and this module's against the
adaptive :func:`edla_jax.simulation.simulate`.

The integrated state is ``[x, y, z, w_x, w_y, w_z, m, Q, lon]`` (m, m/s, kg, J/m^2, rad):
position and velocity relative to the planet, mass, heat load, and the longitude
integrated as ``dlon/dt = (x w_y - y w_x)/(x^2 + y^2)`` only to pick the branch of
``atan2(y, x)`` (so the longitude is continuous through +-180 deg and over several
revolutions, as the spherical state's is).

Valid for the ``rotating``, ``nonrotating`` (omega = 0) and ``free_flight`` (no mass
rate) models of :data:`edla_jax.dynamics.DYNAMICS_MODELS`; singular, like the spherical form,
in vertical flight (cos(gamma) = 0) and at v = 0.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from ..models import Planet
from .frames import lvlh_components
from .sincos import sin_cos
from .state import MASS, STATE_SIZE, SpecificForce

__all__ = [
    "CARTESIAN_MODELS",
    "LON_INDEX",
    "Q_INDEX",
    "altitude_speed",
    "cartesian_vector_field",
    "from_spherical",
    "heading_rad",
    "pseudo_spherical",
    "to_spherical",
]

#: Models whose equations this module reproduces (``nonrotating`` with omega = 0,
#: ``free_flight`` without the mass rate).
CARTESIAN_MODELS = ("rotating", "nonrotating", "free_flight")
Q_INDEX = 7
LON_INDEX = 8


def from_spherical(state: Array, heat_load_J_m2: Array, planet: Planet) -> Array:
    """``[h, lon, lat, v, gamma, psi, m]`` and the heat load -> the integrated Cartesian state."""
    h, lon, lat, v, gamma, psi, m = (state[i] for i in range(STATE_SIZE))
    r = planet.radius_m + h
    cl, sl, co, so = jnp.cos(lat), jnp.sin(lat), jnp.cos(lon), jnp.sin(lon)
    up = (cl * co, cl * so, sl)
    east = (-so, co, jnp.zeros_like(co))
    north = (-sl * co, -sl * so, cl)
    v_up, v_e, v_n = lvlh_components(v, gamma, psi)
    pos = [r * up[i] for i in range(3)]
    vel = [v_up * up[i] + v_e * east[i] + v_n * north[i] for i in range(3)]
    return jnp.stack(pos + vel + [m, heat_load_J_m2, lon])


def _nearest_branch(angle: Array, reference: Array) -> Array:
    """``angle + 2 pi k`` closest to ``reference``."""
    return angle + 2.0 * jnp.pi * jnp.round((reference - angle) / (2.0 * jnp.pi))


def _local_velocity(y: Array):
    """(v_up, v_east, v_north, r, rho_xy, cos(lon), sin(lon), cos(lat), sin(lat)) of the state."""
    x, yy, z, wx, wy, wz = (y[i] for i in range(6))
    rho_xy = jnp.sqrt(x * x + yy * yy)
    r = jnp.sqrt(rho_xy * rho_xy + z * z)
    co, so = x / rho_xy, yy / rho_xy
    cl, sl = rho_xy / r, z / r
    v_up = (x * wx + yy * wy + z * wz) / r
    v_e = -so * wx + co * wy
    v_n = -sl * co * wx - sl * so * wy + cl * wz
    return v_up, v_e, v_n, r, rho_xy


def heading_rad(y: Array, reference_rad: Array) -> Array:
    """Heading (from North, positive East) of the Cartesian state, on the branch nearest
    ``reference_rad``: called once per step with the previous step's heading, it keeps
    the heading continuous, as the spherical state's is (the heading changes by far
    less than half a turn in one step, except exactly at vertical flight)."""
    _, v_e, v_n, _, _ = _local_velocity(y)
    return _nearest_branch(jnp.arctan2(v_e, v_n), reference_rad)


def to_spherical(y: Array, planet: Planet, heading_reference_rad: Array) -> Array:
    """The Cartesian state -> ``[h, lon, lat, v, gamma, psi, m, Q]``.

    The longitude takes the branch of ``atan2`` nearest the integrated one, the heading
    the branch nearest ``heading_reference_rad`` (see :func:`heading_rad`).
    """
    v_up, v_e, v_n, r, rho_xy = _local_velocity(y)
    lon = _nearest_branch(jnp.arctan2(y[1], y[0]), y[LON_INDEX])
    lat = jnp.arctan2(y[2], rho_xy)
    v = jnp.sqrt(y[3] * y[3] + y[4] * y[4] + y[5] * y[5])
    # atan2 rather than frames' arcsin(v_up / v): an entry ends nearly vertical, where
    # arcsin loses half its digits.
    gamma = jnp.arctan2(v_up, jnp.sqrt(v_e * v_e + v_n * v_n))
    psi = _nearest_branch(jnp.arctan2(v_e, v_n), heading_reference_rad)
    return jnp.stack([r - planet.radius_m, lon, lat, v, gamma, psi, y[MASS], y[Q_INDEX]])


def altitude_speed(y: Array, planet: Planet) -> tuple[Array, Array]:
    """Altitude (m) and speed relative to the planet (m/s) of the Cartesian state."""
    return (
        jnp.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]) - planet.radius_m,
        jnp.sqrt(y[3] * y[3] + y[4] * y[4] + y[5] * y[5]),
    )


def pseudo_spherical(h: Array, v: Array, m: Array) -> Array:
    """A 7-element spherical state carrying only what the vehicle, atmosphere and control
    models read (altitude, speed, mass): angles zero. What :func:`edla_jax.simulation.flight_condition`
    is given by the Cartesian integrator."""
    zero = jnp.zeros_like(h)
    return jnp.stack([h, zero, zero, v, zero, zero, m])


def cartesian_vector_field(y: Array, h: Array, v: Array, force: SpecificForce, planet: Planet, model: str) -> Array:
    """d/dt of ``[x, y, z, w_x, w_y, w_z, m, lon]`` (the heat load's rate is the caller's).

    Args:
        y: the Cartesian state; h, v: its altitude (m) and speed (m/s), already computed.
        force: the specific force in wind axes (:class:`edla_jax.dynamics.SpecificForce`).
        planet: radius, mu and rotation rate (ignored for ``"nonrotating"``).
        model: one of :data:`CARTESIAN_MODELS` (static).
    """
    x, yy, z, wx, wy, wz = (y[i] for i in range(6))
    rn = planet.radius_m + h
    inv_rv = 1.0 / (rn * v)
    # c = u x w^ (left of the velocity, length cos(gamma)); sin(gamma) = u . w^.
    cx, cy, cz = (yy * wz - z * wy) * inv_rv, (z * wx - x * wz) * inv_rv, (x * wy - yy * wx) * inv_rv
    sin_gamma = (x * wx + yy * wy + z * wz) * inv_rv
    cos_gamma = jnp.sqrt(cx * cx + cy * cy + cz * cz)
    fn = force.normal_mps2 / jnp.where(cos_gamma > 0.0, cos_gamma, 1.0)
    # sin_cos rather than jnp.sin/jnp.cos: XLA's CPU code calls the C library per element
    # for a float64 sine, where sin_cos's arithmetic vectorises.
    sin_bank, cos_bank = sin_cos(force.bank_rad)
    f_vertical, f_side = fn * cos_bank, fn * sin_bank
    if force.lateral_mps2 is not None:
        f_side = f_side + force.lateral_mps2 / jnp.where(cos_gamma > 0.0, cos_gamma, 1.0)
    # a = k_r r + k_w w + f_side c + apparent forces:
    # f_n cos(sigma) n = f_vertical (r/|r| - sin(gamma) w/|w|).
    k_r = f_vertical / rn - planet.mu_m3_s2 / (rn * rn * rn)
    k_w = (force.tangential_mps2 - f_vertical * sin_gamma) / v
    ax = k_r * x + k_w * wx + f_side * cx
    ay = k_r * yy + k_w * wy + f_side * cy
    az = k_r * z + k_w * wz + f_side * cz
    if planet.j2 != 0.0:
        # -(3/2) J2 mu a^2 / r^5 (x (1 - 5 z^2/r^2), y (1 - 5 z^2/r^2), z (3 - 5 z^2/r^2)).
        j2_k = -1.5 * planet.j2 * planet.mu_m3_s2 * planet.radius_m**2 / rn**5
        z2 = 5.0 * z * z / (rn * rn)
        ax, ay, az = ax + j2_k * x * (1.0 - z2), ay + j2_k * yy * (1.0 - z2), az + j2_k * z * (3.0 - z2)
    if model != "nonrotating":
        # -2 Omega x w - Omega x (Omega x r), Omega = (0, 0, omega).
        om = planet.omega_rad_s
        ax = ax + 2.0 * om * wy + om * om * x
        ay = ay - 2.0 * om * wx + om * om * yy
    mass_rate = jnp.zeros_like(h) if model == "free_flight" else force.mass_rate_kg_s + jnp.zeros_like(h)
    lon_rate = (x * wy - yy * wx) / (x * x + yy * yy)
    return jnp.stack([wx, wy, wz, ax, ay, az, mass_rate, lon_rate])

