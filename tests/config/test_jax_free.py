"""The configs are read and validated without JAX: the schema modules import nothing
numeric at their top level, the names they check against (:mod:`edla_jax.names`) equal
the numeric layers' own, every config of ``configs/`` validates in a process that never
imports JAX, and the public names of :mod:`edla_jax.config` still resolve."""

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

import edla_jax.config
from edla_jax import names

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "edla_jax"
NUMERIC = ("jax", "jaxlib", "equinox", "diffrax", "optax", "interpax", "jaxtyping", "lineax", "optimistix")
NUMERIC_LAYERS = ("models", "dynamics", "simulation", "theory", "guidance", "optimise", "dispersion", "jobs", "plots")

# The modules a config error passes through on its way to the command line's answer.
JAX_FREE = sorted([*(PACKAGE / "config").glob("*.py"), *(PACKAGE / "io").glob("*.py"), *(PACKAGE / "cli").glob("*.py"),
                   PACKAGE / "names.py", PACKAGE / "__init__.py", PACKAGE / "__main__.py"])


def _top_level_imports(path: Path) -> list[tuple[str, int]]:
    """``(absolute module, line)`` of the imports a module runs when it is imported:
    those of its body (and of its plain ``if``/``try`` blocks), not those inside
    functions, classes' methods or ``if TYPE_CHECKING:``."""
    tree = ast.parse(path.read_text())
    package = "edla_jax" if path.parent == PACKAGE else f"edla_jax.{path.parent.name}"
    out = []

    def visit(body):
        for node in body:
            if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
                visit(node.orelse)
                continue
            if isinstance(node, (ast.If, ast.Try)):
                visit(node.body)
                visit(getattr(node, "orelse", []))
                for handler in getattr(node, "handlers", []):
                    visit(handler.body)
                continue
            if isinstance(node, ast.Import):
                out.extend((alias.name, node.lineno) for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    module = ".".join(base + ([node.module] if node.module else []))
                else:
                    module = node.module or ""
                out.append((module, node.lineno))
                out.extend((f"{module}.{a.name}", node.lineno) for a in node.names)

    visit(tree.body)
    return out


@pytest.mark.parametrize("path", JAX_FREE, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_the_modules_of_a_config_error_import_nothing_numeric_when_imported(path):
    for module, line in _top_level_imports(path):
        parts = module.split(".")
        assert parts[0] not in NUMERIC, f"{path.name}:{line} imports {module}"
        if parts[0] == "edla_jax" and len(parts) > 1:
            assert parts[1] not in NUMERIC_LAYERS, f"{path.name}:{line} imports {module}"


def test_the_names_equal_the_numeric_layers_own():
    from edla_jax import dispersion, guidance, models, optimise, simulation, theory
    from edla_jax.optimise.robust_stats import STATISTICS

    # Copies of sets derived in their numeric modules.
    assert names.STATUS_NAMES == simulation.STATUS_NAMES == simulation.TrajectoryStatus.names()
    assert names.BATCH_KEYS == optimise.BATCH_KEYS
    assert names.ROBUST_OUTCOMES == optimise.OUTCOMES
    assert names.TUNABLE_PARAMETER_NAMES == tuple(optimise.TUNABLE_PARAMETERS)
    assert names.OUTCOME_NAMES == dispersion.OUTCOME_NAMES
    assert names.OUTCOME_LIMITS == dispersion.OUTCOME_LIMITS
    assert names.DISPERSIBLE_KEYS == dispersion.DISPERSIBLE_KEYS
    assert names.DISPERSION_NODE_KEY == dispersion.NODE_KEY.pattern
    assert names.PROPELLANT_NAMES == tuple(theory.PROPELLANTS)
    # Sets the numeric modules take from edla_jax.names: the same objects.
    assert models.TABLE_INTERPOLATIONS is names.TABLE_INTERPOLATIONS
    assert guidance.CORRECTOR_DERIVATIVES is names.CORRECTOR_DERIVATIVES
    assert optimise.OBJECTIVE_KINDS is names.OBJECTIVE_KINDS
    assert STATISTICS is names.STATISTICS
    assert optimise.DEFAULT_STATE_FORM == names.DEFAULT_STATE_FORM
    for name, fields in names.PLANET_PRESETS.items():
        planet = models.planet_preset(name)
        assert {k: float(getattr(planet, k)) for k in fields} == fields, name
        assert planet.oblate == (fields.get("flattening", 0.0) != 0.0), name


# Every name of edla_jax.config's namespace, as it was when the schemas were made
# JAX-free (a name removed or renamed here breaks a user's import).
CONFIG_NAMES = (
    "AscentFileConfig", "build_ascent_problem", "build_ascent_target", "load_ascent_config", "parse_ascent_config",
    "build_staging_constraints", "require_staging", "stage_isp_s", "stage_structural_ratios", "MAX_MEMBERS",
    "BatchSpec", "batch_problem_of", "build_batch_problem", "parse_batch", "DispersionSpec", "config_nominal_inputs",
    "dispersion_of", "limits_of", "model_of", "parse_dispersion", "stop_rule_of", "success_codes_of",
    "MAX_SAVED_POINTS", "Config", "aero_of", "build_aero", "build_atmosphere", "build_controls", "build_heating",
    "build_initial_state", "build_planet", "build_problem", "build_termination", "build_vehicle", "build_wind",
    "initial_altitude_m", "load_config", "parse_config", "resolved", "ConfigError", "read_toml", "GUIDANCE_LAWS",
    "GuidanceConfig", "guidance_of", "guidance_target", "parse_guidance", "resolved_guidance", "FINAL_KEYS",
    "OptimisationSpec", "OptimiseSetup", "optimisation_of", "optimisation_spec", "read_optimise_tables",
    "solver_options", "ENTRY_PHASE", "MAX_PHASES", "build_phased_problem", "parse_phases", "RobustSpec",
    "build_robust_problem", "model_with_seed", "read_robust_spec", "robust_dt_s", "robust_options",
    "robust_statistics", "target_deg", "CONFIG_PARAMETERS", "TuningConfig", "TuningSetup", "parse_tuning",
    "resolved_values", "tuned_guidance_table", "MAX_BATCH_SIZE", "MAX_ITERATIONS", "MAX_RK4_STEPS", "MAX_SAMPLES",
    "MAX_SEED", "MAX_STEP_BUDGET", "validate_model",
    # The submodules.
    "ascent", "batch", "dispersion", "entry", "errors", "files", "guidance", "optimise", "phases", "robust", "schema",
    "table_files", "tuning",
)


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_every_public_name_of_the_config_package_resolves(name):
    namespace: dict = {}
    exec(f"from edla_jax.config import {name}", namespace)
    assert namespace[name] is getattr(edla_jax.config, name)


def test_the_guidance_defaults_of_the_reference_table_resolve_on_first_use():
    import inspect

    from edla_jax.config.guidance import REFERENCE_DEFAULTS, ReferenceConfig
    from edla_jax.guidance import reference_tracking

    signature = inspect.signature(reference_tracking).parameters
    assert REFERENCE_DEFAULTS == {k: signature[k].default for k in ReferenceConfig.model_fields}
    with pytest.raises(AttributeError):
        edla_jax.config.guidance.NO_SUCH_NAME  # noqa: B018


# Validates every config of configs/ (the tables each command reads, as far as they are
# checked without building a model) and reports which numeric modules got imported.
_VALIDATE_ALL = """
import sys
from pathlib import Path
from edla_jax.config import (load_ascent_config, parse_ascent_config, parse_batch, parse_config, parse_phases,
                             read_dispersion_spec, read_guidance, read_optimise_tables, read_toml, require_staging)
from edla_jax.cli import commands  # the handlers' module, as a command imports it
from edla_jax.io import check_output_folder, output_lock, require_formats

checked = 0
for path in sorted(Path("configs").glob("*.toml")):
    data = read_toml(path)
    if "stages" in data or "launch" in data or "staging" in data:
        cfg = parse_ascent_config(data, source=str(path))
        if cfg.staging is not None:
            require_staging(cfg)
    else:
        cfg = parse_config(data, source=str(path))
        parse_phases(cfg)
        if cfg.guidance is not None:
            read_guidance(cfg)
        if cfg.dispersion is not None:
            read_dispersion_spec(cfg)
        if cfg.batch is not None:
            parse_batch(cfg)
        elif cfg.objective is not None and cfg.robust is None:
            read_optimise_tables(cfg)
    checked += 1
print("CHECKED", checked, "NUMERIC", sorted(m for m in {numeric!r} if m in sys.modules))
"""


def test_every_config_validates_without_importing_jax():
    env = {k: v for k, v in os.environ.items() if k != "EQX_ON_ERROR"}
    env.update(PYTHONPATH=str(ROOT), EDLA_JAX_CACHE_DIR="off")
    done = subprocess.run([sys.executable, "-c", _VALIDATE_ALL.format(numeric=NUMERIC)], capture_output=True,
                          text=True, env=env, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr
    words = done.stdout.split()
    assert int(words[1]) == len(list((ROOT / "configs").glob("*.toml"))) > 10, done.stdout
    assert words[2:] == ["NUMERIC", "[]"], done.stdout
