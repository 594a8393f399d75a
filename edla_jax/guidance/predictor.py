"""The onboard predictor: the rest of the flight, integrated with a fast fixed-step RK4.

A numerical predictor-corrector (Lu, "Entry Guidance: A Unified Method", JGCD 37(3),
2014, §III; the NPCG toolbox) predicts, at every guidance cycle, where the vehicle will
be when it reaches the terminal condition if it flies a candidate bank profile from the
navigated state on. The prediction uses the *onboard* model — the nominal planet,
atmosphere and vehicle, with the density and the lift-to-drag ratio rescaled by the
ratios the guidance estimates in flight — never the true (dispersed) one.

The predictor integrates the full three-degree-of-freedom equations of the problem's
dynamics model (:data:`edla_jax.dynamics.DYNAMICS_MODELS`, rotating planet included) with
classical RK4 (:func:`edla_jax.simulation.rk4_step`) at a fixed step, from the current
state until the altitude or the speed first falls through its terminal value, where the
state is interpolated linearly within the last step. The loop is a bounded
``lax.while_loop`` (static shape; forward-mode derivatives, which the corrector's Newton
step takes, go through it).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ..dynamics import DYNAMICS_MODELS, LAT, LON, MASS, H, V
from ..models import (
    AbstractAtmosphere,
    AtmosphereState,
    Planet,
    ScaledAero,
    Vehicle,
    dynamic_pressure_Pa,
    great_circle_angle_rad,
    mach_number,
    real_field,
)
from ..simulation import EntryProblem, Schedule, flight_condition, rk4_step

__all__ = ["AbstractBankControls", "OnboardModel", "ScaledDensity", "Target", "onboard_model", "predict_final_state",
           "range_error_m"]


class ScaledDensity(AbstractAtmosphere):
    """``base`` with its density multiplied by ``scale`` (the estimated density ratio)."""

    base: AbstractAtmosphere
    scale: Array = real_field(1.0)

    def __call__(self, altitude_m: ArrayLike) -> AtmosphereState:
        air = self.base(altitude_m)
        return AtmosphereState(air.temperature_K, air.pressure_Pa * self.scale, air.density_kg_m3 * self.scale,
                               air.speed_of_sound_mps)


class Target(eqx.Module):
    """Where and when the guided flight should end.

    Attributes:
        latitude_rad, longitude_rad: the target point, rad.
        altitude_m: the terminal altitude the predictor flies to, m.
        speed_mps: the terminal relative speed, m/s: with ``altitude_m`` it sets the
            terminal specific energy of the bank profile.
    """

    latitude_rad: Array = real_field()
    longitude_rad: Array = real_field()
    altitude_m: Array = real_field()
    speed_mps: Array = real_field()

    def energy_J_kg(self, planet: Planet) -> Array:
        """The terminal specific energy ``v_f^2/2 - mu/(R + h_f)``, J/kg."""
        return 0.5 * self.speed_mps**2 - planet.mu_m3_s2 / (planet.radius_m + self.altitude_m)


class OnboardModel(eqx.Module):
    """What the guidance knows of the vehicle and its environment.

    Attributes:
        planet, atmosphere, vehicle: the nominal models.
        alpha: the angle-of-attack schedule the vehicle flies (rad).
        dynamics: the equations of motion (a key of :data:`DYNAMICS_MODELS`; static).
    """

    planet: Planet
    atmosphere: AbstractAtmosphere
    vehicle: Vehicle
    alpha: Schedule
    dynamics: str = eqx.field(static=True, default="rotating")

    def alpha_rad(self, t_s: ArrayLike, state: Array) -> Array:
        """The scheduled angle of attack at ``t_s`` and ``state``, rad."""
        return self.alpha(self.alpha.independent_value(t_s, state, self.planet))

    def lift_drag_mps2(self, state: Array, t_s: ArrayLike = 0.0) -> tuple[Array, Array]:
        """(lift, drag) per unit mass the model predicts at ``state``, m/s^2."""
        air = self.atmosphere(state[H])
        cl, cd = self.vehicle.aero(self.alpha_rad(t_s, state), mach_number(state[V], air.speed_of_sound_mps))
        q_area = dynamic_pressure_Pa(air.density_kg_m3, state[V]) * self.vehicle.reference_area_m2 / state[MASS]
        return q_area * cl, q_area * cd

    def rescaled(self, density_ratio: ArrayLike, lift_drag_ratio: ArrayLike) -> OnboardModel:
        """The model with the density and the lift coefficient rescaled by the estimated ratios."""
        vehicle = eqx.tree_at(lambda v: v.aero, self.vehicle, ScaledAero(self.vehicle.aero, lift_drag_ratio, 1.0))
        return OnboardModel(self.planet, ScaledDensity(self.atmosphere, density_ratio), vehicle, self.alpha, self.dynamics)


class AbstractBankControls(eqx.Module):
    """Controls of a guided or predicted flight: the angle-of-attack schedule and a bank
    angle given by the subclass's :meth:`bank_rad` (the ``(t, state, planet) -> (alpha,
    sigma)`` interface of :func:`edla_jax.simulation.flight_condition`)."""

    alpha: eqx.AbstractVar[Schedule]

    @abc.abstractmethod
    def bank_rad(self, t_s, state: Array, planet: Planet) -> Array:
        """The bank angle at ``t_s`` and ``state``, rad."""
        raise NotImplementedError

    def __call__(self, t_s, state, planet):
        return self.alpha(self.alpha.independent_value(t_s, state, planet)), self.bank_rad(t_s, state, planet)


def onboard_model(problem: EntryProblem) -> OnboardModel:
    """The onboard model of a (nominal) problem: its planet, atmosphere, vehicle, angle
    of attack schedule and equations of motion."""
    return OnboardModel(problem.planet, problem.atmosphere, problem.vehicle, problem.controls.alpha,
                        problem.settings.dynamics)


def predict_final_state(model: OnboardModel, t_s: ArrayLike, state: Array, controls, target: Target, dt_s: float,
                        max_steps: int) -> tuple[Array, Array]:
    """The state where the predicted flight first falls through ``target.altitude_m`` or
    ``target.speed_mps`` (whichever comes first, as the flight's own events).

    Args:
        model: the onboard model.
        t_s, state: time (s) and the 7-element navigated state to predict from.
        controls: ``(t, state, planet) -> (alpha_rad, sigma_rad)`` flown by the prediction.
        target: its ``altitude_m`` ends the prediction.
        dt_s: predictor step, s (static). max_steps: the step budget (static).

    Returns:
        (final 7-state, reached): ``reached`` is False when the budget ran out first (a
        skip-out or a flight longer than ``dt_s * max_steps``; the state is then the last one).
    """
    field = DYNAMICS_MODELS[model.dynamics]

    def rhs(t, y):
        force, _ = flight_condition(t, y, model.vehicle, controls, model.atmosphere, model.planet)
        return field(y, force, model.planet)

    def cond(carry):
        k, _, _, y = carry
        return (k < max_steps) & (y[H] > target.altitude_m) & (y[V] > target.speed_mps)

    def body(carry):
        k, t, _, y = carry
        return k + 1, t + dt_s, y, rk4_step(rhs, t, y, dt_s)

    start = jnp.asarray(state, dtype=float)
    k, _, y_prev, y = jax.lax.while_loop(cond, body, (jnp.asarray(0), jnp.asarray(t_s, dtype=float), start, start))
    fractions = []
    for index, level in ((H, target.altitude_m), (V, target.speed_mps)):
        drop = y_prev[index] - y[index]
        crossed = (y[index] <= level) & (drop > 0.0) & (k > 0)
        fractions.append(jnp.where(crossed, (y_prev[index] - level) / jnp.where(crossed, drop, 1.0), 1.0))
    reached = (y[H] <= target.altitude_m) | (y[V] <= target.speed_mps)
    frac = jnp.clip(jnp.minimum(*fractions), 0.0, 1.0)
    return y_prev + frac * (y - y_prev), reached


def range_error_m(state: Array, final_state: Array, target: Target, planet: Planet) -> Array:
    """Signed range error of a prediction, m: the great-circle distance from the current
    position to the predicted end minus the distance to the target (positive: the
    prediction overshoots)."""
    flown = great_circle_angle_rad(state[LAT], state[LON], final_state[LAT], final_state[LON])
    to_go = great_circle_angle_rad(state[LAT], state[LON], target.latitude_rad, target.longitude_rad)
    return planet.radius_m * (flown - to_go)
