"""Third-party modules loaded on first use.

diffrax (with optimistix and lineax beneath it) takes longer to import than any other
dependency but JAX itself, and a command whose programs are read back from the kept
executables (:mod:`edla_jax.simulation.executable_cache`) never traces an integrator: it
needs the package's classes, not diffrax. The modules that integrate therefore bind
``diffrax = lazy_import("diffrax")`` at their top and use it only inside functions; the
import runs the first time an attribute is read, i.e. when a flight is first traced.

Standard library only (:class:`importlib.util.LazyLoader`, the recipe of the
:mod:`importlib` documentation), so that importing this module costs nothing.
"""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

__all__ = ["lazy_import"]


def lazy_import(name: str) -> ModuleType:
    """The module ``name``: the one imported already if there is one, else a module
    registered in :data:`sys.modules` now whose code runs on its first attribute access
    (so a later ``import name`` anywhere gets the same module object). A module that is
    not installed raises :class:`ModuleNotFoundError` here, at once, not at first use."""
    module = sys.modules.get(name)
    if module is not None:
        return module
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
