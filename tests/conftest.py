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
from pathlib import Path

import jax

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


def pytest_runtest_teardown(item, nextitem):
    if _MAP_LIMIT is not None and _map_count() > _MAP_LIMIT // 2:
        jax.clear_caches()
        gc.collect()
