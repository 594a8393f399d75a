"""Optimisation: solvers apart from problems (:mod:`.solvers`: the augmented Lagrangian,
SQP and its QP, the best-iterate wrapper, the drivers), the transcriptions of an entry
flight, and the problems built on them: the nominal entry problem, the robust problem on
dispersion statistics (:mod:`.robust_stats`: differentiable statistics), the batched
problem, the ascent to a target orbit and gradient-based staging.

Every problem is a pytree built from objects a user makes in code; every job returns a
result object. This layer may import :mod:`edla_jax.models`, :mod:`edla_jax.dynamics`,
:mod:`edla_jax.simulation`, :mod:`edla_jax.theory`, :mod:`edla_jax.guidance` (whose laws
a robust tuning flies) and :mod:`edla_jax.dispersion` (whose models the robust and
batched problems sample and write); never the config, files, plots
or the command line.

Each name is imported from its module on first use (``solvers`` and ``robust_stats`` are
the submodules themselves), so that a command loads the problem it solves and not the
imports of the others: the batched and robust problems' dispersion layer, the staging's
theory.
"""

from ..lazy_imports import lazy_attributes

_MODULES = {
    "ASCENT_METHODS": "ascent",
    "FREE_PARAMETERS": "ascent",
    "AscentOptimisation": "ascent",
    "AscentTarget": "ascent",
    "AscentTargetProblem": "ascent",
    "optimise_ascent": "ascent",
    "terminal_residuals": "ascent",
    "BATCH_KEYS": "batch",
    "HISTORY_COLUMNS": "batch",
    "BatchProblem": "batch",
    "BatchRun": "batch",
    "bucket_size": "batch",
    "build_batch": "batch",
    "evaluate_members": "batch",
    "init_members": "batch",
    "MemberEvaluation": "batch",
    "optimise_batch": "batch",
    "solve_member": "batch",
    "solve_members": "batch",
    "step_members": "batch",
    "step_subset": "batch",
    "TUNABLE_PARAMETERS": "guidance_tuning",
    "GuidanceTuning": "guidance_tuning",
    "build_guidance_tuning": "guidance_tuning",
    "tune_guidance": "guidance_tuning",
    "FINAL_CONDITION_NAMES": "nominal",
    "build_optimisation": "nominal",
    "FreeNodes": "nominal",
    "NominalInfo": "nominal",
    "OptimisationResult": "nominal",
    "optimise_nominal": "nominal",
    "run_optimisation": "nominal",
    "TrajectoryOptimisation": "nominal",
    "DEFAULT_STATE_FORM": "robust",
    "OUTCOMES": "robust",
    "QP_RELAXATION_WEIGHT": "robust",
    "build_robust": "robust",
    "optimise_robust": "robust",
    "outcomes_of": "robust",
    "RobustConstraint": "robust",
    "RobustInfo": "robust",
    "RobustObjective": "robust",
    "RobustOptimisation": "robust",
    "SampleOutcomes": "robust",
    "sample_outcomes": "robust",
    "validation_outcomes": "robust",
    "INNER_METHODS": "solvers",
    "METHODS": "solvers",
    "SQP": "solvers",
    "AbstractConstrainedProblem": "solvers",
    "AbstractSolver": "solvers",
    "ALState": "solvers",
    "AugmentedLagrangian": "solvers",
    "BestIterate": "solvers",
    "BestSoFar": "solvers",
    "BestSoFarState": "solvers",
    "Evaluation": "solvers",
    "finish": "solvers",
    "History": "solvers",
    "init_optimisation_state": "solvers",
    "interior_point_qp": "solvers",
    "qp_residual": "solvers",
    "relaxed_qp": "solvers",
    "optimisation_step": "solvers",
    "OptimiserStatus": "solvers",
    "restart": "solvers",
    "run_steps": "solvers",
    "scan_steps": "solvers",
    "solve_optimisation": "solvers",
    "SolverOptions": "solvers",
    "SQPState": "solvers",
    "StepReport": "solvers",
    "StepRun": "solvers",
    "strongly_typed": "solvers",
    "update_best": "solvers",
    "with_status": "solvers",
    "worst_violation": "solvers",
    "FINAL_CONDITIONS": "specs",
    "OBJECTIVE_KINDS": "specs",
    "PATH_LIMITS": "specs",
    "PEAK_KINDS": "specs",
    "Constraints": "specs",
    "FinalConditions": "specs",
    "FreeControls": "specs",
    "ObjectiveTerm": "specs",
    "Transcription": "specs",
    "gradient_staging": "staging",
    "StagingProblem": "staging",
    "PATH_ROWS": "transcription",
    "adaptive_outcome": "transcription",
    "extended_field": "transcription",
    "fixed_step_jacobian": "transcription",
    "fixed_step_outcome": "transcription",
    "time_schedules": "transcription",
    "TranscribedFlight": "transcription",
}

_SUBMODULES = ("robust_stats", "solvers",)

__all__ = sorted([*_MODULES, *_SUBMODULES])


__getattr__, __dir__ = lazy_attributes(__name__, _MODULES, _SUBMODULES)
