"""Mechanical loads and flow quantities along a trajectory (lecture notes §2.3).

Pure functions of arrays of any (broadcastable) shape, SI units in and out; the load
factor is in multiples of standard gravity g0 = 9.80665 m/s^2 (DESIGN.md "Conventions").
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from .constants import G0_STANDARD_MPS2

__all__ = ["dynamic_pressure_Pa", "load_factor_g", "mach_number"]


def dynamic_pressure_Pa(density_kg_m3: ArrayLike, speed_mps: ArrayLike) -> Array:
    """Dynamic pressure q = rho v^2 / 2, Pa (§2.3, "Dynamic pressure").

    Args:
        density_kg_m3: free-stream density, kg/m^3.
        speed_mps: speed relative to the atmosphere, m/s.
    """
    return 0.5 * jnp.asarray(density_kg_m3, dtype=float) * jnp.asarray(speed_mps, dtype=float) ** 2


def load_factor_g(lift_N: ArrayLike, drag_N: ArrayLike, mass_kg: ArrayLike) -> Array:
    """Aerodynamic load factor n = sqrt(L^2 + D^2) / (m g0), in g (§2.3, "Load factor").

    The load sensed by the crew/structure from the aerodynamic force, in multiples of
    standard gravity g0 = 9.80665 m/s^2 (not the planet's surface gravity, so limits in
    g mean the same on every planet). The square root is "safe": at L = D = 0 (vacuum)
    the value is 0 and its gradient is 0, not NaN.

    Args:
        lift_N: lift force, N.
        drag_N: drag force, N.
        mass_kg: vehicle mass, kg.
    """
    lift = jnp.asarray(lift_N, dtype=float)
    drag = jnp.asarray(drag_N, dtype=float)
    squared = lift**2 + drag**2
    positive = squared > 0
    magnitude = jnp.where(positive, jnp.sqrt(jnp.where(positive, squared, 1.0)), 0.0)
    return magnitude / (jnp.asarray(mass_kg, dtype=float) * G0_STANDARD_MPS2)


def mach_number(speed_mps: ArrayLike, speed_of_sound_mps: ArrayLike) -> Array:
    """Mach number M = v / a, dimensionless.

    Args:
        speed_mps: speed relative to the atmosphere, m/s.
        speed_of_sound_mps: local speed of sound a = sqrt(gamma R T), m/s (> 0).
    """
    return jnp.asarray(speed_mps, dtype=float) / jnp.asarray(speed_of_sound_mps, dtype=float)

