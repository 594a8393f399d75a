"""The augmented Lagrangian (method of multipliers; Nocedal & Wright, *Numerical
Optimization*, §17.3–17.4), one loop for every problem of the project.

For equalities ``c(z) = 0`` and inequalities ``g(z) <= 0``::

    L(z; lam, nu, mu) = f(z) + lam.c + mu/2 |c|^2 + 1/(2 mu) sum(max(0, nu + mu g)^2 - nu^2)

is minimised over ``z`` by an inner solver for a number of inner iterations, after which
the multipliers are updated, ``lam += mu c``, ``nu = max(0, nu + mu g)``, and ``mu`` grows
when the worst violation has not fallen by 4x since the last update. A pure quadratic
penalty would stop short of the constraints by O(1/mu); the multiplier updates remove
that bias.

One :meth:`AugmentedLagrangian.step` is one inner iteration or one multiplier update, a
pure function with static shapes (the multipliers and ``mu`` are traced, so the loop never
recompiles). Inner solvers:

* ``"lbfgs"``: optax L-BFGS with its zoom line search; ``"adam"``: optax Adam;
* ``"levenberg_marquardt"``: optimistix's Levenberg–Marquardt on the augmented
  Lagrangian written as a sum of squares (the problem gives its objective as squares,
  :attr:`Evaluation.objective_residuals`), one whole least-squares solve per inner
  iteration.

Stopping: by default when every constraint is met to ``constraint_tolerance`` and the inner
problem has converged (gradient norm or objective change); with ``outer_iterations`` set,
after exactly that many multiplier updates of ``inner_iterations`` inner steps each (a
fixed amount of work, for problems whose iterations are cheap and whose optimum the
schedule is known to reach). ``monotone=True`` keeps an inner step only when it is finite
and does not raise ``L`` (a flight that crashes, or a bound that saturates, can send a
quasi-Newton step far away).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import optax
import optimistix as optx
from jax import Array

from .base import (
    AbstractConstrainedProblem,
    AbstractSolver,
    Evaluation,
    OptimiserStatus,
    StepReport,
    freeze_finished,
    strongly_typed,
    worst_violation,
)

__all__ = ["INNER_METHODS", "ALState", "AugmentedLagrangian"]

INNER_METHODS = ("lbfgs", "adam", "levenberg_marquardt")


class ALState(eqx.Module):
    """State of the augmented-Lagrangian iteration (a pytree)."""

    z: Array
    opt_state: Any
    lam: Array
    nu: Array
    mu: Array
    inner: Array
    outer: Array
    iteration: Array
    last_value: Array
    last_violation: Array
    status: Array


class AugmentedLagrangian(AbstractSolver):
    """The augmented-Lagrangian solver's options (static).

    Attributes:
        method: the inner solver, one of :data:`INNER_METHODS`.
        inner_iterations: inner steps between multiplier updates.
        outer_iterations: ``None`` (stop on the tolerance tests) or the fixed number of
            multiplier updates after which the run is done.
        constraint_tolerance, gradient_tolerance, objective_tolerance: the tolerance tests
            (largest scaled violation; gradient max norm of L; relative change of L).
        penalty_initial, penalty_growth, penalty_max: mu at the start, its growth factor
            (1: fixed) and its cap.
        learning_rate: Adam's step.
        memory_size, max_linesearch_steps: L-BFGS's memory and line-search budget.
        monotone: keep an inner step only when it is finite and does not raise L.
        least_squares_tolerance, least_squares_steps: Levenberg–Marquardt's rtol and atol,
            and the most steps of one least-squares solve (one inner iteration).
    """

    method: str = eqx.field(static=True, default="lbfgs")
    inner_iterations: int = eqx.field(static=True, default=60)
    outer_iterations: int | None = eqx.field(static=True, default=None)
    constraint_tolerance: float = eqx.field(static=True, default=1e-4)
    gradient_tolerance: float = eqx.field(static=True, default=1e-7)
    objective_tolerance: float = eqx.field(static=True, default=1e-12)
    penalty_initial: float = eqx.field(static=True, default=10.0)
    penalty_growth: float = eqx.field(static=True, default=10.0)
    penalty_max: float = eqx.field(static=True, default=1e8)
    learning_rate: float = eqx.field(static=True, default=1e-2)
    memory_size: int = eqx.field(static=True, default=10)
    max_linesearch_steps: int = eqx.field(static=True, default=30)
    monotone: bool = eqx.field(static=True, default=False)
    least_squares_tolerance: float = eqx.field(static=True, default=1e-10)
    least_squares_steps: int = eqx.field(static=True, default=40)

    def __check_init__(self):
        if self.method not in INNER_METHODS:
            raise ValueError(f"AugmentedLagrangian: method must be one of {INNER_METHODS}, got {self.method!r}")
        if self.inner_iterations < 1:
            raise ValueError(f"AugmentedLagrangian: inner_iterations must be >= 1, got {self.inner_iterations}")

    def optimiser(self) -> optax.GradientTransformationExtraArgs:
        """The inner optax transformation (``"adam"`` or ``"lbfgs"``)."""
        if self.method == "adam":
            return optax.adam(self.learning_rate)
        return optax.lbfgs(
            memory_size=self.memory_size,
            linesearch=optax.scale_by_zoom_linesearch(
                max_linesearch_steps=self.max_linesearch_steps, initial_guess_strategy="one"
            ),
        )

    def _init_opt(self, z: Array):
        if self.method == "levenberg_marquardt":
            return ()
        # optax's L-BFGS mixes int32 and int64 indices: standard promotion inside it.
        with jax.numpy_dtype_promotion("standard"):
            return self.optimiser().init(z)

    def history_columns(self, problem: AbstractConstrainedProblem) -> list[str]:
        head = ["iteration", "outer", "objective", "lagrangian", "penalty", "worst_violation", "grad_norm"]
        return [*head, *[f"violation_{n}" for n in problem.constraint_names()]]

    def init(self, problem: AbstractConstrainedProblem, z0: Array | None = None) -> ALState:
        z = problem.initial_z() if z0 is None else jnp.asarray(z0, dtype=float)
        ev = jax.eval_shape(problem.evaluate, z)
        state = ALState(
            z=z, opt_state=self._init_opt(z), lam=jnp.zeros(ev.equalities.shape), nu=jnp.zeros(ev.inequalities.shape),
            mu=jnp.asarray(self.penalty_initial, float), inner=jnp.asarray(0), outer=jnp.asarray(0),
            iteration=jnp.asarray(0), last_value=jnp.asarray(jnp.inf), last_violation=jnp.asarray(jnp.inf),
            status=jnp.asarray(OptimiserStatus.running, dtype=jnp.int32),
        )
        return strongly_typed(state)

    # ---- the augmented Lagrangian and its sum-of-squares form
    @staticmethod
    def lagrangian(evaluation: Evaluation, lam: Array, nu: Array, mu: Array) -> Array:
        """``L`` of an evaluation (+inf where the evaluation is not ok: a line search then
        backs off)."""
        f, c, g = evaluation.objective, evaluation.equalities, evaluation.inequalities
        value = f + jnp.dot(lam, c) + 0.5 * mu * jnp.dot(c, c)
        value = value + jnp.sum(jnp.maximum(0.0, nu + mu * g) ** 2 - nu ** 2) / (2.0 * mu)
        return jnp.where(evaluation.ok, value, jnp.inf)

    @staticmethod
    def residuals(evaluation: Evaluation, lam: Array, nu: Array, mu: Array) -> Array:
        """The augmented Lagrangian as a sum of squares (up to a constant in z), with the
        problem's objective residuals first."""
        c, g = evaluation.equalities, evaluation.inequalities
        return jnp.concatenate([
            evaluation.objective_residuals,
            jnp.sqrt(0.5 * mu) * (c + lam / mu),
            jnp.maximum(0.0, nu + mu * g) / jnp.sqrt(2.0 * mu),
        ])

    def step(self, problem: AbstractConstrainedProblem, state: ALState) -> tuple[ALState, StepReport]:
        tol = self.constraint_tolerance
        lm = self.method == "levenberg_marquardt"

        def merit(z):
            ev = problem.evaluate(z)
            if lm:
                r = self.residuals(ev, state.lam, state.nu, state.mu)
                return jnp.where(ev.ok, jnp.sum(r ** 2), jnp.inf), ev
            return self.lagrangian(ev, state.lam, state.nu, state.mu), ev

        if lm:
            value, ev = merit(state.z)
            grad = jnp.zeros_like(state.z)
        else:
            (value, ev), grad = jax.value_and_grad(merit, has_aux=True)(state.z)
        f, c, g = ev.objective, ev.equalities, ev.inequalities
        viol = problem.violations(ev)
        worst = worst_violation(viol)
        grad_norm = jnp.max(jnp.abs(grad))
        finite = jnp.isfinite(value) & jnp.all(jnp.isfinite(grad)) & ev.ok
        feasible = worst <= tol

        if self.outer_iterations is None:
            change = jnp.abs(state.last_value - value)
            stalled = change <= self.objective_tolerance * (1.0 + jnp.abs(value))
            small_gradient = (grad_norm <= self.gradient_tolerance) & jnp.logical_not(lm)
            inner_done = small_gradient | stalled | (state.inner >= self.inner_iterations)
            converged = inner_done & feasible & (small_gradient | stalled)
        else:
            inner_done = state.inner >= self.inner_iterations
            converged = jnp.asarray(False)
        record = jnp.concatenate([
            jnp.stack([state.iteration.astype(float), state.outer.astype(float), f, value, state.mu, worst, grad_norm]),
            viol,
        ])

        def multipliers(_):
            lam = state.lam + state.mu * c
            nu = jnp.maximum(0.0, state.nu + state.mu * g)
            grow = worst > 0.25 * state.last_violation
            mu = jnp.where(grow, jnp.minimum(state.mu * self.penalty_growth, self.penalty_max), state.mu)
            return (state.z, self._init_opt(state.z), lam, nu, mu, jnp.zeros_like(state.inner), state.outer + 1,
                    jnp.asarray(jnp.inf, dtype=value.dtype), worst)

        def descend(_):
            if lm:
                def residual_fn(z, args):
                    lam, nu, mu = args
                    return self.residuals(problem.evaluate(z), lam, nu, mu)

                solver = optx.LevenbergMarquardt(rtol=self.least_squares_tolerance, atol=self.least_squares_tolerance)
                sol = optx.least_squares(residual_fn, solver, state.z, args=(state.lam, state.nu, state.mu),
                                         options={"jac": "bwd"}, max_steps=self.least_squares_steps,
                                         throw=False)
                z, opt_state = sol.value, state.opt_state
            else:
                opt = self.optimiser()
                with jax.numpy_dtype_promotion("standard"):
                    if self.method == "adam":
                        updates, opt_state = opt.update(grad, state.opt_state, state.z)
                    else:
                        updates, opt_state = opt.update(grad, state.opt_state, state.z, value=value, grad=grad,
                                                        value_fn=lambda zz: merit(zz)[0])
                z = state.z + updates
                if self.monotone:
                    new_value = merit(z)[0]
                    keep = jnp.all(jnp.isfinite(z)) & jnp.isfinite(new_value) & (new_value <= value)
                    z = jnp.where(keep, z, state.z)
            return z, opt_state, state.lam, state.nu, state.mu, state.inner + 1, state.outer, value, state.last_violation

        z, opt_state, lam, nu, mu, inner, outer, last_value, last_violation = jax.lax.cond(
            inner_done & jnp.logical_not(converged), multipliers, descend, None
        )
        if self.outer_iterations is not None:
            converged = outer >= self.outer_iterations
        bad_step = jnp.logical_not(jnp.all(jnp.isfinite(z)))
        status = jnp.where(converged, OptimiserStatus.converged, OptimiserStatus.running)
        status = jnp.where(finite & bad_step, OptimiserStatus.non_finite, status)
        status = jnp.where(finite, status, OptimiserStatus.non_finite).astype(state.status.dtype)
        stop = status != OptimiserStatus.running
        # A fixed schedule's last multiplier update finishes the run: its state is kept.
        keep_old = stop & jnp.logical_not(converged & (self.outer_iterations is not None))
        new = ALState(
            z=jnp.where(keep_old, state.z, z),
            opt_state=jax.tree.map(lambda a, b: jnp.where(keep_old, a, b), state.opt_state, opt_state),
            lam=jnp.where(keep_old, state.lam, lam), nu=jnp.where(keep_old, state.nu, nu),
            mu=jnp.where(keep_old, state.mu, mu), inner=inner, outer=outer, iteration=state.iteration + 1,
            last_value=last_value, last_violation=last_violation, status=status,
        )
        report = StepReport(z=state.z, objective=f, worst_violation=worst, finite=finite, record=record)
        return freeze_finished(state, new, state.status), report
