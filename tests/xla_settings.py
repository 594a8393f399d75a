"""The XLA settings of the test run, made without importing JAX (tests/conftest.py sets them
before JAX's backend starts; a test that starts a child process passes them on). The
setting is the command line's own for every command but dispersion and tune
(``edla_jax.cli.main``)."""

from __future__ import annotations

import os

from edla_jax.cli.main import ELEMENTAL_EMITTERS_FLAG, with_elemental_emitters

#: The suite's one compiler setting: XLA's CPU compiler emits each fusion by its elemental
#: LLVM emitters instead of its MLIR fusion emitters. A test's cost is compiling, and that
#: path compiles faster (a flight program and the small eager operations alike). The
#: programs compute the same numbers to rounding, which tests/test_suite_compiler.py checks
#: against XLA's default; the last bits of a vectorised elementary function can differ, so
#: results compared bit for bit come from programs compiled under the same setting (a
#: child process is given the run's XLA_FLAGS). Of the commands, all but dispersion and
#: tune take the same setting; those two keep XLA's default, whose vectorised loops run
#: the batched RK4 faster (as do the batched optimisation's kept programs). A setting of this flag in XLA_FLAGS is left alone
#: (``--xla_cpu_use_fusion_emitters=true`` runs the suite with XLA's default).
SUITE_XLA_FLAG = ELEMENTAL_EMITTERS_FLAG


def xla_flags_with_devices(devices: int) -> str:
    """The run's XLA_FLAGS for a child process of ``devices`` forced CPU devices."""
    return with_elemental_emitters(f"--xla_force_host_platform_device_count={devices}")


def set_suite_flag() -> None:
    os.environ["XLA_FLAGS"] = with_elemental_emitters(os.environ.get("XLA_FLAGS", ""))
