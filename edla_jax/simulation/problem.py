"""The problem pytree of one entry trajectory: planet, atmosphere, vehicle, controls,
initial state, when it ends and how it is integrated; and its vector field.

An :class:`EntryProblem` is everything that defines one trajectory, as a pytree: every
array in it (the initial state, the vehicle's coefficients, the control nodes, the model
constants) can be differentiated or vmapped over; what shapes the compiled program (the
equations of motion, tolerances, the output grid) is static.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ..dynamics import DYNAMICS_MODELS, MASS, STATE_NAMES, STATE_SIZE, V
from ..models import AbstractAtmosphere, AbstractWind, Planet, Vehicle, real_field
from .controls import ControlSchedules
from .forces import flight_condition

__all__ = ["HEAT_LOAD", "EntryProblem", "SolverSettings", "Termination", "check_initial_state",
           "require_simple_environment", "vector_field"]

HEAT_LOAD = STATE_SIZE  # index of the heat load in the integrated state


def check_initial_state(state, name: str = "initial_state") -> None:
    """Raise a ``ValueError`` naming ``name`` unless ``state`` is a finite array of shape
    (7,), ``[h_m, lon_rad, lat_rad, v_mps, gamma_rad, psi_rad, m_kg]``, with a positive
    speed and mass.

    Checked only where ``state`` is concrete: a tracer (under ``jit``, ``vmap``, ``grad``)
    passes unchecked, so that a batch or a derivative traces as before; a wrong shape
    would otherwise surface late, as a broadcasting error inside the integrator.
    """
    layout = "[" + ", ".join(STATE_NAMES) + "]"
    shape = getattr(state, "shape", None)
    if shape is None:
        shape = np.shape(state)
    if tuple(shape) != (STATE_SIZE,):
        raise ValueError(f"{name}: expected shape ({STATE_SIZE},), {layout}, got shape {tuple(shape)}")
    try:
        value = np.asarray(state, dtype=float)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return
    bad = [STATE_NAMES[i] for i in range(STATE_SIZE) if not np.isfinite(value[i])]
    if bad:
        raise ValueError(f"{name}: expected finite values {layout}; {', '.join(bad)} not finite (got {value.tolist()})")
    for i in (V, MASS):
        if not value[i] > 0:
            raise ValueError(f"{name}: {STATE_NAMES[i]} (index {i} of {layout}) must be > 0, got {value[i]:g}")


class Termination(eqx.Module):
    """When a trajectory ends.

    Attributes:
        altitude_m: end when the altitude falls to this value, m.
        speed_mps: end when the relative speed falls to this value, m/s.
        skip_altitude_m: end (as a skip-out) when the altitude rises above this, m;
            ``inf`` disables it.
        max_time_s: the longest flight time, s (static: it sizes the output grid).
    """

    altitude_m: Array
    speed_mps: Array
    skip_altitude_m: Array
    max_time_s: float = eqx.field(static=True)

    def __init__(
        self,
        altitude_m: ArrayLike = 0.0,
        speed_mps: ArrayLike = 0.0,
        skip_altitude_m: ArrayLike = jnp.inf,
        max_time_s: float = 4000.0,
    ):
        self.altitude_m = jnp.asarray(altitude_m, dtype=float)
        self.speed_mps = jnp.asarray(speed_mps, dtype=float)
        self.skip_altitude_m = jnp.asarray(skip_altitude_m, dtype=float)
        self.max_time_s = float(max_time_s)


class SolverSettings(eqx.Module):
    """Integration settings (all static: they shape the compiled program).

    Attributes:
        dynamics: equations of motion, a key of :data:`edla_jax.dynamics.DYNAMICS_MODELS`.
        rtol, atol: tolerances of the adaptive step-size controller.
        save_dt_s: spacing of the saved uniform time grid, s.
        max_steps: step budget; exhausting it gives ``solver_failure``.
    """

    dynamics: str = eqx.field(static=True, default="rotating")
    rtol: float = eqx.field(static=True, default=1e-8)
    atol: float = eqx.field(static=True, default=1e-8)
    save_dt_s: float = eqx.field(static=True, default=1.0)
    max_steps: int = eqx.field(static=True, default=100_000)

    def __check_init__(self):
        if self.dynamics not in DYNAMICS_MODELS:
            raise ValueError(f"unknown dynamics model {self.dynamics!r}; expected one of {sorted(DYNAMICS_MODELS)}")

    def num_saved(self, max_time_s: float) -> int:
        """Number of points of the uniform save grid over [0, max_time_s]."""
        return int(math.floor(max_time_s / self.save_dt_s + 1e-9)) + 1

    def save_grid_s(self, max_time_s: float) -> Array:
        """The uniform save grid over [0, max_time_s], s: a constant built by NumPy, so
        that tracing a flight runs no eager operation (each its own program) for it."""
        return jnp.asarray(np.arange(self.num_saved(max_time_s), dtype=float) * self.save_dt_s)


class EntryProblem(eqx.Module):
    """Everything that defines one trajectory: a pytree, so every array in it
    (initial state, vehicle data, control nodes, model constants) can be
    differentiated or vmapped over.

    ``initial_state`` is ``[h_m, lon_rad, lat_rad, v_mps, gamma_rad, psi_rad, m_kg]``.
    ``wind`` (None: still air) is flown by :func:`~edla_jax.simulation.simulate` and
    :func:`~edla_jax.simulation.simulate_phases`; the fixed-step, guided and transcribed
    flights refuse a problem with one, or with an oblate planet
    (:func:`require_simple_environment`).
    """

    planet: Planet
    atmosphere: AbstractAtmosphere
    vehicle: Vehicle
    controls: ControlSchedules
    initial_state: Array = real_field()
    termination: Termination
    settings: SolverSettings = SolverSettings()
    wind: AbstractWind | None = None

    def __check_init__(self):
        # A batch of problems may be built with a leading axis on every leaf (vmapped
        # afterwards): the layout is checked on the last axis, the single state by the
        # integrators.
        shape = self.initial_state.shape
        if shape[-1:] != (STATE_SIZE,):
            layout = "[" + ", ".join(STATE_NAMES) + "]"
            raise ValueError(f"EntryProblem: initial_state: expected shape ({STATE_SIZE},), {layout}, got shape {shape}")
        if self.initial_state.ndim == 1:
            check_initial_state(self.initial_state, "EntryProblem: initial_state")


def require_simple_environment(problem: EntryProblem, flown_by: str, winds: bool = False) -> None:
    """Raise ``ValueError`` if ``problem`` has a wind (unless ``winds``: ``flown_by`` flies
    them) or an ellipsoid (geodetic altitudes) that ``flown_by`` does not model (J2
    gravity is in the equations of motion, flown by every integrator)."""
    if problem.wind is not None and not winds:
        raise ValueError(f"{flown_by} flies still air: the problem's wind is flown by simulate and "
                         "simulate_phases (set wind=None)")
    if problem.planet.oblate:
        raise ValueError(f"{flown_by} measures altitude above a sphere: a planet with a flattening is flown by "
                         "simulate and simulate_phases (set flattening=0)")


def vector_field(t: ArrayLike, y: Array, problem: EntryProblem) -> Array:
    """d/dt of the integrated state ``y = [h, lon, lat, v, gamma, psi, m, Q]`` at time
    ``t`` (s): the problem's equations of motion driven by :func:`flight_condition`, and
    the heat rate (W/m^2) as the rate of the heat load ``Q``."""
    state = y[:STATE_SIZE]
    force, condition = flight_condition(
        t, state, problem.vehicle, problem.controls, problem.atmosphere, problem.planet, problem.wind
    )
    d_state = DYNAMICS_MODELS[problem.settings.dynamics](state, force, problem.planet)
    return jnp.concatenate([d_state, condition.heat_rate_W_m2[None]])
