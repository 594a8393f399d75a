"""Running a solver: as one pure function, or step by step from Python.

* :func:`solve_optimisation` is the whole run as a ``lax.while_loop`` of the solver's step:
  jittable and vmappable (a batch of problems in one call).
* :func:`run_steps` calls the jitted step from Python, once per iteration (one compiled
  program whatever the multipliers), collecting the history and calling ``on_step`` after
  each iteration: what a progress bar or a checkpoint hooks into. It continues a state it
  is given (a resumed run).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .base import AbstractConstrainedProblem, AbstractSolver, BestSoFarState, OptimiserStatus, StepReport

__all__ = [
    "History",
    "finish",
    "init_optimisation_state",
    "optimisation_step",
    "restart",
    "run_steps",
    "scan_steps",
    "solve_optimisation",
    "with_status",
]


def init_optimisation_state(problem: AbstractConstrainedProblem, solver: AbstractSolver, z0: Array | None = None):
    """``solver.init(problem, z0)``: the state at the start."""
    return solver.init(problem, z0)


def optimisation_step(problem: AbstractConstrainedProblem, solver: AbstractSolver, state) -> tuple[Any, StepReport]:
    """``solver.step(problem, state)``: one iteration (jit it at the call site)."""
    return solver.step(problem, state)


def with_status(state, status: Array):
    """``state`` with its status replaced (through a :class:`BestSoFar` wrapper)."""
    if isinstance(state, BestSoFarState):
        return eqx.tree_at(lambda s: s.inner.status, state, jnp.asarray(status, dtype=state.inner.status.dtype))
    return eqx.tree_at(lambda s: s.status, state, jnp.asarray(status, dtype=state.status.dtype))


@eqx.filter_jit  # one program, not its operations one by one on a concrete state
def finish(state, max_iterations: int):
    """Mark a state that is still running at the iteration limit as ``max_iterations``."""
    status = jnp.where((state.status == OptimiserStatus.running) & (state.iteration >= max_iterations),
                       OptimiserStatus.max_iterations, state.status)
    return with_status(state, status)


def restart(state):
    """A state stopped by the iteration limit, running again (more iterations allowed)."""
    status = jnp.where(state.status == OptimiserStatus.max_iterations, OptimiserStatus.running, state.status)
    return with_status(state, status)


def solve_optimisation(problem: AbstractConstrainedProblem, solver: AbstractSolver, iterations: int,
                       z0: Array | None = None):
    """The whole run as one pure function (a ``lax.while_loop`` of the step): jittable and
    vmappable. Returns the final state (``finish``-ed)."""
    state = solver.init(problem, z0)
    state = jax.lax.while_loop(
        lambda s: (s.status == OptimiserStatus.running) & (s.iteration < iterations),
        lambda s: solver.step(problem, s)[0], state,
    )
    return finish(state, iterations)


@dataclass
class History:
    """The per-iteration history of a run: ``rows[i, j]`` is column ``columns[j]`` of
    iteration ``i`` (the solver's record and the cumulative ``wall_time_s``)."""

    columns: list[str]
    rows: list[list[float]] = field(default_factory=list)

    def column(self, name: str) -> np.ndarray:
        """One column by name."""
        j = self.columns.index(name)
        return np.asarray([r[j] for r in self.rows], dtype=float)

    @property
    def wall_time_s(self) -> float:
        """The cumulative wall time of the last row (0 without rows)."""
        return float(self.rows[-1][-1]) if self.rows else 0.0


_step_jit = eqx.filter_jit(optimisation_step)
_init_jit = eqx.filter_jit(init_optimisation_state)


def _step_program(problem, solver, state, alongside: Callable[[], None] | None = None) -> Callable:
    """The jitted step; where the command line keeps executables, the kept one (a repeated
    command loads it instead of tracing the solver, the flight and its Jacobian again)."""
    from ...simulation.executable_cache import cached_program

    return cached_program(optimisation_step, _step_jit, (problem, solver, state), name="optimiser-step",
                          before_compile=alongside, after_load=alongside)


def _initial_state(problem, solver):
    """``solver.init(problem)``, jitted (and kept where the command line keeps executables):
    the start evaluates the problem and its derivatives, a flight's program of its own."""
    from ...simulation.executable_cache import call_cached

    return call_cached(init_optimisation_state, _init_jit, problem, solver, name="optimiser-init")


@dataclass
class StepRun:
    """The outcome of :func:`run_steps`: the final state, the history and the timings."""

    state: Any
    history: History
    first_step_s: float | None
    loop_s: float


def run_steps(problem: AbstractConstrainedProblem, solver: AbstractSolver, max_iterations: int, state=None,
              history: History | None = None, on_step: Callable[[Any, StepReport, History], None] | None = None,
              alongside: Callable[[], None] | None = None) -> StepRun:
    """Step ``solver`` on ``problem`` from Python until it stops or reaches ``max_iterations``.

    Args:
        state: the state to continue (a resumed run; a state stopped by the iteration limit
            runs on); default ``solver.init(problem)``.
        history: the history of the run so far (continued; its wall time goes on).
        on_step: ``on_step(state, report, history)`` after every iteration.
        alongside: called once where the command line keeps executables, as soon as the
            step's program can run beside other work: once it is traced, as XLA compiles
            it, or once it is read from its file (a caller starts there the work that
            overlaps the compilation or the iterations).

    Returns:
        The :class:`StepRun`, its state ``finish``-ed.
    """
    state = _initial_state(problem, solver) if state is None else restart(state)
    history = History(columns=[*solver.history_columns(problem), "wall_time_s"]) if history is None else history
    wall0 = history.wall_time_s
    first_step_s = None
    loop_start = time.perf_counter()
    step = _step_program(problem, solver, state, alongside)
    while int(state.status) == OptimiserStatus.running and int(state.iteration) < max_iterations:
        t_step = time.perf_counter()
        state, report = step(problem, solver, state)
        record = np.asarray(report.record)
        now = time.perf_counter()
        if first_step_s is None:
            first_step_s = now - t_step
        history.rows.append([*record.tolist(), wall0 + now - loop_start])
        if on_step is not None:
            on_step(state, report, history)
    return StepRun(finish(state, max_iterations), history, first_step_s, time.perf_counter() - loop_start)


def scan_steps(problem: AbstractConstrainedProblem, solver: AbstractSolver, steps: int, z0: Array | None = None):
    """Exactly ``steps`` iterations as one pure function (a ``lax.scan``; a finished state
    is carried unchanged): the final state and the stacked records (steps, columns)."""
    state = solver.init(problem, z0)

    def body(s, _):
        s, report = solver.step(problem, s)
        return s, report.record

    return jax.lax.scan(body, state, None, length=steps)
