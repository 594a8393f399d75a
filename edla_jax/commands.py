"""One function per CLI command: takes a loaded config, returns what the command writes.

These are the stable Python entry points (DESIGN.md): ``run_simulate(config)`` returns
the arrays of ``trajectory.npz`` and the dict of ``summary.json`` without touching the
disk; :mod:`edla_jax.cli` writes them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import equinox as eqx
import jax
import numpy as np

from .config import Config, build_problem, resolved
from .io import trajectory_arrays, trajectory_summary
from .simulate import STATUS_NAMES, Trajectory, simulate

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
