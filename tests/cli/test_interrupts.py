"""Ctrl-C in a process that compiles: a SIGINT during an XLA compilation in the main
thread waits for the compilation's end (an interrupt taken inside it abandons the
compilation under XLA's threads: a segmentation fault, or the interrupt lost in the
compiler's error); a console run's interrupt is delivered again until the command line
takes it (one raised in a garbage-collector callback is lost); and whatever error ends a
command after a Ctrl-C is that interrupt (exit 130)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import LosesAnInterrupt

from edla_jax.cli import interrupts

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def console_handler(monkeypatch):
    """The console's handler (and its hook for lost interrupts) installed in this process
    for one test, the module's state reset around it."""
    for name, value in (("_compiling", 0), ("_deferred", False), ("_unanswered", False), ("_lost_action", None)):
        monkeypatch.setattr(interrupts, name, value)
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)  # restored after
    previous = signal.signal(signal.SIGINT, interrupts.handler(interrupts._raise_until_taken, notice=None))
    interrupts.on_lost(interrupts.redeliver_console)
    yield
    interrupts.taken()
    signal.signal(signal.SIGINT, previous)



def _sleep_until_interrupted(seconds: float) -> float:
    """How long it took, or ``seconds`` where nothing interrupted it."""
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < seconds:
            time.sleep(0.01)
    except KeyboardInterrupt:
        return time.monotonic() - t0
    return seconds


def test_a_sigint_during_a_compilation_waits_for_its_end(console_handler):
    interrupts._started(interrupts.COMPILE_EVENT, 0.0, fun_name="jit(f)")
    assert interrupts.compiling()
    signal.raise_signal(signal.SIGINT)  # held: no exception here
    assert interrupts._deferred and not interrupts.unanswered()
    interrupts._started("/jax/some/other/event", 0.0)  # another event is no compilation
    with pytest.raises(KeyboardInterrupt):  # delivered as the compilation's end is recorded
        interrupts._finished(interrupts.COMPILE_EVENT, 1.0, fun_name="jit(f)")
        time.sleep(1.0)
    assert not interrupts.compiling() and interrupts.unanswered()


def test_a_console_interrupt_python_had_to_ignore_is_delivered_again(console_handler, capsys):
    def lose_one():
        LosesAnInterrupt()  # the interrupt raised in its __del__ is lost

    lose_one()
    assert interrupts.unanswered()
    assert _sleep_until_interrupted(10.0) < 1.0  # delivered again
    assert "KeyboardInterrupt" not in capsys.readouterr().err  # not reported as ignored
    interrupts.taken()
    lose_one()  # taken since: a new one, lost, comes again; an old one does not
    interrupts.taken()
    assert _sleep_until_interrupted(0.5) == 0.5


def test_a_sigint_during_jax_s_import_waits_for_its_end(console_handler, monkeypatch):
    import edla_jax.lazy_imports as lazy

    monkeypatch.setattr(lazy, "being_imported", lambda *names: True)
    signal.raise_signal(signal.SIGINT)
    assert interrupts._deferred
    monkeypatch.setattr(lazy, "being_imported", lambda *names: False)
    import jax

    with pytest.raises(KeyboardInterrupt):
        interrupts.listen(jax)  # what the end of JAX's import calls
        time.sleep(1.0)


_COMPILED_THEN_INTERRUPTED = r"""
import os, signal, threading, time
from edla_jax.cli import interrupts

signal.signal(signal.SIGINT, signal.default_int_handler)  # a terminal's foreground, whatever this run's is
assert interrupts.install_console()
import jax
import jax.numpy as jnp

def f(x):  # a program that takes XLA a second or two: hundreds of independent outputs
    return [jnp.sin(x * (1.0 + 1e-3 * k)) * jnp.cos(x + k) for k in range(400)]

lowered = jax.jit(f).lower(jnp.ones(64))
ready = threading.Event()

def interrupt_the_compilation():
    ready.wait()
    while not interrupts.compiling():
        time.sleep(0.001)
    time.sleep(0.3)  # well inside it: JAX looks at the signals every 200 ms there
    os.kill(os.getpid(), signal.SIGINT)

threading.Thread(target=interrupt_the_compilation, daemon=True).start()
ready.set()
try:
    lowered.compile()
    print("not interrupted")
except KeyboardInterrupt:
    interrupts.taken()
    print("interrupted")
"""


def test_a_ctrl_c_in_a_real_compilation_is_taken_once_xla_is_done_with_it():
    # With Python's default handler the same script is interrupted 0.4 s into the
    # compilation and then dies of a segmentation fault, XLA's threads working on the
    # program that the unwinding freed (jaxlib 0.10); held, the interrupt comes once the
    # compilation has ended, and the process carries on.
    done = subprocess.run([sys.executable, "-c", _COMPILED_THEN_INTERRUPTED], capture_output=True, text=True,
                          timeout=300, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split() == ["interrupted"], (done.stdout, done.stderr[-2000:])
    assert "interrupting once the compilation under way has ended" in done.stderr


def test_an_error_that_ends_a_command_after_a_ctrl_c_is_the_interrupt(tmp_path, monkeypatch, capsys):
    # pydantic's schema builder, interrupted, raises a SchemaError; JAX's compiler its own
    # error: the command was interrupted (130, no results), not failed with a traceback.
    from edla_jax.cli.main import _run, build_parser

    config = ROOT / "configs" / "staging_saturn_v.toml"
    args = build_parser().parse_args(["staging", str(config), "--no-plots", "--out", str(tmp_path / "out")])

    def interrupted_inside_compiled_code(args):
        raise RuntimeError("KeyboardInterrupt: (an error of the code the interrupt landed in)")

    args.func = interrupted_inside_compiled_code
    monkeypatch.setattr(interrupts, "_unanswered", True)
    assert _run([], args) == 130
    assert capsys.readouterr().err.strip().endswith("interrupted; no partial results were kept")
    assert not interrupts.unanswered() and not (tmp_path / "out").exists()
    with pytest.raises(RuntimeError):  # without a Ctrl-C it is the failure it says
        _run([], args)
