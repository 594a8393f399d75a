"""What a solver sees of a problem, what it reports per step, and how the best iterate is kept.

A solver (:class:`~edla_jax.optimise.SQP`, :class:`~edla_jax.optimise.AugmentedLagrangian`)
works on any :class:`AbstractConstrainedProblem`: an object that gives, at a decision
vector ``z``, its objective, equality rows ``c(z) = 0`` and inequality rows ``g(z) <= 0``
(:class:`Evaluation`), optionally their Jacobian, the bounds on ``z`` and how to report
violations. It never asks what the problem is. A solver is a pair of pure functions,
``init(problem, z0) -> state`` and ``step(problem, state) -> (state, report)`` (as optax and
optimistix write them), with static shapes, so one step compiles once and the loop can be a
``lax.while_loop`` or a Python loop with a progress bar. :class:`BestSoFar` wraps any solver
to keep the best iterate it has evaluated (optimistix's ``BestSoFar`` is the model).
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from ...simulation import StatusEnumeration

__all__ = [
    "AbstractConstrainedProblem",
    "AbstractSolver",
    "BestIterate",
    "BestSoFar",
    "BestSoFarState",
    "Evaluation",
    "OptimiserStatus",
    "StepReport",
    "strongly_typed",
    "update_best",
    "worst_violation",
]


class OptimiserStatus(StatusEnumeration):
    """Where an optimisation stands."""

    running = (0, "running")
    converged = (1, "met the convergence tests")
    max_iterations = (2, "stopped at the iteration limit without meeting the convergence tests")
    non_finite = (3, "stopped at a non-finite objective, constraint or gradient (a failed flight)")

    @classmethod
    def failures(cls):
        return (cls.non_finite,)


class Evaluation(eqx.Module):
    """A problem evaluated at one decision vector.

    Attributes:
        objective: the (scaled) objective, scalar.
        equalities: (me,) rows that must be zero.
        inequalities: (mi,) rows that must be <= 0.
        ok: whether the computation behind the rows succeeded (a flight that did not
            fail); a solver treats a point that is not ok as infeasible and unusable.
        info: problem-specific quantities for reports (a pytree).
        objective_residuals: the objective as a sum of squares, ``f = |r|^2`` (for
            least-squares inner solvers; None where the problem has no such form).
    """

    objective: Array
    equalities: Array
    inequalities: Array
    ok: Array
    info: Any
    objective_residuals: Array | None = None

    def rows(self) -> Array:
        """``[f, c, g]`` as one vector (the rows a Jacobian is taken of)."""
        return jnp.concatenate([self.objective[None], self.equalities, self.inequalities])


class AbstractConstrainedProblem(eqx.Module):
    """A nonlinear program ``min f(z)`` s.t. ``c(z) = 0``, ``g(z) <= 0``, ``lo <= z <= hi``.

    Concrete problems implement :meth:`initial_z` and :meth:`evaluate`; the rest has
    defaults a problem may override (a structured Jacobian, named violations).
    """

    @abc.abstractmethod
    def initial_z(self) -> Array:
        """The starting decision vector."""

    @abc.abstractmethod
    def evaluate(self, z: Array) -> Evaluation:
        """Objective and constraint rows at ``z``."""

    def z_bounds(self) -> tuple[Array, Array]:
        """Bounds on the decision vector (default: none)."""
        n = self.initial_z().shape[0]
        return jnp.full(n, -jnp.inf), jnp.full(n, jnp.inf)

    def rows_and_jacobian(self, z: Array) -> tuple[Array, Array, Evaluation]:
        """``F = [f, c, g]``, its Jacobian ``dF/dz`` (rows x n) and the evaluation.
        Default: forward mode through :meth:`evaluate`."""

        def rows(zz):
            ev = self.evaluate(zz)
            return ev.rows(), ev

        jac, ev = jax.jacfwd(rows, has_aux=True)(z)
        return ev.rows(), jac, ev

    def num_equalities(self) -> int:
        """Number of equality rows (static)."""
        return int(jax.eval_shape(self.evaluate, self.initial_z()).equalities.shape[0])

    def constraint_names(self) -> list[str]:
        """Names of the reported violations, in :meth:`violations` order."""
        ev = jax.eval_shape(self.evaluate, self.initial_z())
        return [f"inequality_{i}" for i in range(ev.inequalities.shape[0])] + [
            f"equality_{i}" for i in range(ev.equalities.shape[0])
        ]

    def violations(self, evaluation: Evaluation) -> Array:
        """Scaled violation of each named constraint (0 where met): default, every
        inequality row, then every equality row."""
        return jnp.concatenate([jnp.maximum(evaluation.inequalities, 0.0), jnp.abs(evaluation.equalities)])


def worst_violation(violations: Array) -> Array:
    """The largest of the scaled violations (0 without constraints)."""
    return jnp.max(violations) if violations.shape[0] else jnp.zeros(())


class StepReport(eqx.Module):
    """What one solver step evaluated (at the iterate it started from).

    Attributes:
        z: the decision vector evaluated.
        objective: its objective.
        worst_violation: its largest scaled violation.
        finite: whether its objective, rows and derivatives were finite (and ok).
        record: the step's history row (columns: the solver's ``history_columns``).
    """

    z: Array
    objective: Array
    worst_violation: Array
    finite: Array
    record: Array


class AbstractSolver(eqx.Module):
    """A solver: static options, and pure ``init``/``step`` on its state (a pytree with at
    least ``z``, ``iteration`` and ``status`` fields)."""

    @abc.abstractmethod
    def init(self, problem: AbstractConstrainedProblem, z0: Array | None = None) -> Any:
        """The state at the start (``z0`` defaults to ``problem.initial_z()``)."""

    @abc.abstractmethod
    def step(self, problem: AbstractConstrainedProblem, state: Any) -> tuple[Any, StepReport]:
        """One iteration; a state whose status is not ``running`` is returned unchanged."""

    @abc.abstractmethod
    def history_columns(self, problem: AbstractConstrainedProblem) -> list[str]:
        """Names of the entries of :attr:`StepReport.record`."""

    @property
    @abc.abstractmethod
    def constraint_tolerance(self) -> float:
        """The largest scaled violation that counts as feasible."""


class BestIterate(eqx.Module):
    """The best point seen: feasible beats infeasible; among feasible points the lower
    objective, among infeasible ones the lower worst violation."""

    z: Array
    objective: Array
    violation: Array


def update_best(best: BestIterate, report: StepReport, tolerance: float) -> BestIterate:
    """``best`` updated with the point a step evaluated (only a finite one counts)."""
    feasible, best_feasible = report.worst_violation <= tolerance, best.violation <= tolerance
    better = report.finite & jnp.where(
        feasible, jnp.logical_not(best_feasible) | (report.objective < best.objective),
        jnp.logical_not(best_feasible) & (report.worst_violation < best.violation),
    )
    return BestIterate(
        z=jnp.where(better, report.z, best.z),
        objective=jnp.where(better, report.objective, best.objective),
        violation=jnp.where(better, report.worst_violation, best.violation),
    )


class BestSoFarState(eqx.Module):
    """The wrapped solver's state and the best iterate so far (``status``,
    ``iteration`` and ``record`` read through to the solver's)."""

    inner: Any
    best: BestIterate

    @property
    def status(self) -> Array:
        return self.inner.status

    @property
    def iteration(self) -> Array:
        return self.inner.iteration

    @property
    def z(self) -> Array:
        return self.inner.z


class BestSoFar(AbstractSolver):
    """``solver``, keeping the best iterate it evaluates (:func:`update_best`): a run that
    stops on a failure or at the iteration limit returns its best point, not its last."""

    solver: AbstractSolver

    @property
    def constraint_tolerance(self) -> float:
        return self.solver.constraint_tolerance

    def init(self, problem, z0=None) -> BestSoFarState:
        inner = self.solver.init(problem, z0)
        inf = jnp.asarray(jnp.inf, dtype=inner.z.dtype)
        return strongly_typed(BestSoFarState(inner=inner, best=BestIterate(z=inner.z, objective=inf, violation=inf)))

    def step(self, problem, state: BestSoFarState) -> tuple[BestSoFarState, StepReport]:
        running = state.inner.status == OptimiserStatus.running
        inner, report = self.solver.step(problem, state.inner)
        best = update_best(state.best, report, self.solver.constraint_tolerance)
        best = jax.tree.map(lambda new, old: jnp.where(running, new, old), best, state.best)
        return BestSoFarState(inner=inner, best=best), report

    def history_columns(self, problem) -> list[str]:
        return self.solver.history_columns(problem)


def strongly_typed(state):
    """``state`` with every array strongly typed (an explicit dtype drops JAX's weak
    type), so that a jitted step returns leaves of the types it was given and compiles
    once."""
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype) if isinstance(x, jax.Array) else x, state)


def freeze_finished(old, new, status: Array):
    """``new`` where the solver was running at the start of the step, ``old`` otherwise."""
    return jax.tree.map(lambda a, b: jnp.where(status != OptimiserStatus.running, a, b), old, new)
