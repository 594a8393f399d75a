"""Where the command line keeps its compiled programs: JAX's persistent compilation cache
and, beside it, the kept executables (``edla_jax.simulation.executable_cache``).

``EDLA_JAX_CACHE_DIR`` names the folder (default ``~/.cache/edla_jax/xla``);
``off``, ``none``, ``0`` or an empty value turns the cache off. The standard library only:
it is read before JAX starts, by the command line and by a resident server's clients.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

__all__ = ["cache_folder"]


def cache_folder(environ: Mapping[str, str] | None = None) -> str | None:
    """The cache folder that ``environ`` (default: this process's environment) names, as
    given; None when the cache is off."""
    environ = os.environ if environ is None else environ
    where = environ.get("EDLA_JAX_CACHE_DIR", str(Path.home() / ".cache" / "edla_jax" / "xla"))
    return None if where.lower() in ("off", "none", "0", "") else where
