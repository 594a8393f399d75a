"""edla_jax: differentiable trajectory analysis and optimisation for atmospheric entry,
descent, landing and ascent, in JAX.

The package is layered (each subpackage's docstring says what it may import): physical
:mod:`~edla_jax.models`; the equations of motion (:mod:`~edla_jax.dynamics`); the
integrators and the problem pytrees (:mod:`~edla_jax.simulation`); the lecture notes'
closed forms (:mod:`~edla_jax.theory`); closed-loop entry guidance
(:mod:`~edla_jax.guidance`); optimisation (:mod:`~edla_jax.optimise`) and Monte
Carlo dispersions (:mod:`~edla_jax.dispersion`); configs (:mod:`~edla_jax.config`), result
files (:mod:`~edla_jax.io`) and figures (:mod:`~edla_jax.plots`); one function per command
on a loaded config (:mod:`~edla_jax.jobs`); the command line (:mod:`~edla_jax.cli`). Beside
the layers, :mod:`~edla_jax.names` holds the names the configs are checked against, free of
JAX, for every layer to use. The names below are the public surface, imported on first use
so that a command pays only for what it runs.

Importing the package turns on float64 (``jax_enable_x64``; when JAX is not imported yet,
as soon as it is, so that the command line's ``--help`` does not start JAX), the one
global setting it changes: entry trajectories span speeds of 10 km/s down to metres per second and
densities over eight decades, and the gradient checks need double precision. Set
``EDLA_JAX_FLOAT32=1`` before importing to keep JAX's float32 default (for large batches on
accelerators).
"""

import importlib as _importlib
import os as _os
import sys as _sys
from importlib.metadata import PackageNotFoundError as _NotFound
from importlib.metadata import version as _version
from typing import TYPE_CHECKING

# JAX itself is not imported here: ``edla-jax --help``, the command line's argument
# parsing and its config checks import this package and must answer without JAX's
# start-up. What must be set on JAX (float64 here; the command line's compile notices)
# is set at once on a JAX imported already, otherwise by a one-shot import hook as soon
# as JAX's own import completes, before any array can be made.

_ON_JAX_IMPORT: list = []  # callbacks waiting for JAX's import, in registration order


class _WhenJaxLoads:
    """A :data:`sys.meta_path` finder that only watches for ``import jax``: it removes
    itself, lets the usual finders locate JAX, and wraps that loader's ``exec_module`` so
    that the waiting callbacks run right after JAX's ``__init__`` has."""

    @classmethod
    def find_spec(cls, fullname, path=None, target=None):
        if fullname != "jax":
            return None
        if cls in _sys.meta_path:
            _sys.meta_path.remove(cls)
        from importlib.util import find_spec

        spec = find_spec("jax")
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run = spec.loader.exec_module  # a loader made for this one import

        def exec_module(module):
            run(module)
            waiting = list(_ON_JAX_IMPORT)
            _ON_JAX_IMPORT.clear()
            for callback in waiting:
                callback(module)

        spec.loader.exec_module = exec_module
        return spec


def on_jax_import(callback) -> None:
    """Call ``callback(jax)`` once JAX is imported: now if it is, else as soon as its
    import completes (callbacks run in the order they were given, once each)."""
    if "jax" in _sys.modules:
        callback(_sys.modules["jax"])
        return
    _ON_JAX_IMPORT.append(callback)
    if _WhenJaxLoads not in _sys.meta_path:
        _sys.meta_path.insert(0, _WhenJaxLoads)


if _os.environ.get("EDLA_JAX_FLOAT32", "") not in ("1", "true", "yes"):
    on_jax_import(lambda jax: jax.config.update("jax_enable_x64", True))

if TYPE_CHECKING:
    from .models import EARTH as EARTH
    from .models import MARS as MARS
    from .models import MOON as MOON
    from .models import USSA1976 as USSA1976
    from .models import AbstractAero as AbstractAero
    from .models import AbstractAtmosphere as AbstractAtmosphere
    from .models import AbstractHeating as AbstractHeating
    from .models import AtmosphereState as AtmosphereState
    from .models import Chapman as Chapman
    from .models import ConstantAero as ConstantAero
    from .models import Exponential as Exponential
    from .models import great_circle_angle_rad as great_circle_angle_rad
    from .models import Isothermal as Isothermal
    from .models import mars_exponential as mars_exponential
    from .models import NoHeating as NoHeating
    from .models import PerturbedAtmosphere as PerturbedAtmosphere
    from .models import Planet as Planet
    from .models import planet_preset as planet_preset
    from .models import PolynomialAero as PolynomialAero
    from .models import PolynomialAlpha as PolynomialAlpha
    from .models import Propulsion as Propulsion
    from .models import ScaledAero as ScaledAero
    from .models import ScaledHeating as ScaledHeating
    from .models import SuttonGraves as SuttonGraves
    from .models import TableAero as TableAero
    from .models import ussa1976 as ussa1976
    from .models import Vacuum as Vacuum
    from .models import Vehicle as Vehicle
    from .dynamics import DYNAMICS_MODELS as DYNAMICS_MODELS
    from .dynamics import inertial_to_relative as inertial_to_relative
    from .dynamics import relative_to_inertial as relative_to_inertial
    from .dynamics import SpecificForce as SpecificForce
    from .simulation import RK4 as RK4
    from .simulation import STATUS_NAMES as STATUS_NAMES
    from .simulation import AbstractOutcome as AbstractOutcome
    from .simulation import AscentProblem as AscentProblem
    from .simulation import AscentSettings as AscentSettings
    from .simulation import AscentStatus as AscentStatus
    from .simulation import constant_controls as constant_controls
    from .simulation import ControlSchedules as ControlSchedules
    from .simulation import delta_v_budget as delta_v_budget
    from .simulation import EntryProblem as EntryProblem
    from .simulation import flight_condition as flight_condition
    from .simulation import FlightCondition as FlightCondition
    from .simulation import FlightOutcome as FlightOutcome
    from .simulation import Guidance as Guidance
    from .simulation import rk4_step as rk4_step
    from .simulation import Schedule as Schedule
    from .simulation import simulate as simulate
    from .simulation import simulate_ascent as simulate_ascent
    from .simulation import simulate_fixed_step as simulate_fixed_step
    from .simulation import SolverSettings as SolverSettings
    from .simulation import Stage as Stage
    from .simulation import Termination as Termination
    from .simulation import Trajectory as Trajectory
    from .simulation import TrajectoryStatus as TrajectoryStatus
    from .theory import PROPELLANTS as PROPELLANTS
    from .theory import entry_theory as entry_theory
    from .theory import equal_stage_staging as equal_stage_staging
    from .theory import ideal_velocity_increment_mps as ideal_velocity_increment_mps
    from .theory import lagrange_staging as lagrange_staging
    from .theory import StagingConstraints as StagingConstraints
    from .theory import StagingSolution as StagingSolution
    from .theory import bounded_lagrange_staging as bounded_lagrange_staging
    from .theory import thrust_to_weight_at_ignition as thrust_to_weight_at_ignition
    from .theory import tsiolkovsky_delta_v_mps as tsiolkovsky_delta_v_mps
    from .theory import two_stage_staging as two_stage_staging
    from .guidance import AbstractGuidanceLaw as AbstractGuidanceLaw
    from .guidance import BankLimits as BankLimits
    from .guidance import CrossrangeCorridor as CrossrangeCorridor
    from .guidance import GuidedFlight as GuidedFlight
    from .guidance import GuidedSimulation as GuidedSimulation
    from .guidance import HeadingCorridor as HeadingCorridor
    from .guidance import onboard_model as onboard_model
    from .guidance import PredictorCorrector as PredictorCorrector
    from .guidance import reference_tracking as reference_tracking
    from .guidance import ReferenceTracking as ReferenceTracking
    from .guidance import simulate_guided as simulate_guided
    from .guidance import Target as Target
    from .optimise import SQP as SQP
    from .optimise import AbstractConstrainedProblem as AbstractConstrainedProblem
    from .optimise import AscentTarget as AscentTarget
    from .optimise import AugmentedLagrangian as AugmentedLagrangian
    from .optimise import BatchProblem as BatchProblem
    from .optimise import BestSoFar as BestSoFar
    from .optimise import build_batch as build_batch
    from .optimise import build_optimisation as build_optimisation
    from .optimise import build_robust as build_robust
    from .optimise import Constraints as Constraints
    from .optimise import Evaluation as Evaluation
    from .optimise import FinalConditions as FinalConditions
    from .optimise import FreeControls as FreeControls
    from .optimise import gradient_staging as gradient_staging
    from .optimise import init_optimisation_state as init_optimisation_state
    from .optimise import ObjectiveTerm as ObjectiveTerm
    from .optimise import optimisation_step as optimisation_step
    from .optimise import OptimisationResult as OptimisationResult
    from .optimise import optimise_ascent as optimise_ascent
    from .optimise import optimise_batch as optimise_batch
    from .optimise import optimise_nominal as optimise_nominal
    from .optimise import optimise_robust as optimise_robust
    from .optimise import OptimiserStatus as OptimiserStatus
    from .optimise import robust_stats as robust_stats
    from .optimise import RobustConstraint as RobustConstraint
    from .optimise import RobustObjective as RobustObjective
    from .optimise import RobustOptimisation as RobustOptimisation
    from .optimise import run_optimisation as run_optimisation
    from .optimise import sample_outcomes as sample_outcomes
    from .optimise import SampleOutcomes as SampleOutcomes
    from .optimise import solve_optimisation as solve_optimisation
    from .optimise import SolverOptions as SolverOptions
    from .optimise import TrajectoryOptimisation as TrajectoryOptimisation
    from .optimise import Transcription as Transcription
    from .optimise import validation_outcomes as validation_outcomes
    from .dispersion import build_dispersion_model as build_dispersion_model
    from .dispersion import DensityPerturbation as DensityPerturbation
    from .dispersion import Dispersion as Dispersion
    from .dispersion import DispersionInputs as DispersionInputs
    from .dispersion import DispersionModel as DispersionModel
    from .dispersion import LogNormal as LogNormal
    from .dispersion import monte_carlo as monte_carlo
    from .dispersion import MonteCarloResult as MonteCarloResult
    from .dispersion import MultivariateNormal as MultivariateNormal
    from .dispersion import nominal_problem as nominal_problem
    from .dispersion import Normal as Normal
    from .dispersion import PercentileStop as PercentileStop
    from .dispersion import TruncatedNormal as TruncatedNormal
    from .dispersion import Uniform as Uniform
    from .config import build_problem as build_problem
    from .config import Config as Config
    from .config import ConfigError as ConfigError
    from .config import load_ascent_config as load_ascent_config
    from .config import load_config as load_config
    from .config import parse_dispersion as parse_dispersion
    from .io import trajectory_arrays as trajectory_arrays
    from .io import trajectory_summary as trajectory_summary
    from .jobs import AscentResult as AscentResult
    from .jobs import BatchResult as BatchResult
    from .jobs import DispersionResult as DispersionResult
    from .jobs import OptimiseResult as OptimiseResult
    from .jobs import RobustResult as RobustResult
    from .jobs import run_ascent as run_ascent
    from .jobs import run_dispersion as run_dispersion
    from .jobs import run_optimise as run_optimise
    from .jobs import run_optimise_batch as run_optimise_batch
    from .jobs import run_robust as run_robust
    from .jobs import run_simulate as run_simulate
    from .jobs import run_staging as run_staging
    from .jobs import SimulationResult as SimulationResult
    from .jobs import StagingResult as StagingResult
    from .jobs import TuningResult as TuningResult
    from .jobs import run_guidance_tuning as run_guidance_tuning

# Each public name and the subpackage it lives in (the same names as above; a test
# keeps the two lists equal).
_SUBPACKAGE_OF = {
    "EARTH": "models",
    "MARS": "models",
    "MOON": "models",
    "USSA1976": "models",
    "AbstractAero": "models",
    "AbstractAtmosphere": "models",
    "AbstractHeating": "models",
    "AtmosphereState": "models",
    "Chapman": "models",
    "ConstantAero": "models",
    "Exponential": "models",
    "great_circle_angle_rad": "models",
    "Isothermal": "models",
    "mars_exponential": "models",
    "NoHeating": "models",
    "PerturbedAtmosphere": "models",
    "Planet": "models",
    "planet_preset": "models",
    "PolynomialAero": "models",
    "PolynomialAlpha": "models",
    "Propulsion": "models",
    "ScaledAero": "models",
    "ScaledHeating": "models",
    "SuttonGraves": "models",
    "TableAero": "models",
    "ussa1976": "models",
    "Vacuum": "models",
    "Vehicle": "models",
    "DYNAMICS_MODELS": "dynamics",
    "inertial_to_relative": "dynamics",
    "relative_to_inertial": "dynamics",
    "SpecificForce": "dynamics",
    "RK4": "simulation",
    "STATUS_NAMES": "simulation",
    "AbstractOutcome": "simulation",
    "AscentProblem": "simulation",
    "AscentSettings": "simulation",
    "AscentStatus": "simulation",
    "constant_controls": "simulation",
    "ControlSchedules": "simulation",
    "delta_v_budget": "simulation",
    "EntryProblem": "simulation",
    "flight_condition": "simulation",
    "FlightCondition": "simulation",
    "FlightOutcome": "simulation",
    "Guidance": "simulation",
    "rk4_step": "simulation",
    "Schedule": "simulation",
    "simulate": "simulation",
    "simulate_ascent": "simulation",
    "simulate_fixed_step": "simulation",
    "SolverSettings": "simulation",
    "Stage": "simulation",
    "Termination": "simulation",
    "Trajectory": "simulation",
    "TrajectoryStatus": "simulation",
    "PROPELLANTS": "theory",
    "entry_theory": "theory",
    "equal_stage_staging": "theory",
    "ideal_velocity_increment_mps": "theory",
    "lagrange_staging": "theory",
    "StagingConstraints": "theory",
    "StagingSolution": "theory",
    "bounded_lagrange_staging": "theory",
    "thrust_to_weight_at_ignition": "theory",
    "tsiolkovsky_delta_v_mps": "theory",
    "two_stage_staging": "theory",
    "AbstractGuidanceLaw": "guidance",
    "BankLimits": "guidance",
    "CrossrangeCorridor": "guidance",
    "GuidedFlight": "guidance",
    "GuidedSimulation": "guidance",
    "HeadingCorridor": "guidance",
    "onboard_model": "guidance",
    "PredictorCorrector": "guidance",
    "reference_tracking": "guidance",
    "ReferenceTracking": "guidance",
    "simulate_guided": "guidance",
    "Target": "guidance",
    "SQP": "optimise",
    "AbstractConstrainedProblem": "optimise",
    "AscentTarget": "optimise",
    "AugmentedLagrangian": "optimise",
    "BatchProblem": "optimise",
    "BestSoFar": "optimise",
    "build_batch": "optimise",
    "build_optimisation": "optimise",
    "build_robust": "optimise",
    "Constraints": "optimise",
    "Evaluation": "optimise",
    "FinalConditions": "optimise",
    "FreeControls": "optimise",
    "gradient_staging": "optimise",
    "init_optimisation_state": "optimise",
    "ObjectiveTerm": "optimise",
    "optimisation_step": "optimise",
    "OptimisationResult": "optimise",
    "optimise_ascent": "optimise",
    "optimise_batch": "optimise",
    "optimise_nominal": "optimise",
    "optimise_robust": "optimise",
    "OptimiserStatus": "optimise",
    "robust_stats": "optimise",
    "RobustConstraint": "optimise",
    "RobustObjective": "optimise",
    "RobustOptimisation": "optimise",
    "run_optimisation": "optimise",
    "sample_outcomes": "optimise",
    "SampleOutcomes": "optimise",
    "solve_optimisation": "optimise",
    "SolverOptions": "optimise",
    "TrajectoryOptimisation": "optimise",
    "Transcription": "optimise",
    "validation_outcomes": "optimise",
    "build_dispersion_model": "dispersion",
    "DensityPerturbation": "dispersion",
    "Dispersion": "dispersion",
    "DispersionInputs": "dispersion",
    "DispersionModel": "dispersion",
    "LogNormal": "dispersion",
    "monte_carlo": "dispersion",
    "MonteCarloResult": "dispersion",
    "MultivariateNormal": "dispersion",
    "nominal_problem": "dispersion",
    "Normal": "dispersion",
    "PercentileStop": "dispersion",
    "TruncatedNormal": "dispersion",
    "Uniform": "dispersion",
    "build_problem": "config",
    "Config": "config",
    "ConfigError": "config",
    "load_ascent_config": "config",
    "load_config": "config",
    "parse_dispersion": "config",
    "trajectory_arrays": "io",
    "trajectory_summary": "io",
    "AscentResult": "jobs",
    "BatchResult": "jobs",
    "DispersionResult": "jobs",
    "OptimiseResult": "jobs",
    "RobustResult": "jobs",
    "run_ascent": "jobs",
    "run_dispersion": "jobs",
    "run_optimise": "jobs",
    "run_optimise_batch": "jobs",
    "run_robust": "jobs",
    "run_simulate": "jobs",
    "run_staging": "jobs",
    "SimulationResult": "jobs",
    "StagingResult": "jobs",
    "TuningResult": "jobs",
    "run_guidance_tuning": "jobs",
}

__all__ = sorted(_SUBPACKAGE_OF)


def __getattr__(name: str):
    try:
        subpackage = _SUBPACKAGE_OF[name]
    except KeyError:
        raise AttributeError(f"module 'edla_jax' has no attribute {name!r}") from None
    value = getattr(_importlib.import_module(f".{subpackage}", __name__), name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__():
    return sorted(set(globals()) | set(_SUBPACKAGE_OF))


try:
    __version__ = _version("edla_jax")
except _NotFound:  # running from a source tree that was not installed
    __version__ = "0.0.0"
