"""The forces and loads at one state: where the vehicle, its controls and the environment meet (§1.3.3).

:func:`flight_condition` is the one place where the environment (atmosphere, planet),
the vehicle and the controls meet: it returns the specific force that drives the
equations of motion and every derived load (heat rate, dynamic pressure, load factor,
Mach number) at one state, so the integration, the saved trajectory and the peaks all
use the same numbers.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ..dynamics import MASS, H, SpecificForce, V
from ..models import AbstractAtmosphere, Planet, Vehicle, dynamic_pressure_Pa, load_factor_g, mach_number
from .controls import ControlSchedules

__all__ = ["FlightCondition", "flight_condition"]


class FlightCondition(eqx.Module):
    """Derived quantities at one state (SI; the suffix is the unit)."""

    alpha_rad: Array
    sigma_rad: Array
    density_kg_m3: Array
    mach: Array
    lift_N: Array
    drag_N: Array
    dynamic_pressure_Pa: Array
    heat_rate_W_m2: Array
    load_factor_g: Array


def flight_condition(
    t_s: ArrayLike,
    state: Array,
    vehicle: Vehicle,
    controls: ControlSchedules,
    atmosphere: AbstractAtmosphere,
    planet: Planet,
) -> tuple[SpecificForce, FlightCondition]:
    """Specific force (for the equations of motion) and derived loads at one state.

    Lift and drag are ``0.5 rho v^2 S C_{L,D}(alpha, M)`` with the relative speed (the
    atmosphere rotates with the planet, DESIGN.md); the load factor is
    ``sqrt(L^2 + D^2) / (m g0)`` (aerodynamic only, as §2.3 defines it).

    Args:
        t_s: time, s. state: the 7-element state of :mod:`edla_jax.dynamics`.
    """
    alpha, sigma = controls(t_s, state, planet)
    h, v, m = state[H], state[V], state[MASS]
    air = atmosphere(h)
    q_dyn = dynamic_pressure_Pa(air.density_kg_m3, v)
    mach = mach_number(v, air.speed_of_sound_mps)
    cl, cd = vehicle.aero(alpha, mach)
    lift = q_dyn * vehicle.reference_area_m2 * cl
    drag = q_dyn * vehicle.reference_area_m2 * cd
    engine = vehicle.propulsion
    thrust, eps = engine.thrust_N, engine.thrust_angle_rad
    force = SpecificForce(
        tangential_mps2=(thrust * jnp.cos(eps) - drag) / m,
        normal_mps2=(thrust * jnp.sin(eps) + lift) / m,
        bank_rad=sigma,
        mass_rate_kg_s=engine.mass_rate_kg_s(),
    )
    radius = planet.radius_m + h
    heat_rate = vehicle.heating(air.density_kg_m3, v, alpha, planet.circular_speed_mps(radius))
    condition = FlightCondition(
        alpha_rad=alpha,
        sigma_rad=sigma,
        density_kg_m3=air.density_kg_m3,
        mach=mach,
        lift_N=lift,
        drag_N=drag,
        dynamic_pressure_Pa=q_dyn,
        heat_rate_W_m2=heat_rate,
        load_factor_g=load_factor_g(lift, drag, m),
    )
    return force, condition

