"""Configs: TOML files parsed once into validated tables (pydantic, one-line errors
naming the file and the key), and the library objects those tables describe: the entry
problem, the optimisation specs, the dispersion, the closed-loop guidance and its tuning,
the robust and batched problems, the ascent and staging inputs.

This is the one place that knows TOML and pydantic. It may import every numeric layer
(:mod:`edla_jax.models` ... :mod:`edla_jax.dispersion`); never the files, plots or command
line. The schemas and their checks import none of them (the names they check against
come from :mod:`edla_jax.names`): a config is read and validated without starting JAX, and
each builder imports the numeric modules it builds from where it builds.

Each name is imported from its module on first use, so that a command validates its own
config's tables without defining the schemas of the others (pydantic builds each model's
validator when its class is defined).
"""

from ..lazy_imports import lazy_attributes

_MODULES = {
    "AscentFileConfig": "ascent",
    "build_ascent_problem": "ascent",
    "build_ascent_target": "ascent",
    "load_ascent_config": "ascent",
    "parse_ascent_config": "ascent",
    "build_staging_constraints": "ascent",
    "require_staging": "ascent",
    "stage_isp_s": "ascent",
    "stage_structural_ratios": "ascent",
    "MAX_MEMBERS": "batch",
    "BatchSpec": "batch",
    "batch_problem_of": "batch",
    "build_batch_problem": "batch",
    "parse_batch": "batch",
    "DispersionSpec": "dispersion",
    "config_nominal_inputs": "dispersion",
    "dispersion_of": "dispersion",
    "limits_of": "dispersion",
    "model_of": "dispersion",
    "parse_dispersion": "dispersion",
    "read_dispersion_spec": "dispersion",
    "stop_rule_of": "dispersion",
    "success_codes_of": "dispersion",
    "MAX_SAVED_POINTS": "entry",
    "Config": "entry",
    "aero_of": "entry",
    "build_aero": "entry",
    "build_atmosphere": "entry",
    "build_controls": "entry",
    "build_heating": "entry",
    "build_initial_state": "entry",
    "build_planet": "entry",
    "build_problem": "entry",
    "build_termination": "entry",
    "build_vehicle": "entry",
    "build_wind": "entry",
    "initial_altitude_m": "entry",
    "load_config": "entry",
    "parse_config": "entry",
    "resolved": "entry",
    "ConfigError": "errors",
    "read_toml": "files",
    "GUIDANCE_LAWS": "guidance",
    "GuidanceConfig": "guidance",
    "guidance_of": "guidance",
    "guidance_target": "guidance",
    "parse_guidance": "guidance",
    "read_guidance": "guidance",
    "resolved_guidance": "guidance",
    "FINAL_KEYS": "optimise",
    "OptimisationSpec": "optimise",
    "OptimiseSetup": "optimise",
    "optimisation_of": "optimise",
    "optimisation_spec": "optimise",
    "read_optimise_tables": "optimise",
    "solver_options": "optimise",
    "ENTRY_PHASE": "phases",
    "MAX_PHASES": "phases",
    "build_phased_problem": "phases",
    "parse_phases": "phases",
    "RobustSpec": "robust",
    "build_robust_problem": "robust",
    "model_with_seed": "robust",
    "read_robust_spec": "robust",
    "robust_dt_s": "robust",
    "robust_options": "robust",
    "robust_statistics": "robust",
    "target_deg": "robust",
    "CONFIG_PARAMETERS": "tuning",
    "TuningConfig": "tuning",
    "TuningSetup": "tuning",
    "parse_tuning": "tuning",
    "resolved_values": "tuning",
    "tuned_guidance_table": "tuning",
    "MAX_BATCH_SIZE": "schema",
    "MAX_ITERATIONS": "schema",
    "MAX_RK4_STEPS": "schema",
    "MAX_SAMPLES": "schema",
    "MAX_SEED": "schema",
    "MAX_STEP_BUDGET": "schema",
    "validate_model": "schema",
}

__all__ = sorted(_MODULES)

__getattr__, __dir__ = lazy_attributes(__name__, _MODULES)
