"""No silent NaN: a non-finite value anywhere in a saved flight (state, controls, loads)
is named in the summary with its time, and the flight's status is not a success."""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.io import first_nonfinite, trajectory_arrays, trajectory_summary

from test_io import STATUS_NAMES, make_trajectory


def _with_grid_value(traj, field: str, index: int, value: float):
    """``traj`` with one grid point of a condition field (or of the state's column) set."""
    if field.startswith("state:"):
        column = int(field.split(":")[1])
        return eqx.tree_at(lambda t: t.state, traj, traj.state.at[index, column].set(value))
    return eqx.tree_at(lambda t: getattr(t.condition, field), traj,
                       getattr(traj.condition, field).at[index].set(value))


def test_a_finite_flight_has_no_nonfinite_entry():
    traj = make_trajectory(status=1)
    assert first_nonfinite(trajectory_arrays(traj)) is None
    summary = trajectory_summary(traj, STATUS_NAMES)
    assert summary["nonfinite"] is None and summary["status"] == "speed_reached"


@pytest.mark.parametrize(("field", "name"), [("sigma_rad", "bank_deg"), ("heat_rate_W_m2", "heat_rate_W_m2"),
                                             ("mach", "mach")])
def test_a_nan_control_or_load_turns_a_success_into_non_finite(field, name):
    """A quantity the in-flight check of the state does not see: the status of the event
    that ended the flight (speed_reached) gives way to non_finite, and is kept."""
    traj = _with_grid_value(make_trajectory(status=1), field, 3, math.nan)
    summary = trajectory_summary(traj, STATUS_NAMES)
    assert summary["status"] == "non_finite" and summary["status_code"] == STATUS_NAMES.index("non_finite")
    assert summary["nonfinite"] == {"quantity": name, "quantities": [name], "time_s": 3.0, "point_index": 3,
                                    "status_of_flight": "speed_reached"}


def test_the_first_point_and_the_first_column_are_named():
    """Two points with non-finite values: the earlier one is named; at it, every
    non-finite quantity is listed, the state's before the loads' (the table's order)."""
    traj = make_trajectory(status=0)
    traj = _with_grid_value(traj, "load_factor_g", 5, math.inf)
    traj = _with_grid_value(traj, "dynamic_pressure_Pa", 2, -math.inf)
    traj = _with_grid_value(traj, "state:3", 2, math.nan)  # the speed
    got = trajectory_summary(traj, STATUS_NAMES)["nonfinite"]
    assert got["quantity"] == "speed_mps" and got["quantities"] == ["speed_mps", "dynamic_pressure_Pa"]
    assert got["time_s"] == 2.0 and got["point_index"] == 2


def test_a_failure_status_is_kept():
    """A flight that already stopped on a failure keeps its status; the entry still
    names the quantity."""
    traj = make_trajectory(status=4)  # non_finite
    traj = eqx.tree_at(lambda t: t.final_state, traj, traj.final_state.at[0].set(math.nan))
    summary = trajectory_summary(traj, STATUS_NAMES)
    assert summary["status"] == "non_finite"
    assert summary["nonfinite"]["quantity"] == "altitude_m"
    assert summary["nonfinite"]["time_s"] == summary["t_final_s"]
    assert "status_of_flight" not in summary["nonfinite"]


def test_a_non_finite_time_is_reported_as_none():
    arrays = {"t_s": np.array([0.0, math.nan]), "h_m": np.array([1.0, 2.0])}
    assert first_nonfinite(arrays) == {"quantity": "t_s", "quantities": ["t_s"], "time_s": None, "point_index": 1}


def _problem(atmosphere=None, aero=None, max_steps=100_000, final_altitude_m=60e3):
    from edla_jax.models.aero import ConstantAero
    from edla_jax.models.atmosphere import Exponential
    from edla_jax.models.heating import SuttonGraves
    from edla_jax.models.planet import planet_preset
    from edla_jax.models.vehicle import Vehicle
    from edla_jax.simulation import EntryProblem, SolverSettings, Termination
    from edla_jax.simulation.controls import constant_controls

    return EntryProblem(
        planet=planet_preset("earth"),
        atmosphere=atmosphere if atmosphere is not None else Exponential(1.225, 7200.0),
        vehicle=Vehicle(5000.0, 12.0, aero if aero is not None else ConstantAero(0.4, 1.2),
                        SuttonGraves(nose_radius_m=4.0)),
        controls=constant_controls(0.0, 0.0),
        initial_state=jnp.array([120e3, 0.0, 0.0, 7500.0, math.radians(-5.0), math.radians(90.0), 5000.0]),
        termination=Termination(altitude_m=final_altitude_m, max_time_s=400.0),
        settings=SolverSettings(rtol=1e-7, atol=1e-7, save_dt_s=2.0, max_steps=max_steps),
    )


def test_a_simulated_flight_with_a_nan_mach_number_is_not_a_success():
    """The real simulate(): an atmosphere whose speed of sound is NaN below 80 km. The
    aero is constant, so the state stays finite and the flight reaches its final
    altitude (60 km); the saved Mach number does not: the summary says non_finite,
    names ``mach`` and the first saved time below 80 km."""
    from edla_jax.models.atmosphere import AtmosphereState, Exponential
    from edla_jax.simulation import simulate

    class NoSoundBelow80km(Exponential):
        def __call__(self, altitude_m):
            s = super().__call__(altitude_m)
            a = jnp.where(jnp.asarray(altitude_m) < 80e3, jnp.nan, s.speed_of_sound_mps)
            return AtmosphereState(s.temperature_K, s.pressure_Pa, s.density_kg_m3, a)

    traj = eqx.filter_jit(simulate)(_problem(atmosphere=NoSoundBelow80km(1.225, 7200.0)))
    assert int(traj.status) == 0  # altitude_reached: the in-flight check sees the state only
    arrays = trajectory_arrays(traj)
    summary = trajectory_summary(traj)
    below = np.flatnonzero(arrays["h_m"] < 80e3)
    assert below.size > 2 and np.all(np.isfinite(arrays["mach"][: below[0]]))
    assert summary["status"] == "non_finite"
    assert summary["nonfinite"] == {"quantity": "mach", "quantities": ["mach"], "time_s": float(arrays["t_s"][below[0]]),
                                    "point_index": int(below[0]), "status_of_flight": "altitude_reached"}


class _NanDragBelowMach(eqx.Module):
    """Constant coefficients, and a NaN drag coefficient below ``mach_limit``: a model
    that fails in one region of the flight."""

    lift_coefficient: float
    drag_coefficient: float
    mach_limit: float

    def __call__(self, alpha_rad, mach):
        shape = jnp.broadcast_shapes(jnp.shape(alpha_rad), jnp.shape(mach))
        cl = jnp.broadcast_to(self.lift_coefficient, shape)
        cd = jnp.where(jnp.asarray(mach) < self.mach_limit, jnp.nan, self.drag_coefficient)
        return cl, jnp.broadcast_to(cd, shape)


@pytest.mark.slow  # a compile of its own and a step budget run out
def test_a_flight_into_a_region_of_nan_forces_is_not_a_success():
    """Forces that are NaN below Mach 20: the adaptive integrator rejects every step into
    that region and shrinks its steps at the edge until its step budget runs out. The
    status is solver_failure, and nothing non-finite is written: the flight up to the
    edge, every point above Mach 20."""
    from edla_jax.models.aero import AbstractAero
    from edla_jax.simulation import simulate

    class NanAero(_NanDragBelowMach, AbstractAero):
        pass

    traj = eqx.filter_jit(simulate)(_problem(aero=NanAero(0.4, 1.2, 20.0), max_steps=2000,
                                           final_altitude_m=20e3))
    arrays = trajectory_arrays(traj)
    summary = trajectory_summary(traj)
    assert summary["status"] == "solver_failure" and summary["nonfinite"] is None
    assert all(np.all(np.isfinite(v)) for v in arrays.values())
    assert np.all(arrays["mach"] >= 20.0)
