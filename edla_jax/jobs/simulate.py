"""``edla-jax simulate``: one trajectory with the config's controls.

:func:`run_simulate` takes a loaded config and returns what the command writes (the
arrays of ``trajectory.npz`` and the dict of ``summary.json``) without touching the disk.
A config with a ``[guidance]`` table is flown in closed loop instead
(:func:`edla_jax.jobs.guided.run_guided_flight`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import equinox as eqx
import jax
import numpy as np

from ..config import Config, build_problem, resolved
from ..guidance import GuidedFlight
from ..io import trajectory_arrays, trajectory_summary
from ..simulation import STATUS_NAMES, Trajectory, simulate
from .guided import run_guided_flight

__all__ = ["SimulationResult", "run_simulate"]

_simulate_jit = eqx.filter_jit(simulate)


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
    if config.guidance is not None:
        run = run_guided_flight(config)
        return SimulationResult(arrays=run.arrays, summary=run.summary, trajectory=None, flight=run.flight,
                                history=run.history)
    problem = build_problem(config)
    start = time.perf_counter()
    traj = jax.block_until_ready(_simulate_jit(problem))
    wall = time.perf_counter() - start
    summary = trajectory_summary(traj, STATUS_NAMES, radius_m=float(problem.planet.radius_m))
    summary["wall_time_s"] = wall
    summary["config"] = resolved(config)
    return SimulationResult(arrays=trajectory_arrays(traj), summary=summary, trajectory=traj)
