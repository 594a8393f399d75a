"""edla_jax: differentiable trajectory analysis and optimisation for atmospheric entry,
descent, landing and ascent, in JAX.

Importing the package turns on float64 (``jax_enable_x64``): entry trajectories span
speeds of 10 km/s down to metres per second and densities over eight decades, and the
gradient checks need double precision. Set ``EDLA_JAX_FLOAT32=1`` before importing to
keep JAX's float32 default (for large batches on accelerators).
"""

import os as _os
from importlib.metadata import PackageNotFoundError as _NotFound
from importlib.metadata import version as _version


def _one_cpu_device_per_core_for_the_dispersion_command() -> None:
    # `edla-jax dispersion` shards its batches over jax.devices(). On a CPU, XLA makes one
    # device, and runs a device's program on one core, so without this a dispersion uses
    # one core of many. The count must be set before JAX's backend starts, which the
    # package's presets do at import: hence here, only for that console command, and only
    # when the user has not chosen a count (XLA_FLAGS) themselves. Other devices (GPUs)
    # are unaffected by the flag.
    import sys

    argv = sys.argv
    if len(argv) < 2 or _os.path.basename(argv[0]) not in ("edla-jax", "edla-jax.exe") or argv[1] != "dispersion":
        return
    flags = _os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    try:
        cores = len(_os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = _os.cpu_count() or 1
    _os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={cores}".strip()


_one_cpu_device_per_core_for_the_dispersion_command()

import jax as _jax  # noqa: E402  (after the device count above)

if _os.environ.get("EDLA_JAX_FLOAT32", "") not in ("1", "true", "yes"):
    _jax.config.update("jax_enable_x64", True)

# Public names -> (module, attribute), imported on first use (PEP 562): the console
# commands import only what they run (the whole package costs ~0.8 s more at start).
_PUBLIC = {
    "entry_theory": ("entry_theory", None),  # chapter 2 closed forms (a namespace, like jax-md's)
    "AbstractAero": ("aero", "AbstractAero"),
    "ConstantAero": ("aero", "ConstantAero"),
    "PolynomialAero": ("aero", "PolynomialAero"),
    "TableAero": ("aero", "TableAero"),
    "AscentProblem": ("ascent", "AscentProblem"),
    "AscentSettings": ("ascent", "AscentSettings"),
    "Guidance": ("ascent", "Guidance"),
    "Stage": ("ascent", "Stage"),
    "delta_v_budget": ("ascent", "delta_v_budget"),
    "simulate_ascent": ("ascent", "simulate_ascent"),
    "run_ascent": ("ascent_command", "run_ascent"),
    "run_staging": ("ascent_command", "run_staging"),
    "load_ascent_config": ("ascent_config", "load_ascent_config"),
    "AscentTarget": ("ascent_optimise", "AscentTarget"),
    "optimise_ascent": ("ascent_optimise", "optimise_ascent"),
    "USSA1976": ("atmosphere", "USSA1976"),
    "AbstractAtmosphere": ("atmosphere", "AbstractAtmosphere"),
    "AtmosphereState": ("atmosphere", "AtmosphereState"),
    "Exponential": ("atmosphere", "Exponential"),
    "Isothermal": ("atmosphere", "Isothermal"),
    "Vacuum": ("atmosphere", "Vacuum"),
    "mars_exponential": ("atmosphere", "mars_exponential"),
    "ussa1976": ("atmosphere", "ussa1976"),
    "PerturbedAtmosphere": ("atmosphere_perturbation", "PerturbedAtmosphere"),
    "SimulationResult": ("commands", "SimulationResult"),
    "run_simulate": ("commands", "run_simulate"),
    "Config": ("config", "Config"),
    "ConfigError": ("config", "ConfigError"),
    "build_problem": ("config", "build_problem"),
    "load_config": ("config", "load_config"),
    "ControlSchedules": ("controls", "ControlSchedules"),
    "Schedule": ("controls", "Schedule"),
    "constant_controls": ("controls", "constant_controls"),
    "DispersionInputs": ("dispersion", "DispersionInputs"),
    "DispersionModel": ("dispersion", "DispersionModel"),
    "parse_dispersion": ("dispersion", "parse_dispersion"),
    "DispersionResult": ("dispersion_command", "DispersionResult"),
    "run_dispersion": ("dispersion_command", "run_dispersion"),
    "DYNAMICS_MODELS": ("dynamics", "MODELS"),
    "SpecificForce": ("dynamics", "SpecificForce"),
    "FixedStepResult": ("fixed_step", "FixedStepResult"),
    "simulate_fixed_step": ("fixed_step", "simulate_fixed_step"),
    "inertial_to_relative": ("frames", "inertial_to_relative"),
    "relative_to_inertial": ("frames", "relative_to_inertial"),
    "AbstractHeating": ("heating", "AbstractHeating"),
    "Chapman": ("heating", "Chapman"),
    "NoHeating": ("heating", "NoHeating"),
    "PolynomialAlpha": ("heating", "PolynomialAlpha"),
    "SuttonGraves": ("heating", "SuttonGraves"),
    "SolverOptions": ("optimise", "SolverOptions"),
    "TrajectoryOptimisation": ("optimise", "TrajectoryOptimisation"),
    "build_optimisation": ("optimise", "build_optimisation"),
    "init_optimisation_state": ("optimise", "init_state"),
    "solve_optimisation": ("optimise", "solve"),
    "optimisation_step": ("optimise", "step"),
    "OptimiseResult": ("optimise_command", "OptimiseResult"),
    "run_optimise": ("optimise_command", "run_optimise"),
    "robust_stats": ("robust_stats", None),  # differentiable dispersion statistics (a namespace)
    "RobustOptimisation": ("robust", "RobustOptimisation"),
    "build_robust": ("robust", "build_robust"),
    "sample_outcomes": ("robust", "sample_outcomes"),
    "RobustResult": ("robust_command", "RobustResult"),
    "run_robust": ("robust_command", "run_robust"),
    "EARTH": ("planet", "EARTH"),
    "MARS": ("planet", "MARS"),
    "MOON": ("planet", "MOON"),
    "Planet": ("planet", "Planet"),
    "planet_preset": ("planet", "planet_preset"),
    "PROPELLANTS": ("rocket", "PROPELLANTS"),
    "tsiolkovsky_delta_v_mps": ("rocket", "delta_v_mps"),
    "ideal_velocity_increment_mps": ("rocket", "ideal_velocity_increment_mps"),
    "STATUS_NAMES": ("simulate", "STATUS_NAMES"),
    "EntryProblem": ("simulate", "EntryProblem"),
    "SolverSettings": ("simulate", "SolverSettings"),
    "Termination": ("simulate", "Termination"),
    "Trajectory": ("simulate", "Trajectory"),
    "StagingSolution": ("staging", "StagingSolution"),
    "equal_stage_staging": ("staging", "equal_stage_staging"),
    "gradient_staging": ("staging", "gradient_staging"),
    "lagrange_staging": ("staging", "lagrange_staging"),
    "two_stage_staging": ("staging", "two_stage_staging"),
    "FlightCondition": ("vehicle", "FlightCondition"),
    "Propulsion": ("vehicle", "Propulsion"),
    "Vehicle": ("vehicle", "Vehicle"),
    "flight_condition": ("vehicle", "flight_condition"),
}

# `simulate` is also a submodule's name: importing the submodule (as most modules do)
# binds the package attribute to the module, so the function is bound here, eagerly.
from .simulate import simulate as simulate  # noqa: E402

__all__ = sorted([*_PUBLIC, "simulate"])


def __getattr__(name: str):
    try:
        module_name, attribute = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'edla_jax' has no attribute {name!r}") from None
    import importlib

    module = importlib.import_module(f".{module_name}", __name__)
    value = module if attribute is None else getattr(module, attribute)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))


try:
    __version__ = _version("edla_jax")
except _NotFound:  # running from a source tree that was not installed
    __version__ = "0.0.0"
