"""A repeated command loads the programs its first run kept: the command line keeps the
compiled executables of its flights and solvers (``edla_jax.simulation.executable_cache``;
the rest of the suite runs with ``EDLA_JAX_KEEP_EXECUTABLES=off``), and a second run in a
fresh process reads each kept file back, rewrites none, and writes the same results.
``simulate`` of the open-loop Apollo 10 flight has its own test
(tests/simulation/test_executable_cache.py); these are the other commands' programs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import without_wall_times

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("command, config, kept", [
    ("staging", "staging_saturn_v.toml", ("staging-solve",)),
    # Slow: each compiles a flight of seconds (the checks are the same).
    pytest.param("ascent", "saturn_v.toml", ("ascent-flight", "ascent-derived"), marks=pytest.mark.slow),
    pytest.param("simulate", "apollo10_guided.toml", ("guided-flight",), marks=pytest.mark.slow),
    # The repeated run reads the evaluation and the dense check on a thread beside the
    # iterations: the same answer as the first run's.
    pytest.param("optimise", "shuttle_crossrange.toml",
                 ("optimiser-init", "optimiser-step", "optimiser-evaluate", "dense-check"), marks=pytest.mark.slow),
])
def test_a_repeated_command_loads_the_programs_its_first_run_kept(tmp_path, command, config, kept):
    env = {k: v for k, v in os.environ.items() if k != "EDLA_JAX_KEEP_EXECUTABLES"}
    env.update(EDLA_JAX_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(ROOT))

    def run(out: str) -> dict:
        done = subprocess.run([sys.executable, "-m", "edla_jax", command, str(ROOT / "configs" / config), "--no-plots",
                               "--out", str(tmp_path / out)], capture_output=True, text=True, timeout=600, env=env,
                              cwd=tmp_path)
        assert done.returncode == 0, done.stderr[-2000:]
        return json.loads((tmp_path / out / "summary.json").read_text())

    first = run("first")
    folder = tmp_path / "cache" / "edla_executables"
    files = {name: sorted(folder.glob(f"{name}-*.bin")) for name in kept}
    assert all(len(paths) == 1 for paths in files.values()), files
    stamps = {name: paths[0].stat().st_mtime_ns for name, paths in files.items()}
    second = run("second")
    assert {name: paths[0].stat().st_mtime_ns for name, paths in files.items()} == stamps  # read back, not rewritten
    assert _without_timings(second) == _without_timings(first)


#: The optimiser's timings of its stages (s), in its summary beside the wall time.
STAGE_TIMES = ("setup_s", "first_iteration_s", "iterations_s", "resimulation_s")


def _without_timings(summary: dict) -> dict:
    summary = without_wall_times(summary)
    if "optimisation" in summary:
        summary["optimisation"] = {k: v for k, v in summary["optimisation"].items() if k not in STAGE_TIMES}
    return summary
