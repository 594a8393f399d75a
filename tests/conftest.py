"""Test set-up: float64 everywhere (gradient checks against central differences need it),
and, as equinox's own suite does, strict dtype promotion and an error on implicit rank
promotion, so that silent int/float mixing and accidental broadcasting fail loudly.

One process runs hundreds of test flights, each compiled to its own XLA CPU executable,
and each executable keeps several memory mappings of machine code alive for as long as
JAX's caches hold it. Linux allows a process ``vm.max_map_count`` mappings (65,530 by
default); past it LLVM cannot map the next program's code and the process aborts
("LLVM ERROR: Unable to allocate section memory"). So after a test, once the process
holds more than half its allowance, JAX's caches are cleared: the programs of later
tests are compiled afresh, which is the cost of any process this long."""

from __future__ import annotations

import gc
import os
import shutil
import tempfile
from pathlib import Path

from xla_settings import set_suite_flag

# Before JAX's backend starts (JAX reads XLA_FLAGS then), in every process of the run: the
# xdist workers import this file too, and the command-line tests' child processes inherit
# the environment.
set_suite_flag()

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")


def _max_map_count() -> int | None:
    try:
        return int(Path("/proc/sys/vm/max_map_count").read_text())
    except (OSError, ValueError):
        return None


def _map_count() -> int:
    with open("/proc/self/maps", "rb") as maps:
        return sum(1 for _ in maps)


_MAP_LIMIT = _max_map_count()


def pytest_configure(config):
    """One persistent compilation cache for the whole run, in a folder of its own shared by
    the xdist workers (they inherit the environment of the process that configures them,
    and each turns the cache on here): a program one worker compiled, or an earlier test
    compiled before the caches were cleared, is read back instead of compiled again. The
    command-line tests use the same folder (``EDLA_JAX_CACHE_DIR``), so a run neither
    writes into the user's ``~/.cache/edla_jax`` nor depends on what an earlier run left.
    The executables the command line keeps (:mod:`edla_jax.simulation.executable_cache`)
    are off (``EDLA_JAX_KEEP_EXECUTABLES=off``) except in the tests that turn them on, so
    every test traces what it runs, and so is a resident server (``EDLA_JAX_SERVER=off``).
    A cache folder the user names is used, and kept."""
    if not hasattr(config, "workerinput"):
        if "EDLA_JAX_CACHE_DIR" not in os.environ:
            folder = tempfile.mkdtemp(prefix="edla_jax_test_cache_")
            os.environ["EDLA_JAX_CACHE_DIR"] = folder
            config._edla_jax_cache_dir = folder
        os.environ.setdefault("EDLA_JAX_KEEP_EXECUTABLES", "off")
        # The command-line tests run their commands themselves: a resident server the
        # user started (edla-jax serve) answers none of them (tests/cli/test_server.py
        # starts its own).
        os.environ["EDLA_JAX_SERVER"] = "off"
    where = os.environ.get("EDLA_JAX_CACHE_DIR", "")
    if where.lower() not in ("", "off", "none", "0"):
        jax.config.update("jax_compilation_cache_dir", where)
        # Only the compiles worth reading back: thousands of quick ones would cost more
        # in writes than they save.
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def pytest_unconfigure(config):
    folder = getattr(config, "_edla_jax_cache_dir", None)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)


_CACHE_SETTINGS = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
                   "jax_persistent_cache_min_entry_size_bytes")


@pytest.fixture(autouse=True)
def _jax_cache_settings_restored():
    """A command-line test run in-process sets JAX's persistent cache for the whole process
    (as a console run does); the run's settings are restored after it, so that no test
    runs with another test's settings because of which tests its worker ran before."""
    before = {name: getattr(jax.config, name) for name in _CACHE_SETTINGS}
    yield
    if any(getattr(jax.config, name) != value for name, value in before.items()):
        from jax._src import compilation_cache

        for name, value in before.items():
            jax.config.update(name, value)
        compilation_cache.reset_cache()


def pytest_runtest_teardown(item, nextitem):
    if _MAP_LIMIT is not None and _map_count() > _MAP_LIMIT // 2:
        jax.clear_caches()
        gc.collect()
