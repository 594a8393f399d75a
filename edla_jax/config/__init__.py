"""Configs: TOML files parsed once into validated tables (pydantic, one-line errors
naming the file and the key), and the library objects those tables describe: the entry
problem, the optimisation specs, the dispersion, the closed-loop guidance and its tuning,
the robust and batched problems, the ascent and staging inputs.

This is the one place that knows TOML and pydantic. It may import every numeric layer
(:mod:`edla_jax.models` ... :mod:`edla_jax.dispersion`); never the files, plots or command
line. The schemas and their checks import none of them (the names they check against
come from :mod:`edla_jax.names`): a config is read and validated without starting JAX, and
each builder imports the numeric modules it builds from where it builds.
"""

from .ascent import AscentFileConfig as AscentFileConfig
from .ascent import build_ascent_problem as build_ascent_problem
from .ascent import build_ascent_target as build_ascent_target
from .ascent import load_ascent_config as load_ascent_config
from .ascent import parse_ascent_config as parse_ascent_config
from .ascent import build_staging_constraints as build_staging_constraints
from .ascent import require_staging as require_staging
from .ascent import stage_isp_s as stage_isp_s
from .ascent import stage_structural_ratios as stage_structural_ratios
from .batch import MAX_MEMBERS as MAX_MEMBERS
from .batch import BatchSpec as BatchSpec
from .batch import batch_problem_of as batch_problem_of
from .batch import build_batch_problem as build_batch_problem
from .batch import parse_batch as parse_batch
from .dispersion import DispersionSpec as DispersionSpec
from .dispersion import config_nominal_inputs as config_nominal_inputs
from .dispersion import dispersion_of as dispersion_of
from .dispersion import limits_of as limits_of
from .dispersion import model_of as model_of
from .dispersion import parse_dispersion as parse_dispersion
from .dispersion import read_dispersion_spec as read_dispersion_spec
from .dispersion import stop_rule_of as stop_rule_of
from .dispersion import success_codes_of as success_codes_of
from .entry import MAX_SAVED_POINTS as MAX_SAVED_POINTS
from .entry import Config as Config
from .entry import aero_of as aero_of
from .entry import build_aero as build_aero
from .entry import build_atmosphere as build_atmosphere
from .entry import build_controls as build_controls
from .entry import build_heating as build_heating
from .entry import build_initial_state as build_initial_state
from .entry import build_planet as build_planet
from .entry import build_problem as build_problem
from .entry import build_termination as build_termination
from .entry import build_vehicle as build_vehicle
from .entry import build_wind as build_wind
from .entry import initial_altitude_m as initial_altitude_m
from .entry import load_config as load_config
from .entry import parse_config as parse_config
from .entry import resolved as resolved
from .errors import ConfigError as ConfigError
from .files import read_toml as read_toml
from .guidance import GUIDANCE_LAWS as GUIDANCE_LAWS
from .guidance import GuidanceConfig as GuidanceConfig
from .guidance import guidance_of as guidance_of
from .guidance import guidance_target as guidance_target
from .guidance import parse_guidance as parse_guidance
from .guidance import read_guidance as read_guidance
from .guidance import resolved_guidance as resolved_guidance
from .optimise import FINAL_KEYS as FINAL_KEYS
from .optimise import OptimisationSpec as OptimisationSpec
from .optimise import OptimiseSetup as OptimiseSetup
from .optimise import optimisation_of as optimisation_of
from .optimise import optimisation_spec as optimisation_spec
from .optimise import read_optimise_tables as read_optimise_tables
from .optimise import solver_options as solver_options
from .phases import ENTRY_PHASE as ENTRY_PHASE
from .phases import MAX_PHASES as MAX_PHASES
from .phases import build_phased_problem as build_phased_problem
from .phases import parse_phases as parse_phases
from .robust import RobustSpec as RobustSpec
from .robust import build_robust_problem as build_robust_problem
from .robust import model_with_seed as model_with_seed
from .robust import read_robust_spec as read_robust_spec
from .robust import robust_dt_s as robust_dt_s
from .robust import robust_options as robust_options
from .robust import robust_statistics as robust_statistics
from .robust import target_deg as target_deg
from .tuning import CONFIG_PARAMETERS as CONFIG_PARAMETERS
from .tuning import TuningConfig as TuningConfig
from .tuning import TuningSetup as TuningSetup
from .tuning import parse_tuning as parse_tuning
from .tuning import resolved_values as resolved_values
from .tuning import tuned_guidance_table as tuned_guidance_table
from .schema import MAX_BATCH_SIZE as MAX_BATCH_SIZE
from .schema import MAX_ITERATIONS as MAX_ITERATIONS
from .schema import MAX_RK4_STEPS as MAX_RK4_STEPS
from .schema import MAX_SAMPLES as MAX_SAMPLES
from .schema import MAX_SEED as MAX_SEED
from .schema import MAX_STEP_BUDGET as MAX_STEP_BUDGET
from .schema import validate_model as validate_model
