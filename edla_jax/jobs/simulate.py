"""``edla-jax simulate``: one trajectory with the config's controls.

:func:`run_simulate` takes a loaded config and returns what the command writes (the
arrays of ``trajectory.npz`` and the dict of ``summary.json``) without touching the disk.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import equinox as eqx
import jax
import numpy as np

from ..config import Config, build_problem, resolved
from ..io import trajectory_arrays, trajectory_summary
from ..simulation import STATUS_NAMES, Trajectory, simulate

__all__ = ["SimulationResult", "run_simulate"]

_simulate_jit = eqx.filter_jit(simulate)


@dataclass(frozen=True)
class SimulationResult:
    """What ``edla-jax simulate`` writes: ``trajectory.npz`` arrays and ``summary.json``."""

    arrays: dict[str, np.ndarray]
    summary: dict
    trajectory: Trajectory


def run_simulate(config: Config) -> SimulationResult:
    """Simulate the config's trajectory with its controls (``edla-jax simulate``)."""
    problem = build_problem(config)
    start = time.perf_counter()
    traj = jax.block_until_ready(_simulate_jit(problem))
    wall = time.perf_counter() - start
    summary = trajectory_summary(traj, STATUS_NAMES, radius_m=float(problem.planet.radius_m))
    summary["wall_time_s"] = wall
    summary["config"] = resolved(config)
    return SimulationResult(arrays=trajectory_arrays(traj), summary=summary, trajectory=traj)
