"""Solvers apart from problems: the augmented Lagrangian, SQP and its QP, the best-iterate
wrapper, and the drivers that run them.

A solver sees only the :class:`AbstractConstrainedProblem` interface (objective, constraint
rows, their Jacobian, bounds); it holds no reference to what the problem is. This
subpackage may import :mod:`edla_jax.simulation` (for the status enumeration base) and
nothing above it.

Each name is imported from its module on first use, so that a run of SQP does not import
the augmented Lagrangian's optax and optimistix.
"""

from ...lazy_imports import lazy_attributes

_MODULES = {
    "INNER_METHODS": "augmented_lagrangian",
    "ALState": "augmented_lagrangian",
    "AugmentedLagrangian": "augmented_lagrangian",
    "AbstractConstrainedProblem": "base",
    "AbstractSolver": "base",
    "BestIterate": "base",
    "BestSoFar": "base",
    "BestSoFarState": "base",
    "Evaluation": "base",
    "OptimiserStatus": "base",
    "StepReport": "base",
    "strongly_typed": "base",
    "update_best": "base",
    "worst_violation": "base",
    "History": "driver",
    "StepRun": "driver",
    "finish": "driver",
    "init_optimisation_state": "driver",
    "optimisation_step": "driver",
    "restart": "driver",
    "run_steps": "driver",
    "scan_steps": "driver",
    "solve_optimisation": "driver",
    "with_status": "driver",
    "interior_point_qp": "qp",
    "qp_residual": "qp",
    "relaxed_qp": "qp",
    "SQP": "sqp",
    "SQPState": "sqp",
    "METHODS": "options",
    "SolverOptions": "options",
}

__all__ = sorted(_MODULES)


__getattr__, __dir__ = lazy_attributes(__name__, _MODULES)
