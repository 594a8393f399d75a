"""Figures drawn on worker processes while the command builds the next one.

Drawing a figure (its constrained layout, the text and tick extents, the Agg rendering
and the PNG) is about three quarters of a figure's cost, all of it Python on one core;
building its artists is the rest. A resident server (``edla-jax serve``) starts worker
processes when it starts, and a console run does where ``EDLA_JAX_FIGURE_WORKERS`` asks
for them (before its job, so that their imports overlap it). Inside
:func:`drawn_in_parallel`, :func:`~edla_jax.plots.style.save_figure` hands each built
figure, pickled, to a worker and returns at once; the block ends when every figure is on
disk, so a command's output folder is complete before it is committed. The PNGs are those
drawn in process, byte for byte (the figure is the same artists, on an Agg canvas of the
same DPI).

Without started workers (library calls, a console run without the variable, ``0``), or
for a figure that does not pickle, a figure is drawn where it was built. A worker that
dies (killed, out of memory) loses nothing: the figures it held are drawn in process.

The workers import matplotlib and never JAX: a figure's arrays are NumPy's.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import threading

__all__ = ["drawn_in_parallel", "start", "shutdown", "submit", "worker_count"]

#: Worker processes to start (0: none, figures are drawn where they are built).
ENV_WORKERS = "EDLA_JAX_FIGURE_WORKERS"

_lock = threading.Lock()
_pool = None  # concurrent.futures.ProcessPoolExecutor, once started
_wanted = 0  # the pool's processes: a pool broken by a dead worker is started again with as many
_broken = False  # a dead worker broke the pool: stopped when the open block ends
_warming: list = []  # the workers' first tasks: done once their imports are
_patient = False  # the worker count was asked for: figures wait for the workers' imports
_pending: list | None = None  # (future, pickled figure, path) of the open drawn_in_parallel block


def worker_count(environ=None) -> int:
    """How many workers :func:`start` starts: ``EDLA_JAX_FIGURE_WORKERS`` if set, else
    two on a machine of two cores or more (a command's figures are a handful: two workers
    draw them about as fast as more would, and leave the other cores alone), none on one.

    Raises:
        ValueError: the variable is not a whole number >= 0.
    """
    environ = os.environ if environ is None else environ
    text = environ.get(ENV_WORKERS, "").strip()
    if text:
        try:
            value = int(text)
        except ValueError:
            value = -1
        if value < 0:
            raise ValueError(f"{ENV_WORKERS}={text!r}: expected a whole number of processes >= 0 "
                             "(0 draws the figures in the command's own process)")
        return value
    return 2 if (os.cpu_count() or 1) >= 2 else 0


def _warm() -> None:
    """A worker's first task: it runs once the worker's imports are done."""


#: How often a worker checks that the process that started it is still there.
_PARENT_CHECK_S = 1.0


def _exit_with_parent(parent: int) -> None:
    """A worker's thread: end the worker when the process that started it has gone. A
    killed command or server (SIGKILL, out of memory) cannot stop its workers, which
    would otherwise wait on their queue for ever."""
    import time

    while os.getppid() == parent:
        time.sleep(_PARENT_CHECK_S)
    os._exit(0)


def _worker_init() -> None:
    import signal

    # Ctrl-C reaches the whole process group: the command answers it and ends the block,
    # and a worker's traceback would only clutter the terminal.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True,
                     name="edla-figures-parent").start()
    from . import style  # noqa: F401  (matplotlib, its Agg backend, the project's style)


def start(processes: int | None = None) -> int:
    """Start the worker processes (once per process; later calls do nothing) and return
    how many run. They are spawned, not forked: the command's process may run JAX's
    threads by the time a worker is needed.

    ``processes`` (default: :func:`worker_count`): with a count asked for (here or by
    ``EDLA_JAX_FIGURE_WORKERS``) every figure goes to the workers; by default a figure
    made while they are still importing is drawn in process instead."""
    patient = processes is not None or os.environ.get(ENV_WORKERS, "").strip() != ""
    return _start(worker_count() if processes is None else processes, patient)


_exit_handler_registered = False


def _start(n: int, patient: bool) -> int:
    global _pool, _wanted, _patient, _exit_handler_registered
    with _lock:
        if _pool is not None:
            return _wanted
        _wanted, _patient = n, patient
        if n <= 0:
            return 0
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        _pool = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                                    initializer=_worker_init)
        if not _exit_handler_registered:
            import atexit

            # A console run ends by the exit handlers and os._exit: without this, the
            # workers would be left reading a closed queue.
            atexit.register(shutdown)
            _exit_handler_registered = True
        # Spawn them all now, so that their imports overlap the command's.
        _warming[:] = [_pool.submit(_warm) for _ in range(n)]
        return n


def shutdown(restartable: bool = False) -> None:
    """Stop the workers (a finished console run, a server that exits); ``restartable``:
    the next :func:`drawn_in_parallel` block starts them again (after a dead worker)."""
    global _pool, _wanted, _broken
    with _lock:
        pool, _pool = _pool, None
        _broken = False
        if not restartable:
            _wanted = 0
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=True)


def _draw_pickled(blob: bytes, path: str) -> None:
    """Draw the pickled figure to ``path`` (in a worker; in process where one died)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from .style import save_figure

    fig = pickle.loads(blob)
    FigureCanvasAgg(fig)
    save_figure(fig, path)


def _imports_jax() -> bool:
    """Whether this process has imported JAX (a worker must not: a figure holding a JAX
    array would make it)."""
    import sys

    return "jax" in sys.modules


def submit(fig, path) -> bool:
    """Hand ``fig`` to a worker to be drawn to ``path`` inside an open
    :func:`drawn_in_parallel` block; False (the caller draws it) when there is no such
    block, no worker or none done with its imports yet, or the figure does not pickle."""
    global _broken
    if _pending is None or _pool is None:
        return False
    if not _patient and not all(future.done() for future in _warming):
        return False  # a worker still importing: drawing here is sooner than waiting for it
    try:
        blob = pickle.dumps(fig, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:  # an artist that does not pickle: drawn here
        return False
    # Absolute: a worker stays in the folder it started in, and a server moves to each
    # client's.
    path = os.path.abspath(path)
    try:
        future = _pool.submit(_draw_pickled, blob, path)
    except RuntimeError:  # a pool broken by a dead worker
        _broken = True
        return False
    _pending.append((future, blob, path))
    return True


def _settle(pending) -> None:
    """Drop the figures no worker has begun and wait for those being drawn."""
    for future, _, _ in pending:
        future.cancel()
    for future, _, _ in pending:
        with contextlib.suppress(BaseException):
            future.exception()


@contextlib.contextmanager
def drawn_in_parallel():
    """Inside the block, started workers draw the figures that
    :func:`~edla_jax.plots.style.save_figure` is given; on leaving it every figure is on
    disk (a worker's error is raised here, as if the figure had been drawn in process).
    A block left by an exception (an interrupt) waits for the figures being drawn and
    drops the others, so that nothing writes into a folder that is being removed."""
    global _pending
    from concurrent.futures.process import BrokenProcessPool

    if _pending is not None or (_pool is None and _wanted <= 0):  # nested, or no workers
        yield
        return
    if _pool is None:  # stopped after a dead worker: fresh ones, as patient as those
        _start(_wanted, _patient)
    from . import style

    _pending = []
    style.set_figure_sink(submit)
    try:
        yield
    except BaseException:
        style.set_figure_sink(None)
        pending, _pending = _pending, None
        _settle(pending)
        raise
    style.set_figure_sink(None)
    pending, _pending = _pending, None
    broken = False
    try:
        for future, blob, path in pending:
            if future.cancel():  # no worker has taken it yet: drawn here meanwhile
                _draw_pickled(blob, path)
                continue
            try:
                future.result()
            except BrokenProcessPool:  # a worker died: this figure is drawn here
                broken = True
                _draw_pickled(blob, path)
    except BaseException:  # a figure's error, or an interrupt while waiting
        _settle(pending)
        raise
    finally:
        if broken or _broken:
            shutdown(restartable=True)
