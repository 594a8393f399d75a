"""One options object for the project's solvers, and the solver it describes."""

from __future__ import annotations

import math

import equinox as eqx

from .base import BestSoFar
from .sqp import SQP

__all__ = ["METHODS", "SolverOptions"]

METHODS = ("sqp", "lbfgs", "adam")


class SolverOptions(eqx.Module):
    """Which solver and its settings (static: they shape the compiled step).

    Attributes:
        method: ``"sqp"`` (:class:`SQP`), or the inner solver of the
            :class:`AugmentedLagrangian`: ``"lbfgs"`` or ``"adam"``.
        inner_iterations: augmented Lagrangian: inner steps between multiplier updates.
        constraint_tolerance: largest scaled violation that counts as feasible.
        gradient_tolerance: gradient (KKT residual) max norm of a converged point.
        objective_tolerance: relative objective change that counts as stalled.
        penalty_initial, penalty_growth, penalty_max: the augmented Lagrangian's mu.
        learning_rate: Adam's step.
        memory_size: L-BFGS's memory.
        trust_radius: SQP: the step box ``|d_i| <= trust_radius`` in the decision vector's
            units (rad for control nodes).
        qp_relaxation_weight: SQP: the weight of the relaxed QP's slacks where the
            linearised constraints cannot be met inside the box (0: none; see
            :class:`SQP`).
    """

    method: str = eqx.field(static=True, default="lbfgs")
    inner_iterations: int = eqx.field(static=True, default=60)
    constraint_tolerance: float = eqx.field(static=True, default=1e-4)
    gradient_tolerance: float = eqx.field(static=True, default=1e-7)
    objective_tolerance: float = eqx.field(static=True, default=1e-12)
    penalty_initial: float = eqx.field(static=True, default=10.0)
    penalty_growth: float = eqx.field(static=True, default=10.0)
    penalty_max: float = eqx.field(static=True, default=1e8)
    learning_rate: float = eqx.field(static=True, default=1e-2)
    memory_size: int = eqx.field(static=True, default=10)
    trust_radius: float = eqx.field(static=True, default=1.0)
    qp_relaxation_weight: float = eqx.field(static=True, default=0.0)

    def __check_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"SolverOptions: method must be one of {METHODS}, got {self.method!r}")
        for name in ("constraint_tolerance", "gradient_tolerance", "penalty_initial", "penalty_max", "learning_rate",
                     "trust_radius"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"SolverOptions: {name} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(self.qp_relaxation_weight) and self.qp_relaxation_weight >= 0):
            raise ValueError(f"SolverOptions: qp_relaxation_weight must be a finite number >= 0, got "
                             f"{self.qp_relaxation_weight!r}")
        if not self.penalty_growth >= 1.0:
            raise ValueError(f"SolverOptions: penalty_growth must be >= 1, got {self.penalty_growth!r}")

    def solver(self) -> BestSoFar:
        """The solver these options describe, keeping its best iterate."""
        if self.method == "sqp":
            return BestSoFar(SQP(constraint_tolerance=self.constraint_tolerance, gradient_tolerance=self.gradient_tolerance,
                                 objective_tolerance=self.objective_tolerance, trust_radius=self.trust_radius,
                                 relaxation_weight=self.qp_relaxation_weight))
        from .augmented_lagrangian import AugmentedLagrangian  # here: an SQP run does not import optax

        return BestSoFar(AugmentedLagrangian(
            method=self.method, inner_iterations=self.inner_iterations, constraint_tolerance=self.constraint_tolerance,
            gradient_tolerance=self.gradient_tolerance, objective_tolerance=self.objective_tolerance,
            penalty_initial=self.penalty_initial, penalty_growth=self.penalty_growth, penalty_max=self.penalty_max,
            learning_rate=self.learning_rate, memory_size=self.memory_size,
        ))
