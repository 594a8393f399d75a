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

from ..dynamics import GAMMA, LAT, MASS, PSI, H, SpecificForce, V, sin_cos
from ..models import AbstractAtmosphere, AbstractWind, Planet, Vehicle, dynamic_pressure_Pa, load_factor_g, mach_number
from ..models.heating import safe_sqrt
from .controls import ControlSchedules

__all__ = ["FlightCondition", "flight_condition"]


class FlightCondition(eqx.Module):
    """Derived quantities at one state (SI; the suffix is the unit). ``airspeed_mps`` is
    the speed relative to the air (the state's speed where no wind blows); the dynamic
    pressure, Mach number, forces and heat rate are the air-relative ones."""

    airspeed_mps: Array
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
    wind: AbstractWind | None = None,
    added_drag_area_m2: ArrayLike | None = None,
) -> tuple[SpecificForce, FlightCondition]:
    """Specific force (for the equations of motion) and derived loads at one state.

    Lift and drag are ``0.5 rho v^2 S C_{L,D}(alpha, M)`` with the speed relative to the
    air (the atmosphere rotates with the planet, DESIGN.md, and a ``wind`` blows on top of
    that); the load factor is ``sqrt(L^2 + D^2) / (m g0)`` (aerodynamic only, as §2.3
    defines it).

    In a wind the air-relative velocity ``v_air = v - w`` differs from the state's
    planet-relative one: drag acts along ``-v_air``, and lift is normal to ``v_air``,
    rotated by the bank from the vertical plane that contains ``v_air``. The force is then
    resolved on the state's velocity axes: along ``v`` (``tangential_mps2``), normal to it
    in its vertical plane (``normal_mps2`` with zero bank) and horizontal
    (``lateral_mps2``), which is what the equations of motion take.

    Args:
        t_s: time, s. state: the 7-element state of :mod:`edla_jax.dynamics`.
        wind: the wind field (None: still air).
        added_drag_area_m2: a drag area C_D S added to the vehicle's (open parachutes),
            m^2; its drag acts along ``-v_air`` with the vehicle's.
    """
    alpha, sigma = controls(t_s, state, planet)
    h, v, m = state[H], state[V], state[MASS]
    # Over an oblate planet the atmosphere and the winds are layered above the ellipsoid.
    air_altitude = planet.surface_altitude_m(h, state[LAT])
    air = atmosphere(air_altitude)
    if wind is None:
        airspeed = v
    else:
        axes = _velocity_axes(state[GAMMA], state[PSI])
        east, north = wind(air_altitude)
        v_air = v * axes[0] - jnp.stack([east, north, jnp.zeros_like(east)])
        airspeed = safe_sqrt(jnp.sum(v_air * v_air))
    q_dyn = dynamic_pressure_Pa(air.density_kg_m3, airspeed)
    mach = mach_number(airspeed, air.speed_of_sound_mps)
    cl, cd = vehicle.aero(alpha, mach)
    lift = q_dyn * vehicle.reference_area_m2 * cl
    drag = q_dyn * vehicle.reference_area_m2 * cd
    if added_drag_area_m2 is not None:
        drag = drag + q_dyn * added_drag_area_m2
    engine = vehicle.propulsion
    thrust, eps = engine.thrust_N, engine.thrust_angle_rad
    axial, normal = thrust * jnp.cos(eps) - drag, thrust * jnp.sin(eps) + lift
    if wind is None:
        force = SpecificForce(
            tangential_mps2=axial / m, normal_mps2=normal / m, bank_rad=sigma, mass_rate_kg_s=engine.mass_rate_kg_s(),
        )
    else:
        force = _force_in_wind(axes, v_air, airspeed, axial / m, normal / m, sigma, engine.mass_rate_kg_s())
    radius = planet.radius_m + h
    heat_rate = vehicle.heating(air.density_kg_m3, airspeed, alpha, planet.circular_speed_mps(radius))
    condition = FlightCondition(
        airspeed_mps=jnp.asarray(airspeed, dtype=float),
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


def _velocity_axes(gamma: Array, psi: Array) -> tuple[Array, Array, Array]:
    """The unit vectors (East, North, Up) along a velocity of flight-path angle ``gamma``
    and heading ``psi``, normal to it in its vertical plane (up), and horizontal normal to
    it (positive where a positive bank turns the heading: towards smaller psi)."""
    (sg, cg), (sp, cp) = sin_cos(gamma), sin_cos(psi)
    along = jnp.stack([cg * sp, cg * cp, sg])
    up = jnp.stack([-sg * sp, -sg * cp, cg])
    side = jnp.stack([-cp, sp, jnp.zeros_like(sp)])
    return along, up, side


def _force_in_wind(axes, v_air, airspeed, axial_mps2, normal_mps2, sigma, mass_rate_kg_s) -> SpecificForce:
    """The specific force of an axial part (along ``v_air``) and a normal part (rotated by
    ``sigma`` about ``v_air`` from its vertical plane), resolved on the state's velocity
    ``axes`` (:func:`_velocity_axes` of the state)."""
    along, up, side = axes
    horizontal = safe_sqrt(v_air[0] ** 2 + v_air[1] ** 2)
    # The air-relative heading; undefined for a vertical v_air, where the state's own
    # heading stands in (the lift's direction is then a convention, as the bank's is).
    has_heading = horizontal > 1e-9 * jnp.maximum(airspeed, 1.0)
    safe_h = jnp.where(has_heading, horizontal, 1.0)
    # The state's heading's sine and cosine are in its side axis, (-cos psi, sin psi, 0).
    sin_psi = jnp.where(has_heading, v_air[0] / safe_h, side[1])
    cos_psi = jnp.where(has_heading, v_air[1] / safe_h, -side[0])
    safe_v = jnp.where(airspeed > 0.0, airspeed, 1.0)
    sin_gamma, cos_gamma = v_air[2] / safe_v, horizontal / safe_v
    unit = jnp.where(airspeed > 0.0, v_air / safe_v, along)
    up_air = jnp.stack([-sin_gamma * sin_psi, -sin_gamma * cos_psi, cos_gamma])
    side_air = jnp.stack([-cos_psi, sin_psi, jnp.zeros_like(sin_psi)])
    sin_sigma, cos_sigma = sin_cos(sigma)
    f = axial_mps2 * unit + normal_mps2 * (cos_sigma * up_air + sin_sigma * side_air)
    return SpecificForce(
        tangential_mps2=jnp.dot(f, along), normal_mps2=jnp.dot(f, up), bank_rad=jnp.zeros_like(sigma),
        mass_rate_kg_s=mass_rate_kg_s, lateral_mps2=jnp.dot(f, side),
    )
