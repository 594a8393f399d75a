"""``edla_jax.lazy_imports``: a module bound lazily runs its code on first attribute
access, is the one object ``sys.modules`` holds, and a missing module fails at once."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from edla_jax.lazy_imports import import_in_background, lazy_import

ROOT = Path(__file__).resolve().parents[1]


def _in_a_fresh_interpreter(script: str, modules: Path) -> subprocess.CompletedProcess:
    """``script`` run by a new Python that finds the package and the modules of ``modules``."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(modules), str(ROOT)]))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    return done


def test_the_module_loads_on_first_use_and_is_the_one_in_sys_modules(tmp_path):
    # A module of its own that says when its code runs, in a fresh interpreter.
    (tmp_path / "announcing.py").write_text("print('loaded')\nVALUE = 42\n")
    script = (
        "import sys\n"
        "from edla_jax.lazy_imports import lazy_import\n"
        "m = lazy_import('announcing')\n"
        "assert sys.modules['announcing'] is m\n"
        "print('bound')\n"
        "print(m.VALUE)\n"
        "import announcing\n"
        "assert announcing is m and lazy_import('announcing') is m\n"
    )
    done = _in_a_fresh_interpreter(script, tmp_path)
    assert done.stdout.split() == ["bound", "loaded", "42"]


def test_a_module_imported_already_is_returned_as_it_is():
    import json

    assert lazy_import("json") is json


def test_a_missing_module_fails_at_once():
    with pytest.raises(ModuleNotFoundError, match="no_such_module_here"):
        lazy_import("no_such_module_here")


def test_a_module_imported_in_the_background_is_the_one_a_later_import_gets(tmp_path):
    # A module that takes a while to import, and says on which thread it ran: an import
    # made while the background one runs waits for it (Python's module lock) and gets its
    # module; a missing module is left for a later import to raise.
    (tmp_path / "slow_to_import.py").write_text(
        "import threading, time\ntime.sleep(0.3)\nTHREAD = threading.current_thread().name\n")
    script = """if True:
        import sys, time
        from edla_jax.lazy_imports import import_in_background
        thread = import_in_background('slow_to_import', 'no_such_module_here')
        while 'slow_to_import' not in sys.modules:
            time.sleep(0.001)
        import slow_to_import
        print(slow_to_import.THREAD, sys.modules['slow_to_import'] is slow_to_import)
        thread.join()
        try:
            import no_such_module_here
        except ModuleNotFoundError:
            print('missing')
    """
    done = _in_a_fresh_interpreter(script, tmp_path)
    assert done.stdout.split() == ["edla-import", "True", "missing"]
    assert import_in_background().name == "edla-import"
