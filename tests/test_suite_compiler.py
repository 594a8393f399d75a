"""The suite's compiler setting (``SUITE_XLA_FLAG``, tests/xla_settings.py) changes how XLA
compiles, not what the programs compute: an adaptive flight and a streamed RK4 batch (the
two kinds of program the suite checks most), compiled under the suite's setting and under
XLA's default, end with the same statuses and step counts, and their numbers agree to
rounding.

The two paths emit the vectorised elementary functions (exp, sin, atan2) differently,
which can change their last bit; over a flight of a few hundred steps such differences
stay near 1e-13 of each quantity's scale (the terminal altitude, a difference of radii,
shows it most). A tolerance of 1e-11 of each output's largest magnitude is a hundred
times that, and far below what any change of model or step would make (1e-8 and more)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from xla_settings import SUITE_XLA_FLAG

import edla_jax as ej
from edla_jax.simulation import simulate_fixed_step_lanes

ROOT = Path(__file__).resolve().parents[1]


def write_outcomes(path: str) -> None:
    """Flies both programs in this process and writes every leaf of their outcomes."""
    problem = ej.build_problem(ej.load_config(ROOT / "configs" / "apollo10.toml"))

    def problem_of(dgamma):
        return eqx.tree_at(lambda p: p.initial_state, problem, problem.initial_state.at[4].add(dgamma))

    dgamma = jnp.radians(0.2) * jnp.linspace(-1.0, 1.0, 24)
    batch = jax.jit(lambda d: simulate_fixed_step_lanes(problem_of, d, 4.0, lanes=8, refill_every=4))
    outcomes = {"adaptive": eqx.filter_jit(ej.simulate)(problem), "rk4_batch": batch(dgamma)}
    leaves, _ = jax.tree_util.tree_flatten_with_path(outcomes)
    np.savez(path, **{jax.tree_util.keystr(key): np.asarray(leaf) for key, leaf in leaves})


def test_the_suite_setting_computes_what_xla_s_default_computes(tmp_path):
    assert SUITE_XLA_FLAG in os.environ["XLA_FLAGS"]
    default_flags = os.environ["XLA_FLAGS"].replace(SUITE_XLA_FLAG, "--xla_cpu_use_fusion_emitters=true")
    env = dict(os.environ, XLA_FLAGS=default_flags, EDLA_JAX_CACHE_DIR="off",
               PYTHONPATH=os.pathsep.join([str(ROOT / "tests"), str(ROOT)]))
    code = f"from test_suite_compiler import write_outcomes; write_outcomes({str(tmp_path / 'default.npz')!r})"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
    assert run.returncode == 0, run.stderr[-2000:]
    write_outcomes(str(tmp_path / "suite.npz"))  # this process's backend started under the suite's setting
    suite, default = (dict(np.load(tmp_path / f"{name}.npz")) for name in ("suite", "default"))
    assert suite.keys() == default.keys()
    # Every flight ends on its terminal event (the drogue speed): whole flights are compared.
    assert np.all(suite["['rk4_batch'].status"] == ej.TrajectoryStatus.speed_reached)
    for key, expected in default.items():
        if expected.dtype.kind == "f":
            scale = float(np.max(np.abs(expected), initial=0.0))
            np.testing.assert_allclose(suite[key], expected, rtol=0.0, atol=1e-11 * scale, err_msg=key)
        else:
            np.testing.assert_array_equal(suite[key], expected, err_msg=key)
