"""Solvers apart from problems: the augmented Lagrangian, SQP and its QP, the best-iterate
wrapper, and the drivers that run them.

A solver sees only the :class:`AbstractConstrainedProblem` interface (objective, constraint
rows, their Jacobian, bounds); it holds no reference to what the problem is. This
subpackage may import :mod:`edla_jax.simulation` (for the status enumeration base) and
nothing above it.
"""

from .augmented_lagrangian import INNER_METHODS as INNER_METHODS
from .augmented_lagrangian import ALState as ALState
from .augmented_lagrangian import AugmentedLagrangian as AugmentedLagrangian
from .base import AbstractConstrainedProblem as AbstractConstrainedProblem
from .base import AbstractSolver as AbstractSolver
from .base import BestIterate as BestIterate
from .base import BestSoFar as BestSoFar
from .base import BestSoFarState as BestSoFarState
from .base import Evaluation as Evaluation
from .base import OptimiserStatus as OptimiserStatus
from .base import StepReport as StepReport
from .base import strongly_typed as strongly_typed
from .base import update_best as update_best
from .base import worst_violation as worst_violation
from .driver import History as History
from .driver import StepRun as StepRun
from .driver import finish as finish
from .driver import init_optimisation_state as init_optimisation_state
from .driver import optimisation_step as optimisation_step
from .driver import restart as restart
from .driver import run_steps as run_steps
from .driver import scan_steps as scan_steps
from .driver import solve_optimisation as solve_optimisation
from .driver import with_status as with_status
from .qp import interior_point_qp as interior_point_qp
from .qp import qp_residual as qp_residual
from .qp import relaxed_qp as relaxed_qp
from .sqp import SQP as SQP
from .sqp import SQPState as SQPState
from .options import METHODS as METHODS
from .options import SolverOptions as SolverOptions
