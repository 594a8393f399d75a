"""Ctrl-C (SIGINT) in a process that compiles XLA programs: taken after a compilation,
never during one.

JAX waits for an XLA compilation in C++, checking Python's signals every 200 ms
(``BlockUntilReadyWithCancel`` in jaxlib), and a ``KeyboardInterrupt`` raised there
abandons the wait while XLA's compiler threads go on with the program. Measured on this
project's Shuttle optimisation interrupted in its first compilation: the unwinding frees
the program under those threads, and a resident server then died of a segmentation fault
(the console's run ended before it could); or the interrupt came back as the compiler's
error, which a fallback path took for a failed compilation, and the command ran to its
end. So a SIGINT that arrives while the main thread is compiling waits: the handler
notes it (and says so on stderr, once), and it is delivered again as soon as that
compilation has ended, seconds later at most. One that arrives while JAX is being
imported waits for the import's end likewise (an exception raised inside it unwinds
through jaxlib's extensions, which aborts the process).

A ``KeyboardInterrupt`` can also land where Python ignores it: raised in a
garbage-collector callback (JAX's own runs at every collection) or a ``__del__``, it
goes to :data:`sys.unraisablehook` and the command ran on. The hook of :func:`on_lost`
delivers such an interrupt again (a console run's until the command line has taken it:
:func:`taken`); one that lands in compiled code and comes out as that code's error
(pydantic's schema builder raises a ``SchemaError``) is the interrupt too, for the
command line (:func:`unanswered`).

A compilation is the span of JAX's ``/jax/core/compile/backend_compile_duration`` event
(its start is recorded as a scalar, its end as a duration, also when it fails), in the
main thread: only there does Python take a signal. :func:`handler` wraps what a process
does with a SIGINT (raise ``KeyboardInterrupt``, or the server's own choice) in that
wait; :func:`install_console` sets it for a console run.
"""

from __future__ import annotations

import signal
import sys
import threading
from typing import Callable

__all__ = ["INTERRUPTED", "compiling", "deliver", "handler", "install_console", "listen", "on_lost",
           "redeliver_console", "taken", "unanswered"]

#: What an interrupted command says last on stderr (exit status 130).
INTERRUPTED = "edla-jax: interrupted; no partial results were kept"

#: JAX's event around each backend compilation (jax._src.dispatch.BACKEND_COMPILE_EVENT).
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"

_compiling = 0  # compilations under way in the main thread
_deferred = False  # a SIGINT arrived during one (or during JAX's import) and waits for its end
_listening = False
_unanswered = False  # a console run's KeyboardInterrupt raised that the command line has not taken
_lost_action: Callable[[], None] | None = None  # what on_lost was given
_previous_hook = None


def compiling() -> bool:
    """Whether the main thread is inside an XLA compilation now."""
    return _compiling > 0


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _started(event: str, value, **kwargs) -> None:
    global _compiling
    if event == COMPILE_EVENT and _in_main_thread():
        _compiling += 1


def deliver() -> None:
    """Deliver a SIGINT to the main thread, from any thread: a real signal where the system
    has ``pthread_kill`` (it ends a sleep or a wait for a lock there, which
    ``_thread.interrupt_main`` does not), else ``interrupt_main``."""
    if hasattr(signal, "pthread_kill"):
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
    else:
        import _thread

        _thread.interrupt_main()


def _deliver_deferred() -> None:
    global _deferred
    if _deferred and not _waiting():
        _deferred = False
        # Taken by the handler at the next step of the main thread's Python code (the
        # compilation's caller, the importer of JAX), now that XLA is done.
        deliver()


def _finished(event: str, duration_s: float, **kwargs) -> None:
    global _compiling
    if event != COMPILE_EVENT or not _in_main_thread():
        return
    _compiling = max(0, _compiling - 1)
    _deliver_deferred()


def listen(jax) -> None:
    """Follow JAX's compilations (once per process): call with the imported ``jax``, or
    hand to :func:`edla_jax.on_jax_import` (which calls it as JAX's import ends: an
    interrupt held during the import is delivered then)."""
    global _listening
    if not _listening:
        try:
            import jax.monitoring

            jax.monitoring.register_scalar_listener(_started)
            jax.monitoring.register_event_duration_secs_listener(_finished)
            _listening = True
        except Exception:  # a JAX without these events: interrupts are taken as they come
            pass
    _deliver_deferred()


def _waiting() -> bool:
    """Whether a SIGINT must wait now: a compilation in the main thread, or JAX's import."""
    from ..lazy_imports import being_imported

    return _compiling > 0 or being_imported("jax", "jaxlib")


def unanswered() -> bool:
    """Whether a console run's interrupt has been raised and not taken yet: an error that
    ends the command now is that interrupt, come out of compiled code as its own error."""
    return _unanswered


def taken() -> None:
    """The command line has taken the interrupt (its ``except KeyboardInterrupt``): no
    more deliveries."""
    global _unanswered
    _unanswered = False


def _unraisable(unraisable) -> None:
    """:data:`sys.unraisablehook` while :func:`on_lost` is set: an interrupt that Python
    had to ignore is delivered again (and not printed); anything else goes on to the
    hook before this one."""
    exc_type = getattr(unraisable, "exc_type", None)
    if _lost_action is not None and isinstance(exc_type, type) and issubclass(exc_type, KeyboardInterrupt):
        # Shortly, from a thread: delivered at once, it could land in the same callback.
        timer = threading.Timer(0.01, _lost_action)
        timer.daemon = True
        timer.start()
        return
    (_previous_hook or sys.__unraisablehook__)(unraisable)


def on_lost(action: Callable[[], None]) -> None:
    """Call ``action()`` (from a thread of its own) whenever a ``KeyboardInterrupt`` is
    raised where Python ignores it; it delivers the interrupt again where that is still
    wanted (the console's: :func:`redeliver_console`)."""
    global _lost_action, _previous_hook
    if sys.unraisablehook is not _unraisable:
        _previous_hook = sys.unraisablehook
        sys.unraisablehook = _unraisable
    _lost_action = action


def redeliver_console() -> None:
    """A console run's lost interrupt, delivered again unless the command line has taken
    one since."""
    if _unanswered:
        deliver()


def _say_waiting() -> None:
    try:
        print("edla-jax: interrupting once the compilation under way has ended...", file=sys.stderr, flush=True)
    except (OSError, RuntimeError, ValueError):  # a stream closed, or being written by the code interrupted
        pass


def _raise_until_taken() -> None:
    """A console run's interrupt: raised, and noted until :func:`taken` (so that one
    Python had to ignore is delivered again: :func:`on_lost`)."""
    global _unanswered
    _unanswered = True
    raise KeyboardInterrupt


def handler(take: Callable[[], None], notice: Callable[[], None] | None = _say_waiting):
    """A SIGINT handler that holds a SIGINT arriving during a compilation in the main
    thread (or JAX's import) until it ends (``notice()`` says so, once per wait) and
    otherwise calls ``take()``: it raises ``KeyboardInterrupt`` to interrupt, or returns
    to drop the signal."""

    def handle(signum, frame):
        global _deferred
        if _waiting():
            if not _deferred and notice is not None and _compiling:  # an import ends sooner
                notice()
            _deferred = True
            return
        take()

    return handle


def install_console() -> bool:
    """For a console run: where SIGINT has Python's default handler (not ignored, as in a
    script's background command, nor set by an embedding program), replace it with
    :func:`handler` and follow JAX's compilations once JAX is imported. True where set."""
    if not _in_main_thread() or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return False
    signal.signal(signal.SIGINT, handler(_raise_until_taken))
    on_lost(redeliver_console)
    from .. import on_jax_import

    on_jax_import(listen)
    return True
