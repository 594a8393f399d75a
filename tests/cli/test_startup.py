"""Start-up of the command line: ``--help`` and ``--version`` answer without importing
JAX; ``import edla_jax`` still turns on float64; the programs a command compiles carry no
host callback (which would keep them out of JAX's persistent cache); long compiles are
announced."""

import io
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from edla_jax.cli.main import (
    ELEMENTAL_COMMANDS,
    _CompileNotice,
    _elemental_emitters,
    _error_checks_without_callbacks,
)

ROOT = Path(__file__).resolve().parents[2]


def _python(code: str, **env) -> str:
    """Run ``code`` in a fresh interpreter on this tree; its stdout."""
    settings = ("JAX_ENABLE_X64", "EQX_ON_ERROR", "JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
                "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES")  # what the tests set themselves
    environ = {k: v for k, v in os.environ.items() if k not in settings}
    environ.update({"PYTHONPATH": str(ROOT), "EDLA_JAX_CACHE_DIR": "off", **env})
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environ, cwd=ROOT,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


# Runs the console entry point on `argv` and reports which heavy modules it imported.
_RUN_CLI = """
import runpy, sys
sys.argv = ["edla-jax", *{argv!r}]
try:
    runpy.run_module("edla_jax", run_name="__main__")
except SystemExit as exit:
    code = exit.code
print("EXIT", code, "JAX", "jax" in sys.modules, "NUMPY", "numpy" in sys.modules)
"""


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["simulate", "--help"], ["figures", "--help"],
                                  ["dispersion", "--help"], ["simulate"]],
                         ids=lambda a: " ".join(a))
def test_help_version_and_usage_errors_do_not_import_jax(argv):
    last = _python(_RUN_CLI.format(argv=argv)).strip().splitlines()[-1]
    expected_exit = 2 if argv == ["simulate"] else 0  # a missing CONFIG argument is a usage error
    assert last == f"EXIT {expected_exit} JAX False NUMPY False", last


def test_an_sqp_optimisation_job_does_not_import_the_other_solvers_or_layers():
    # A warm optimise spends most of its time importing: the job loads the SQP solver
    # and the nominal problem, not the augmented Lagrangian's optax and optimistix, nor
    # the dispersion layer of the batched and robust problems (optimise's names are read
    # lazily); asking for the augmented Lagrangian imports them.
    # (A module registered for a later first use, as diffrax's optimistix is, counts as
    # not imported until its code has run.)
    code = """
import sys
def imported(name):
    return name in sys.modules and type(sys.modules[name]).__name__ != "_LazyModule"
import edla_jax.jobs.optimise
from edla_jax.optimise import SolverOptions, build_optimisation, run_optimisation
SolverOptions(method="sqp").solver()
print(sorted(m for m in ("optax", "optimistix", "edla_jax.dispersion", "edla_jax.optimise.batch") if imported(m)))
SolverOptions(method="lbfgs").solver()
print(imported("optax"), imported("optimistix"))
"""
    first, second = _python(code).splitlines()[-2:]
    assert first == "[]"
    assert second == "True True"


def test_importing_the_package_turns_on_float64_for_a_later_jax_import():
    code = "import edla_jax, jax.numpy as jnp; print(jnp.asarray(1.0).dtype)"
    assert _python(code).split() == ["float64"]
    # JAX imported before the package: updated in place.
    assert _python("import jax, edla_jax, jax.numpy as jnp; print(jnp.asarray(1.0).dtype)").split() == ["float64"]
    # The documented opt-out.
    assert _python(code, EDLA_JAX_FLOAT32="1").split() == ["float32"]


def test_the_simulate_program_has_no_host_callback_under_the_cli_settings():
    # JAX's persistent cache refuses a program with a host callback; Equinox's default
    # runtime checks (diffrax checks the save grid of every adaptive flight) are one.
    code = """
import edla_jax
from edla_jax.cli.main import _error_checks_without_callbacks
_error_checks_without_callbacks()
import equinox as eqx
from edla_jax.config import build_problem, load_config
from edla_jax.simulation import simulate
problem = build_problem(load_config("configs/apollo10.toml"))
print("CALLBACK", "callback" in eqx.filter_jit(simulate).lower(problem).lowered.as_text())
"""
    assert _python(code).split()[-2:] == ["CALLBACK", "False"]


@pytest.mark.parametrize("setting, variable, users, ours", [
    (_error_checks_without_callbacks, "EQX_ON_ERROR", "raise", "nan"),
    (_elemental_emitters, "XLA_FLAGS", "--xla_cpu_use_fusion_emitters=true", "--xla_cpu_use_fusion_emitters=false"),
], ids=["error checks", "emitters"])
def test_a_start_up_setting_leaves_a_users_choice(monkeypatch, setting, variable, users, ours):
    monkeypatch.setenv(variable, users)
    setting()
    assert os.environ[variable] == users
    monkeypatch.delenv(variable)
    setting()
    assert os.environ[variable] == ours


def test_the_elemental_commands_add_the_elemental_emitters_to_the_users_flags(monkeypatch):
    """simulate, figures, optimise, staging and ascent compile with XLA's elemental
    emitters (set before JAX's backend starts, so in the environment); dispersion and
    tune, whose batched lanes run slower there, keep XLA's default."""
    assert set(ELEMENTAL_COMMANDS) == {"simulate", "figures", "optimise", "staging", "ascent"}
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    _elemental_emitters()
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=2 --xla_cpu_use_fusion_emitters=false"


@pytest.mark.parametrize("command, elemental", [("simulate", True), ("optimise", True), ("dispersion", False),
                                                ("tune", False)])
def test_a_console_run_sets_the_emitters_by_its_command(command, elemental):
    """The console entry point makes the setting (by ELEMENTAL_COMMANDS) before anything
    else: a config error answers without JAX, and the setting is in the environment by
    then."""
    code = _RUN_CLI.format(argv=[command, "missing.toml", "--out", "nowhere"]) + (
        "import os; print('FLAGS', os.environ.get('XLA_FLAGS', ''))")
    lines = _python(code, XLA_FLAGS="").strip().splitlines()
    assert lines[-2].startswith("EXIT 2 JAX False")
    assert ("--xla_cpu_use_fusion_emitters=false" in lines[-1]) == elemental, lines[-1]


def test_a_long_compile_is_announced_and_a_quick_one_is_not():
    out = io.StringIO()
    notice = _CompileNotice(cached=True, after_s=0.05, stream=out)
    event = _CompileNotice.EVENT
    notice.started(event, 0.0, fun_name="jit(quick)")
    notice.finished(event, 0.001, fun_name="jit(quick)")
    notice.started(event, 0.0, fun_name="jit(simulate)")
    time.sleep(0.5)  # ten times the threshold: the timer thread has printed
    notice.finished(event, 0.5, fun_name="jit(simulate)")
    notice.started("/jax/some/other/event", 0.0, fun_name="jit(other)")
    time.sleep(0.2)
    lines = out.getvalue().splitlines()
    assert len(lines) == 2, lines
    assert lines[0].startswith("edla-jax: compiling simulate (") and "compilation cache" in lines[0]
    assert lines[1] == "edla-jax: compiled simulate in 0.5 s"
    quiet = io.StringIO()
    uncached = _CompileNotice(cached=False, after_s=0.0, stream=quiet)
    uncached.started(event, 0.0, fun_name="jit(step)")
    time.sleep(0.2)
    assert quiet.getvalue() == "edla-jax: compiling step...\n"


def test_figures_shows_a_progress_bar_over_the_overlays_and_each_figure(tmp_path, monkeypatch, capsys):
    from edla_jax.cli import main
    from edla_jax.plots import lecture_figures

    drawn = []

    def write_figures(path_for, overlays):  # the real one draws for a minute; this one names the files
        paths = []
        for name in (*lecture_figures.FIGURE_NAMES, "tables.md"):
            path = Path(path_for(name))
            path.write_text(name)
            drawn.append(name)
            paths.append(path)
        return paths

    monkeypatch.setattr(lecture_figures, "compute_overlays", lambda: None)
    monkeypatch.setattr(lecture_figures, "write_figures", write_figures)
    assert main(["figures", "--out", str(tmp_path / "figs")]) == 0
    err = capsys.readouterr().err
    steps = len(lecture_figures.FIGURE_NAMES) + 2
    # The bar is drawn at once (its later redraws are rate-limited, so not asserted).
    assert "figures: simulating the overlays" in err and f"0/{steps}" in err, err
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == sorted(drawn)


# (command, config, table, key, a bad value): each command's own table where it has one.
_BAD_INPUTS = [
    ("simulate", "apollo10.toml", "vehicle", "mass_kg", "-1.0"),
    ("optimise", "apollo10_target.toml", "optimiser", "iterations", "0"),
    ("optimise", "apollo_robust.toml", "optimiser", "method", '"lbfgs"'),
    ("dispersion", "apollo10_dispersion.toml", "dispersion", "samples", "-5"),
    ("tune", "apollo10_guided.toml", "tuning", "percentile", "150.0"),
    ("staging", "staging_saturn_v.toml", "staging", "delta_v_mps", "-1.0"),
    ("ascent", "two_stage_200km.toml", "ascent", "payload_kg", "-8000.0"),
    ("check", "apollo10.toml", "initial", "speed_mps", "-5.0"),
    ("check", "apollo10_dispersion.toml", "dispersion", "samples", "-5"),
    ("check", "apollo10_target.toml", "optimiser", "iterations", "0"),
]


def _edited(tmp_path: Path, name: str, table: str, key: str, line: str) -> Path:
    """A copy of ``configs/<name>`` with the first ``key = ...`` line of ``[table]``
    replaced by ``line``."""
    lines = (ROOT / "configs" / name).read_text().splitlines()
    start = lines.index(f"[{table}]")
    k = next(i for i in range(start + 1, len(lines)) if lines[i].split("=")[0].strip() == key)
    lines[k] = line
    path = tmp_path / f"{table}_{line.split('=')[0].strip()}_{name}"
    path.write_text("\n".join(lines) + "\n")
    return path


# Runs main() in one process on each argv and reports, per run, its exit status and
# stderr, then which numeric modules the process imported.
_RUN_MAIN = """
import contextlib, io, json, sys
from edla_jax.cli import main
runs = []
for argv in {argvs!r}:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(argv)
    runs.append([code, err.getvalue()])
print(json.dumps({{"runs": runs, "numeric": sorted(m for m in ("jax", "jaxlib", "equinox", "diffrax", "optax")
                                                 if m in sys.modules)}}))
"""


def test_every_command_answers_a_config_error_without_importing_jax(tmp_path):
    import json

    cases, argvs = [], []
    for command, name, table, key, bad in _BAD_INPUTS:
        for kind, line, where in (("unknown key", f"{key}x = 1", f"{table}.{key}x"),
                                  ("bad value", f"{key} = {bad}", f"{table}.{key}")):
            path = _edited(tmp_path, name, table, key, line)
            out = [] if command == "check" else ["--out", str(tmp_path / "out" / f"{command}_{len(argvs)}")]
            cases.append((command, kind, where))
            argvs.append([command, str(path), *out])
    # An input a dispersion cannot vary: checked before the model is built.
    path = _edited(tmp_path, "apollo10_dispersion.toml", "dispersion.vary", '"vehicle.mass_kg"',
                   '"vehicle.masss_kg" = { distribution = "normal", std = 1.0 }')
    cases.append(("dispersion", "unknown input", "dispersion.vary.vehicle.masss_kg"))
    argvs.append(["dispersion", str(path), "--out", str(tmp_path / "out" / "vary")])
    cache = tmp_path / "xla"  # the cache on: its set-up must not import JAX either
    report = json.loads(_python(_RUN_MAIN.format(argvs=argvs), EDLA_JAX_CACHE_DIR=str(cache)).strip().splitlines()[-1])
    for (command, kind, where), (code, err) in zip(cases, report["runs"]):
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1, (command, kind, err)
        assert lines[0].startswith("edla-jax: error: ") and f"'{where}'" in lines[0], (command, kind, lines[0])
    assert report["numeric"] == [], report["numeric"]
    assert not (tmp_path / "out").exists()  # nothing written


def test_a_config_error_on_the_console_answers_without_jax_and_quickly(tmp_path):
    bad = _edited(tmp_path, "apollo10.toml", "vehicle", "mass_kg", "masss_kg = 5498.22")
    started = time.perf_counter()
    last = _python(_RUN_CLI.format(argv=["simulate", str(bad), "--out", str(tmp_path / "out")]),
                   EDLA_JAX_CACHE_DIR=str(tmp_path / "xla")).strip().splitlines()[-1]
    wall_s = time.perf_counter() - started
    assert last == "EXIT 2 JAX False NUMPY True", last
    # JAX's import alone takes seconds on a loaded CI machine; the error path is a fraction
    # of a second (docs/performance.md), so this bound only catches JAX coming back.
    assert wall_s < 10.0, wall_s
    print(f"config error answered in {wall_s:.2f} s")


def test_the_cache_and_the_notices_are_set_up_before_jax_and_take_effect_when_it_loads(tmp_path):
    code = """
import os, sys
from edla_jax.cli.main import _CompileNotice, _enable_compilation_cache
print("CACHED", _enable_compilation_cache())
seen = []
notice = _CompileNotice(cached=True)
notice.started = lambda event, value, **kwargs: seen.append(event)
notice.install()
print("JAX", "jax" in sys.modules)
import jax
jax.jit(lambda x: x + 1.0)(1.0)
print("DIR", jax.config.jax_compilation_cache_dir == os.environ["EDLA_JAX_CACHE_DIR"])
print("MIN", jax.config.jax_persistent_cache_min_compile_time_secs, jax.config.jax_persistent_cache_min_entry_size_bytes)
print("NOTICE", _CompileNotice.EVENT in seen, "X64", jax.config.jax_enable_x64)
"""
    out = _python(code, EDLA_JAX_CACHE_DIR=str(tmp_path / "xla")).split()
    assert out == ["CACHED", "True", "JAX", "False", "DIR", "True", "MIN", "0.0", "0", "NOTICE", "True", "X64", "True"], out
    # A value the user gave JAX is left alone; the cache off sets nothing.
    out = _python(code, EDLA_JAX_CACHE_DIR=str(tmp_path / "xla"), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="2.5").split()
    assert out[6:9] == ["MIN", "2.5", "0"], out
    out = _python(code.replace('jax.config.jax_compilation_cache_dir == os.environ["EDLA_JAX_CACHE_DIR"]',
                               'jax.config.jax_compilation_cache_dir'), EDLA_JAX_CACHE_DIR="off").split()
    assert out[:6] == ["CACHED", "False", "JAX", "False", "DIR", "None"], out


def test_a_console_run_ends_with_its_code_its_exit_handlers_run_and_its_output_flushed():
    """A console run that started JAX ends without the interpreter's teardown
    (cli.main._end_console_run): the exit status is the command's, the exit handlers run
    (JAX's distributed shutdown, logging's flush are such handlers) and what the command
    printed, unterminated lines included, reaches the pipes."""
    code = """
import atexit, sys
import jax
atexit.register(lambda: print("handler ran"))
from edla_jax.cli.main import _end_console_run
print("partial line", end="")
sys.stderr.write("error text")
_end_console_run(3)
print("never")
"""
    environ = dict(os.environ, PYTHONPATH=str(ROOT), EDLA_JAX_CACHE_DIR="off")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environ, cwd=ROOT,
                          timeout=300)
    assert done.returncode == 3, done.stderr
    assert done.stdout == "partial linehandler ran\n" and done.stderr.endswith("error text")
