"""Gradient-based optimal staging (lecture notes §3.5) on the project's augmented Lagrangian.

The exact optimum of §3.5 is :func:`edla_jax.theory.lagrange_staging`; here the same
problem, ``min J(mu) = log w_tot,1`` subject to ``sum g0 Isp_i log mu_i = dv``, is solved
by the gradient method a user would reach for when the closed form does not apply: the
mass ratios are parametrised inside their feasible box ``1 < mu_i < 1/beta_i``
(``mu_i = 1 + (1/beta_i - 1) sigmoid(z_i)``) and the scaled constraint
``c = phi/dv`` enters the :class:`~edla_jax.optimise.AugmentedLagrangian` with a fixed
penalty weight: a pure quadratic penalty would stop short of the constraint by O(1/rho);
the multiplier updates remove that bias, so the optimum is reached to the solver's
precision, and the final multiplier estimates lambda. Optional design limits
(:class:`~edla_jax.theory.StagingConstraints`: thrust-to-weight at each ignition, stage
masses) are the inequality rows of the same augmented Lagrangian.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ..models.constants import G0_STANDARD_MPS2
from ..theory import StagingConstraints, StagingSolution, log_total_to_payload, staging_solution
from .solvers import AbstractConstrainedProblem, AugmentedLagrangian, Evaluation, scan_steps

__all__ = ["StagingProblem", "gradient_staging"]


class StagingProblem(AbstractConstrainedProblem):
    """§3.5's staging problem in the unbounded coordinate ``z`` (one entry per stage), with
    the optional design limits ``constraints`` as inequality rows."""

    delta_v_mps: Array
    exhaust_velocity_mps: Array
    structural_ratio: Array
    constraints: StagingConstraints | None = None

    def mass_ratios(self, z: Array) -> Array:
        """``mu(z)``: 1 <= mu <= 1/beta for every z, so the optimiser never leaves the box."""
        return 1.0 + (1.0 / self.structural_ratio - 1.0) * jnp.sin(z) ** 2

    def initial_z(self) -> Array:
        # Equal Delta-v per stage, mu_i = exp(Dv/(n c_i)), clipped into the box.
        c, beta = self.exhaust_velocity_mps, self.structural_ratio
        n = c.shape[0]
        mu0 = jnp.clip(jnp.exp(self.delta_v_mps / (n * c)), 1.0 + 1e-6, (1.0 - 1e-6) / beta)
        frac = (mu0 - 1.0) / (1.0 / beta - 1.0)
        return jnp.arcsin(jnp.sqrt(frac))

    def num_equalities(self) -> int:
        return 1

    def evaluate(self, z: Array) -> Evaluation:
        mu = self.mass_ratios(z)
        constraint = (jnp.sum(self.exhaust_velocity_mps * jnp.log(mu)) - self.delta_v_mps) / self.delta_v_mps
        objective = log_total_to_payload(mu, self.structural_ratio)
        rows = jnp.zeros(0) if self.constraints is None else self.constraints.rows(mu, self.structural_ratio)
        return Evaluation(objective=objective, equalities=constraint[None], inequalities=rows,
                          ok=jnp.isfinite(objective), info=None)

    def constraint_names(self) -> list[str]:
        return ([] if self.constraints is None else self.constraints.row_names()) + ["delta_v"]


def gradient_staging(
    delta_v_mps: ArrayLike,
    isp_s: ArrayLike,
    structural_ratio: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
    method: str = "lbfgs",
    penalty_weight: float = 100.0,
    outer_iterations: int = 24,
    inner_iterations: int = 200,
    learning_rate: float = 0.05,
    constraints: StagingConstraints | None = None,
) -> StagingSolution:
    """Gradient-based staging: the augmented Lagrangian minimises J(mu) under the Δv constraint
    (and the design limits ``constraints``, when given).

    Each outer iteration runs ``inner_iterations`` steps of the inner solver on
    ``J + nu c + (rho/2) c^2`` (``rho = penalty_weight``, ``c = phi/dv``), keeping a step
    only when it does not raise it, then sets ``nu <- nu + rho c``; the start is equal stage
    Δv's. The multiplier reported is ``lambda = nu/dv`` (s/m).

    Args:
        delta_v_mps: required Δv, m/s. isp_s, structural_ratio: (n,) per stage.
        method: ``"lbfgs"`` (optax L-BFGS with its zoom line search; converges to machine
            precision) or ``"adam"`` (``learning_rate``; slower, less precise).
        constraints: bounds on thrust-to-weight at ignition and on stage masses
            (:class:`~edla_jax.theory.StagingConstraints`); the result's ``feasible`` does
            not check them (:meth:`edla_jax.theory.StagingConstraints.rows` does).
    """
    if method not in ("lbfgs", "adam"):
        raise ValueError(f"method: expected 'lbfgs' or 'adam', got {method!r}")
    isp = jnp.atleast_1d(jnp.asarray(isp_s, float))
    beta = jnp.atleast_1d(jnp.asarray(structural_ratio, float))
    dv = jnp.asarray(delta_v_mps, float)
    problem = StagingProblem(delta_v_mps=dv, exhaust_velocity_mps=jnp.asarray(g0_mps2, float) * isp,
                             structural_ratio=beta, constraints=constraints)
    solver = AugmentedLagrangian(
        method=method, inner_iterations=inner_iterations, outer_iterations=outer_iterations,
        penalty_initial=penalty_weight, penalty_growth=1.0, monotone=True, learning_rate=learning_rate,
        max_linesearch_steps=20, constraint_tolerance=1e-12,
    )
    state = _solve(problem, solver, outer_iterations * (inner_iterations + 1))
    return staging_solution(problem.mass_ratios(state.z), beta, isp, state.lam[0] / dv, g0_mps2)


def _scan_solve(problem: StagingProblem, solver: AugmentedLagrangian, steps: int):
    # optax's L-BFGS mixes int32 and int64 indices: standard promotion for its trace.
    with jax.numpy_dtype_promotion("standard"):
        return scan_steps(problem, solver, steps)[0]


_scan_solve_jit = eqx.filter_jit(_scan_solve)


def _solve(problem: StagingProblem, solver: AugmentedLagrangian, steps: int):
    """The solver's ``steps`` iterations as one program, kept where the command line keeps
    executables (a repeated ``edla-jax staging`` loads it instead of tracing the solver)."""
    from ..simulation.executable_cache import call_cached

    return call_cached(functools.partial(_scan_solve, steps=steps), lambda p, s: _scan_solve_jit(p, s, steps),
                       problem, solver, name="staging-solve", extra=f"steps={int(steps)}")
