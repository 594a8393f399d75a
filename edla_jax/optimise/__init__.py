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
"""

from . import robust_stats as robust_stats
from . import solvers as solvers
from .ascent import ASCENT_METHODS as ASCENT_METHODS
from .ascent import FREE_PARAMETERS as FREE_PARAMETERS
from .ascent import AscentOptimisation as AscentOptimisation
from .ascent import AscentTarget as AscentTarget
from .ascent import AscentTargetProblem as AscentTargetProblem
from .ascent import optimise_ascent as optimise_ascent
from .ascent import terminal_residuals as terminal_residuals
from .batch import BATCH_KEYS as BATCH_KEYS
from .batch import HISTORY_COLUMNS as HISTORY_COLUMNS
from .batch import BatchProblem as BatchProblem
from .batch import BatchRun as BatchRun
from .batch import bucket_size as bucket_size
from .batch import build_batch as build_batch
from .batch import evaluate_members as evaluate_members
from .batch import init_members as init_members
from .batch import MemberEvaluation as MemberEvaluation
from .batch import optimise_batch as optimise_batch
from .batch import solve_member as solve_member
from .batch import solve_members as solve_members
from .batch import step_members as step_members
from .batch import step_subset as step_subset
from .guidance_tuning import TUNABLE_PARAMETERS as TUNABLE_PARAMETERS
from .guidance_tuning import GuidanceTuning as GuidanceTuning
from .guidance_tuning import build_guidance_tuning as build_guidance_tuning
from .guidance_tuning import tune_guidance as tune_guidance
from .nominal import FINAL_CONDITION_NAMES as FINAL_CONDITION_NAMES
from .nominal import build_optimisation as build_optimisation
from .nominal import FreeNodes as FreeNodes
from .nominal import NominalInfo as NominalInfo
from .nominal import OptimisationResult as OptimisationResult
from .nominal import optimise_nominal as optimise_nominal
from .nominal import run_optimisation as run_optimisation
from .nominal import TrajectoryOptimisation as TrajectoryOptimisation
from .robust import DEFAULT_STATE_FORM as DEFAULT_STATE_FORM
from .robust import OUTCOMES as OUTCOMES
from .robust import QP_RELAXATION_WEIGHT as QP_RELAXATION_WEIGHT
from .robust import build_robust as build_robust
from .robust import optimise_robust as optimise_robust
from .robust import outcomes_of as outcomes_of
from .robust import RobustConstraint as RobustConstraint
from .robust import RobustInfo as RobustInfo
from .robust import RobustObjective as RobustObjective
from .robust import RobustOptimisation as RobustOptimisation
from .robust import SampleOutcomes as SampleOutcomes
from .robust import sample_outcomes as sample_outcomes
from .robust import validation_outcomes as validation_outcomes
from .solvers import INNER_METHODS as INNER_METHODS
from .solvers import METHODS as METHODS
from .solvers import SQP as SQP
from .solvers import AbstractConstrainedProblem as AbstractConstrainedProblem
from .solvers import AbstractSolver as AbstractSolver
from .solvers import ALState as ALState
from .solvers import AugmentedLagrangian as AugmentedLagrangian
from .solvers import BestIterate as BestIterate
from .solvers import BestSoFar as BestSoFar
from .solvers import BestSoFarState as BestSoFarState
from .solvers import Evaluation as Evaluation
from .solvers import finish as finish
from .solvers import History as History
from .solvers import init_optimisation_state as init_optimisation_state
from .solvers import interior_point_qp as interior_point_qp
from .solvers import qp_residual as qp_residual
from .solvers import relaxed_qp as relaxed_qp
from .solvers import optimisation_step as optimisation_step
from .solvers import OptimiserStatus as OptimiserStatus
from .solvers import restart as restart
from .solvers import run_steps as run_steps
from .solvers import scan_steps as scan_steps
from .solvers import solve_optimisation as solve_optimisation
from .solvers import SolverOptions as SolverOptions
from .solvers import SQPState as SQPState
from .solvers import StepReport as StepReport
from .solvers import StepRun as StepRun
from .solvers import strongly_typed as strongly_typed
from .solvers import update_best as update_best
from .solvers import with_status as with_status
from .solvers import worst_violation as worst_violation
from .specs import FINAL_CONDITIONS as FINAL_CONDITIONS
from .specs import OBJECTIVE_KINDS as OBJECTIVE_KINDS
from .specs import PATH_LIMITS as PATH_LIMITS
from .specs import PEAK_KINDS as PEAK_KINDS
from .specs import Constraints as Constraints
from .specs import FinalConditions as FinalConditions
from .specs import FreeControls as FreeControls
from .specs import ObjectiveTerm as ObjectiveTerm
from .specs import Transcription as Transcription
from .staging import gradient_staging as gradient_staging
from .staging import StagingProblem as StagingProblem
from .transcription import PATH_ROWS as PATH_ROWS
from .transcription import adaptive_outcome as adaptive_outcome
from .transcription import extended_field as extended_field
from .transcription import fixed_step_jacobian as fixed_step_jacobian
from .transcription import fixed_step_outcome as fixed_step_outcome
from .transcription import time_schedules as time_schedules
from .transcription import TranscribedFlight as TranscribedFlight
