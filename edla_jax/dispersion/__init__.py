"""Monte Carlo dispersions: what is dispersed (distributions, correlated groups, an
altitude-correlated density perturbation), its application to an entry problem
(common random numbers: sample ``i`` depends on its index only), the sharded, streamed
batch runner, and the statistics of the outcomes.

This layer may import :mod:`edla_jax.models`, :mod:`edla_jax.dynamics`,
:mod:`edla_jax.simulation`, :mod:`edla_jax.theory` and :mod:`edla_jax.guidance` (a guided
dispersion flies its law per sample); never :mod:`edla_jax.optimise`.
"""

from . import statistics as statistics
from .density_profile import DensityProfileModel as DensityProfileModel
from .distributions import DISTRIBUTIONS as DISTRIBUTIONS
from .distributions import DensityPerturbation as DensityPerturbation
from .distributions import WindPerturbation as WindPerturbation
from .distributions import Dispersion as Dispersion
from .distributions import DistributionKind as DistributionKind
from .distributions import LogNormal as LogNormal
from .distributions import MultivariateNormal as MultivariateNormal
from .distributions import Normal as Normal
from .distributions import TruncatedNormal as TruncatedNormal
from .distributions import Uniform as Uniform
from ..simulation.executable_cache import cache_directory as cache_directory
from ..simulation.executable_cache import call_cached as call_cached
from ..simulation.executable_cache import compile_cached as compile_cached
from .model import DISPERSIBLE_KEYS as DISPERSIBLE_KEYS
from .model import INITIAL_KEYS as INITIAL_KEYS
from .model import NODE_KEY as NODE_KEY
from .model import POSITIVE_KEYS as POSITIVE_KEYS
from .model import DispersionInputs as DispersionInputs
from .model import DispersionKeyError as DispersionKeyError
from .model import DispersionModel as DispersionModel
from .model import build_dispersion_model as build_dispersion_model
from .model import nominal_inputs as nominal_inputs
from .model import nominal_problem as nominal_problem
from .model import success_statuses as success_statuses
from .monte_carlo import FAILURE_KINDS as FAILURE_KINDS
from .monte_carlo import FINAL_NAMES as FINAL_NAMES
from .monte_carlo import OUTCOME_LIMITS as OUTCOME_LIMITS
from .monte_carlo import GUIDED_OUTCOMES as GUIDED_OUTCOMES
from .monte_carlo import OUTCOME_NAMES as OUTCOME_NAMES
from .monte_carlo import SCALAR_OUTCOMES as SCALAR_OUTCOMES
from .monte_carlo import MonteCarloResult as MonteCarloResult
from .monte_carlo import PercentileStop as PercentileStop
from .monte_carlo import envelope_levels_mps as envelope_levels_mps
from .monte_carlo import failure_kind as failure_kind
from .monte_carlo import monte_carlo as monte_carlo
from .monte_carlo import outcome_columns as outcome_columns
from .monte_carlo import summarise as summarise
from .runner import ACCELERATOR_LANES as ACCELERATOR_LANES
from .runner import CPU_LANES as CPU_LANES
from .batches import Batch as Batch
from .runner import RunRecord as RunRecord
from .runner import SharedFixedStepBatches as SharedFixedStepBatches
from .runner import default_lanes as default_lanes
from .runner import first_crossing as first_crossing
from .runner import make_batch_function as make_batch_function
from .runner import outcome_of_trajectory as outcome_of_trajectory
from .runner import outcomes_for_inputs as outcomes_for_inputs
from .runner import run_samples as run_samples
from .runner import guided_outcome as guided_outcome
from .runner import navigation_error as navigation_error
from .runner import sample_outcome as sample_outcome
from .reference import nominal_outcome as nominal_outcome
from .reference import reference_outcome as reference_outcome
from .reference import reference_outcomes as reference_outcomes
from .step_selection import StepChoice as StepChoice
from .step_selection import choose_rk4_step as choose_rk4_step
from .statistics import PERCENTILES as PERCENTILES
from .statistics import describe as describe
from .statistics import downrange_crossrange_m as downrange_crossrange_m
from .statistics import ellipse_outline_m as ellipse_outline_m
from .statistics import exceedance as exceedance
from .statistics import footprint_ellipse as footprint_ellipse
from .statistics import lonlat_of_downrange_crossrange as lonlat_of_downrange_crossrange
from .statistics import percentile_interval as percentile_interval
from .statistics import percentile_intervals as percentile_intervals
from .statistics import percentile_stop_rule as percentile_stop_rule
