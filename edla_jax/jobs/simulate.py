"""``edla-jax simulate``: one trajectory with the config's controls.

:func:`run_simulate` takes a loaded config and returns what the command writes (the
arrays of ``trajectory.npz`` and the dict of ``summary.json``) without touching the disk.
A config with a ``[guidance]`` table is flown in closed loop instead
(:func:`edla_jax.jobs.guided.run_guided_flight`); one with ``[[phases]]`` is flown to the
ground through its phases (:func:`edla_jax.simulation.simulate_phases`), its arrays gaining
the ``phase`` flown at each point and its summary the phases, parachutes and landing.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..config import Config, build_phased_problem, build_problem, resolved
from ..simulation.executable_cache import call_cached
from ..io import outcome_summary, trajectory_arrays
from ..simulation import STATUS_NAMES, PhasedTrajectory, Trajectory, simulate, simulate_phases

if TYPE_CHECKING:
    from ..guidance import GuidedFlight

__all__ = ["SimulationResult", "flight_summary", "run_simulate"]

_simulate_jit = eqx.filter_jit(simulate)
_simulate_phases_jit = eqx.filter_jit(simulate_phases)


@dataclass(frozen=True)
class SimulationResult:
    """What ``edla-jax simulate`` writes: ``trajectory.npz`` arrays and ``summary.json``;
    for a guided flight (``trajectory`` None) the :class:`~edla_jax.guidance.GuidedFlight`
    and its per-cycle history (``guidance_history.csv``, SI) as well."""

    arrays: dict[str, np.ndarray]
    summary: dict
    trajectory: Trajectory | None
    flight: GuidedFlight | None = None
    history: dict[str, np.ndarray] | None = None


def run_simulate(config: Config) -> SimulationResult:
    """Simulate the config's trajectory with its controls (``edla-jax simulate``), or
    with its ``[guidance]`` in the loop."""
    if config.phases:
        return _run_phased(config)
    if config.guidance is not None:
        # Closed-loop guidance (and the dispersion layer it reports through) is imported
        # only by the configs that fly it.
        from .guided import run_guided_flight

        run = run_guided_flight(config)
        return SimulationResult(arrays=run.arrays, summary=run.summary, trajectory=None, flight=run.flight,
                                history=run.history)
    problem = build_problem(config)
    start = time.perf_counter()
    traj = jax.block_until_ready(call_cached(simulate, _simulate_jit, problem, name="simulate"))
    wall = time.perf_counter() - start
    arrays = trajectory_arrays(traj)
    _add_geodetic(problem.planet, arrays)
    summary = flight_summary(arrays, traj, float(problem.planet.radius_m))
    summary["wall_time_s"] = wall
    summary["config"] = resolved(config)
    return SimulationResult(arrays=arrays, summary=summary, trajectory=traj)


def _add_geodetic(planet, arrays: dict[str, np.ndarray]) -> None:
    """Over an oblate planet: the geodetic altitude and latitude of every point
    (``geodetic_h_m``, ``geodetic_lat_rad``)."""
    if not planet.oblate:
        return
    h, lat = planet.geodetic(jnp.asarray(arrays["h_m"]), jnp.asarray(arrays["lat_rad"]))
    arrays["geodetic_h_m"], arrays["geodetic_lat_rad"] = np.asarray(h), np.asarray(lat)


def flight_summary(arrays: dict[str, np.ndarray], outcome, radius_m: float) -> dict:
    """:func:`~edla_jax.io.outcome_summary` of a flight, with the geodetic end
    (``final_geodetic_altitude_m``, ``final_geodetic_lat_deg``) where the arrays have it."""
    summary = outcome_summary(arrays, outcome, STATUS_NAMES, radius_m=radius_m)
    final = summary["final"]
    if "geodetic_altitude_m" in final:
        summary["final_geodetic_altitude_m"] = final["geodetic_altitude_m"]
        summary["final_geodetic_lat_deg"] = final["geodetic_latitude_deg"]
    return summary


def phase_column(traj: PhasedTrajectory, arrays: dict[str, np.ndarray]) -> np.ndarray:
    """The phase flown at each entry of ``trajectory.npz`` (the grid points kept by
    :func:`~edla_jax.io.trajectory_arrays`, then the end)."""
    t = np.asarray(traj.t_s)
    phase = np.asarray(traj.phase)[np.asarray(traj.valid) & (t < float(traj.t_final_s) - 1e-9)]
    column = np.concatenate([phase, [int(traj.final_phase)]]).astype(float)
    if column.shape != arrays["t_s"].shape:  # the two selections are the same by construction
        raise AssertionError("phase column and trajectory arrays differ in length")
    return column


def _finite(x) -> float | None:
    value = float(np.asarray(x))
    return value if np.isfinite(value) else None


def phased_summary(traj: PhasedTrajectory, summary: dict) -> dict:
    """The ``phases``, ``parachutes`` and ``landing`` entries of ``summary.json`` (SI and
    degrees; ``None`` for a phase or parachute never reached), the landing taken from the
    flight's ``summary`` (its end, geodetic where the summary has geodetic values)."""
    phases = []
    for i, name in enumerate(traj.phase_names):
        start = np.asarray(traj.phase_start_state[i])
        reached = np.isfinite(float(traj.phase_start_s[i]))
        phases.append({
            "name": name, "reached": bool(reached), "start_s": _finite(traj.phase_start_s[i]),
            "start_altitude_m": float(start[0]) if reached else None,
            "start_speed_mps": float(start[3]) if reached else None,
            "start_mach": _finite(traj.phase_start_mach[i]),
            "start_dynamic_pressure_Pa": _finite(traj.phase_start_dynamic_pressure_Pa[i]),
            "start_mass_kg": float(start[6]) if reached else None,
        })
    chutes = [{
        "name": name, "open_s": _finite(traj.parachute_open_s[k]), "open_mach": _finite(traj.parachute_open_mach[k]),
        "open_dynamic_pressure_Pa": _finite(traj.parachute_open_dynamic_pressure_Pa[k]),
        "window_violated": bool(traj.parachute_window_violated[k]),
    } for k, name in enumerate(traj.parachute_names)]
    final = summary["final"]
    v, gamma = final["speed_mps"], math.radians(final["flight_path_deg"])
    landing = {
        "phase": traj.phase_names[int(traj.final_phase)], "time_s": summary["t_final_s"],
        "altitude_m": summary.get("final_geodetic_altitude_m", final["altitude_m"]),
        "latitude_deg": summary.get("final_geodetic_lat_deg", summary["final_lat_deg"]),
        "longitude_deg": summary["final_lon_deg"], "speed_mps": v,
        "vertical_speed_mps": v * math.sin(gamma), "horizontal_speed_mps": v * math.cos(gamma),
        "mass_kg": final["mass_kg"], "downrange_m": summary["downrange_m"],
    }
    if "final_geodetic_lat_deg" in summary:
        landing["geocentric_latitude_deg"] = summary["final_lat_deg"]
    return {"phases": phases, "parachutes": chutes, "landing": landing}


def _run_phased(config: Config) -> SimulationResult:
    problem = build_phased_problem(config)
    start = time.perf_counter()
    traj = jax.block_until_ready(call_cached(simulate_phases, _simulate_phases_jit, problem, name="simulate-phases"))
    wall = time.perf_counter() - start
    radius = float(problem.entry.planet.radius_m)
    arrays = trajectory_arrays(traj)
    arrays["phase"] = phase_column(traj, arrays)
    _add_geodetic(problem.entry.planet, arrays)
    summary = flight_summary(arrays, traj, radius)
    summary.update(phased_summary(traj, summary))
    summary["wall_time_s"] = wall
    summary["config"] = resolved(config)
    return SimulationResult(arrays=arrays, summary=summary, trajectory=traj)
