"""Rocket performance in closed form (lecture notes §3.2 and §3.4).

Free-space rocket flight: Tsiolkovsky's equation in both directions, the mass parameters of
§3.2.2 (payload ratio λ, structural efficiency ε, propellant ratio φ, mass ratio Λ) and their
identities, the ideal velocity increment of Fig. 3.2, the engine parameters of §3.2.3
(specific thrust, thrust-to-weight ratio), burnout time and burnout range in vacuum (§3.2.4),
and the inertial acceleration of §3.4 with the time t_ω at which it diverges. Table 3.1's
propellant combinations are named presets (:data:`PROPELLANTS`).

Every function is pure ``jax.numpy``: it accepts scalars or arrays (broadcast together) and
is differentiable. Masses in kg, speeds in m/s, times in s, specific impulse in s; g0 is the
standard gravity of the specific impulse (``T = mdot g0 Isp``), not a planet's gravity.

OCR notes. §3.2.4's burnout-range formula reads, once ungarbled,
``Δs_b = (g0 Isp^2/(T/W)_0) [1 - (log Λ + 1)/Λ]``: the integral of
``v(t) = g0 Isp log(m0/(m0 - mdot t))`` from 0 to t_b (checked in tests/test_rocket.py
against a numerical quadrature of v(t)). §3.4's inertial acceleration is
``T/m = g0 (T/W)_0 / (1 - ((T/W)_0/Isp) t)``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from ..models.constants import G0_STANDARD_MPS2

__all__ = [
    "PROPELLANTS",
    "MassParameters",
    "Propellant",
    "burnout_range_m",
    "burnout_time_s",
    "tsiolkovsky_delta_v_mps",
    "divergence_time_s",
    "exhaust_velocity_mps",
    "ideal_velocity_increment_mps",
    "inertial_acceleration_mps2",
    "mass_parameters",
    "mass_ratio_from_ratios",
    "propellant_mass_kg",
    "propellant_ratio_from_ratios",
    "specific_thrust",
    "thrust_to_weight",
    "vacuum_speed_mps",
]


class Propellant(NamedTuple):
    """One row of Table 3.1: a propellant/oxidiser pair and its attainable Isp."""

    fuel: str
    oxidiser: str
    reaction: str
    isp_s: float


# Table 3.1 of the notes (attainable specific impulse, s). Keys are the preset names a
# config may use for ``isp_s``-bearing tables (e.g. ``propellant = "lox_lh2"``).
PROPELLANTS: dict[str, Propellant] = {
    "lox_lh2": Propellant("hydrogen", "oxygen", "H2 + O2", 454.0),
    "lf2_lh2": Propellant("hydrogen", "fluorine", "H2 + F2", 475.0),
    "h2o2_hydrazine": Propellant(
        "hydrazine", "hydrogen peroxide", "N2H4 + H2O2", 338.0
    ),
    "lox_rp1": Propellant(
        "RP-1 (kerosene, about C10H18)", "oxygen", "RP-1 + O2", 351.0
    ),
}


def exhaust_velocity_mps(isp_s: ArrayLike, g0_mps2: float = G0_STANDARD_MPS2) -> Array:
    """Effective exhaust velocity c = g0 Isp, m/s (§3.2)."""
    return g0_mps2 * jnp.asarray(isp_s, float)


def tsiolkovsky_delta_v_mps(
    initial_mass_kg: ArrayLike,
    final_mass_kg: ArrayLike,
    isp_s: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
) -> Array:
    """Tsiolkovsky's equation (§3.2.1): Δv = g0 Isp log(m0 / m_final), m/s."""
    return exhaust_velocity_mps(isp_s, g0_mps2) * jnp.log(
        jnp.asarray(initial_mass_kg, float) / jnp.asarray(final_mass_kg, float)
    )


def propellant_mass_kg(
    initial_mass_kg: ArrayLike,
    delta_v: ArrayLike,
    isp_s: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
) -> Array:
    """Tsiolkovsky inverted (§3.2.1): m_f = m0 (1 - exp(-Δv/(g0 Isp))), kg.

    Args:
        initial_mass_kg: m0, kg.
        delta_v: the required velocity increment, m/s.
        isp_s: specific impulse, s.
    """
    c = exhaust_velocity_mps(isp_s, g0_mps2)
    return jnp.asarray(initial_mass_kg, float) * -jnp.expm1(
        -jnp.asarray(delta_v, float) / c
    )


class MassParameters(NamedTuple):
    """The non-dimensional mass parameters of §3.2.2 of one stage.

    Attributes:
        payload_ratio: λ = m_pl / m0.
        structural_ratio: ε = m_s / (m_s + m_f) (the notes' "structural efficiency").
        propellant_ratio: φ = m_f / m0.
        mass_ratio: Λ = m0 / m_e, m_e = m_s + m_pl the empty mass.
    """

    payload_ratio: Array
    structural_ratio: Array
    propellant_ratio: Array
    mass_ratio: Array


def mass_parameters(
    propellant_kg: ArrayLike, structure_kg: ArrayLike, payload_kg: ArrayLike
) -> MassParameters:
    """λ, ε, φ, Λ from the three masses of §3.2.2 (m0 = m_f + m_s + m_pl), all in kg."""
    mf = jnp.asarray(propellant_kg, float)
    ms = jnp.asarray(structure_kg, float)
    mpl = jnp.asarray(payload_kg, float)
    m0 = mf + ms + mpl
    return MassParameters(mpl / m0, ms / (ms + mf), mf / m0, m0 / (ms + mpl))


def propellant_ratio_from_ratios(
    structural_ratio: ArrayLike, payload_ratio: ArrayLike
) -> Array:
    """φ = (1 - ε)(1 - λ) (§3.2.2)."""
    eps = jnp.asarray(structural_ratio, float)
    lam = jnp.asarray(payload_ratio, float)
    return (1.0 - eps) * (1.0 - lam)


def mass_ratio_from_ratios(
    structural_ratio: ArrayLike, payload_ratio: ArrayLike
) -> Array:
    """Λ = 1/(1 - φ) = 1/(ε(1 - λ) + λ) (§3.2.2)."""
    eps = jnp.asarray(structural_ratio, float)
    lam = jnp.asarray(payload_ratio, float)
    return 1.0 / (eps * (1.0 - lam) + lam)


def ideal_velocity_increment_mps(
    structural_ratio: ArrayLike,
    payload_ratio: ArrayLike,
    isp_s: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
) -> Array:
    """Ideal velocity increment Δv_id = -g0 Isp log(ε(1 - λ) + λ), m/s (§3.2.2, Fig. 3.2).

    Equal to g0 Isp log Λ: the speed gained in force-free vacuum by a single stage of
    structural ratio ε = m_s/(m_s + m_f) carrying a payload fraction λ = m_pl/m0.

    Args:
        structural_ratio: ε, in (0, 1).
        payload_ratio: λ, in [0, 1).
        isp_s: specific impulse, s.
        g0_mps2: the g0 of the specific impulse, m/s^2.
    """
    eps = jnp.asarray(structural_ratio, float)
    lam = jnp.asarray(payload_ratio, float)
    return -exhaust_velocity_mps(isp_s, g0_mps2) * jnp.log(eps * (1.0 - lam) + lam)


def specific_thrust(
    thrust_N: ArrayLike, mass_kg: ArrayLike, g0_mps2: float = G0_STANDARD_MPS2
) -> Array:
    """Specific thrust β = F/(g0 m) at the current mass (§3.2.3), dimensionless."""
    return jnp.asarray(thrust_N, float) / (g0_mps2 * jnp.asarray(mass_kg, float))


def thrust_to_weight(
    thrust_N: ArrayLike, initial_mass_kg: ArrayLike, g0_mps2: float = G0_STANDARD_MPS2
) -> Array:
    """Thrust-to-weight ratio (T/W)_0 = F/(g0 m0) at ignition (§3.2.3), dimensionless."""
    return specific_thrust(thrust_N, initial_mass_kg, g0_mps2)


def burnout_time_s(
    isp_s: ArrayLike, thrust_to_weight_0: ArrayLike, mass_ratio: ArrayLike
) -> Array:
    """Burnout time at constant thrust, t_b = (Isp/(T/W)_0)(1 - 1/Λ), s (§3.2.4)."""
    return (
        jnp.asarray(isp_s, float)
        / jnp.asarray(thrust_to_weight_0, float)
        * (1.0 - 1.0 / jnp.asarray(mass_ratio, float))
    )


def vacuum_speed_mps(
    time_s: ArrayLike,
    isp_s: ArrayLike,
    thrust_to_weight_0: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
) -> Array:
    """v(t) = -g0 Isp log(1 - ((T/W)_0/Isp) t) from rest at constant thrust (§3.2.4), m/s.

    Valid for ``0 <= t <= t_b`` (before burnout).
    """
    isp = jnp.asarray(isp_s, float)
    x = jnp.asarray(thrust_to_weight_0, float) / isp * jnp.asarray(time_s, float)
    return -g0_mps2 * isp * jnp.log1p(-x)


def burnout_range_m(
    isp_s: ArrayLike,
    thrust_to_weight_0: ArrayLike,
    mass_ratio: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
) -> Array:
    """Burnout range in vacuum from rest, Δs_b = (g0 Isp²/(T/W)_0)(1 - (log Λ + 1)/Λ), m (§3.2.4).

    The distance covered between ignition and cut-off at constant thrust, ∫_0^t_b v(t) dt.
    """
    isp = jnp.asarray(isp_s, float)
    lam = jnp.asarray(mass_ratio, float)
    return (
        g0_mps2
        * isp**2
        / jnp.asarray(thrust_to_weight_0, float)
        * (1.0 - (jnp.log(lam) + 1.0) / lam)
    )


def inertial_acceleration_mps2(
    time_s: ArrayLike,
    isp_s: ArrayLike,
    thrust_to_weight_0: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
) -> Array:
    """Inertial acceleration at constant thrust and Isp, T/m = g0 (T/W)_0 / (1 - ((T/W)_0/Isp) t), m/s² (§3.4).

    Grows hyperbolically and diverges at :func:`divergence_time_s` (a rocket made of
    propellant only burning its last mass element).
    """
    isp = jnp.asarray(isp_s, float)
    tw = jnp.asarray(thrust_to_weight_0, float)
    return g0_mps2 * tw / (1.0 - tw / isp * jnp.asarray(time_s, float))


def divergence_time_s(isp_s: ArrayLike, thrust_to_weight_0: ArrayLike) -> Array:
    """t_ω = Isp / (T/W)_0, s (§3.4): the time at which T/m would become infinite."""
    return jnp.asarray(isp_s, float) / jnp.asarray(thrust_to_weight_0, float)
