"""Third-party modules loaded on first use.

diffrax (with optimistix and lineax beneath it) takes longer to import than any other
dependency but JAX itself, and a command whose programs are read back from the kept
executables (:mod:`edla_jax.simulation.executable_cache`) never traces an integrator: it
needs the package's classes, not diffrax. The modules that integrate therefore bind
``diffrax = lazy_import("diffrax")`` at their top and use it only inside functions; the
import runs the first time an attribute is read, i.e. when a flight is first traced.

The package's own namespaces that gather many modules (:mod:`edla_jax.config`,
:mod:`edla_jax.jobs`, :mod:`edla_jax.plots`) import each public name from its module on first use
(:func:`lazy_attributes`), so that a command loads the schemas, the job and the figures it
runs and not the imports of the others.

Standard library only (:class:`importlib.util.LazyLoader`, the recipe of the
:mod:`importlib` documentation), so that importing this module costs nothing.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import threading
from collections.abc import Callable, Mapping
from types import ModuleType

__all__ = ["being_imported", "import_in_background", "lazy_attributes", "lazy_import"]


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


def being_imported(*names: str) -> bool:
    """Whether one of the modules ``names`` is being imported at this moment: in
    :data:`sys.modules` already, its module code still running. An exception raised
    inside JAX's import (a signal's) unwinds through its C++ extensions, which aborts the
    process, so a signal handler asks this first."""
    for name in names:
        spec = getattr(sys.modules.get(name), "__spec__", None)
        if spec is not None and getattr(spec, "_initializing", False):
            return True
    return False


def import_in_background(*names: str) -> threading.Thread:
    """Import the modules ``names`` on a daemon thread (started, and returned) while the
    caller goes on: for a module needed later whose import costs a fraction of a second,
    where the caller will spend that time waiting outside Python's lock (for compiled
    programs to run). A later ``import`` of one of them waits for this one to finish
    (Python's per-module import lock) and gets the same module; a module that fails to
    import here is left for that later import to raise."""

    def load() -> None:
        for name in names:
            try:
                importlib.import_module(name)
            except Exception:  # the caller's own import raises it where it is seen
                pass

    thread = threading.Thread(target=load, name="edla-import", daemon=True)
    thread.start()
    return thread


def lazy_attributes(package: str, modules: Mapping[str, str], submodules: tuple[str, ...] = ()
                    ) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` (PEP 562) of ``package``, whose public
    names are those of ``modules`` (name -> its submodule, relative to the package): a
    name is imported from its submodule on first use and then bound in the package, so
    that later uses are plain attribute reads. The names of ``submodules`` are those
    submodules themselves, imported on first use as well."""

    def __getattr__(name: str) -> object:
        if name in submodules:
            return importlib.import_module(f".{name}", package)  # binds itself in the package
        module = modules.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{module}", package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(modules) | set(submodules))

    return __getattr__, __dir__
