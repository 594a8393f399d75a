"""The vehicle: mass, aerodynamics, heating and propulsion (lecture notes §1.3.3, §3.2).

A point-mass vehicle is its data; the forces it feels at a state (where the vehicle, the
controls and the environment meet) are computed in the simulation layer
(:func:`edla_jax.simulation.flight_condition`).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ._fields import as_float_array, real_field
from .aero import AbstractAero
from .constants import G0_STANDARD_MPS2
from .heating import AbstractHeating


class Propulsion(eqx.Module):
    """A rocket engine of constant thrust (§1.3.3, §3.2).

    Attributes:
        thrust_N: thrust magnitude T, N (0: unpowered).
        isp_s: specific impulse, s; the mass flow is T / (g0 Isp) with the standard
            g0 = 9.80665 m/s^2 (the definition of Isp, on any planet).
        thrust_angle_rad: thrust angle epsilon between thrust and velocity, in the
            symmetry plane, rad.
    """

    thrust_N: Array = real_field(0.0)
    isp_s: Array = real_field(300.0)
    thrust_angle_rad: Array = real_field(0.0)

    def mass_rate_kg_s(self) -> Array:
        """dm/dt = -T / (g0 Isp), kg/s."""
        return -self.thrust_N / (G0_STANDARD_MPS2 * self.isp_s)


class Vehicle(eqx.Module):
    """A point-mass vehicle.

    Attributes:
        mass_kg: mass at the start, kg (the initial state's mass defaults to it).
        reference_area_m2: aerodynamic reference area S, m^2.
        aero: lift and drag coefficients as functions of (alpha, Mach).
        heating: stagnation-point heat-rate model (holds the nose radius).
        propulsion: engine; zero thrust by default.
    """

    mass_kg: Array
    reference_area_m2: Array
    aero: AbstractAero
    heating: AbstractHeating
    propulsion: Propulsion

    def __init__(
        self,
        mass_kg: ArrayLike,
        reference_area_m2: ArrayLike,
        aero: AbstractAero,
        heating: AbstractHeating,
        propulsion: Propulsion | None = None,
    ):
        self.mass_kg = as_float_array(mass_kg)
        self.reference_area_m2 = as_float_array(reference_area_m2)
        self.aero = aero
        self.heating = heating
        self.propulsion = Propulsion() if propulsion is None else propulsion
