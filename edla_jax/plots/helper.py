"""A console command's figures built and drawn by a process forked at its start.

A figure costs a command the import of matplotlib and then the building and drawing of
its artists, all of it Python on one core, after the job that it shows. A console run of
``simulate``, ``dispersion``, the nominal ``optimise``, ``staging`` or ``ascent`` (whose
figures' modules import no JAX: what they need of JAX's, the optimisation's limit mesh and
the staging theory's curves, is computed before, by
:func:`~edla_jax.plots.optimise_data.figure_data` and
:mod:`edla_jax.plots.ascent_data`) forks one *helper* process once its config has been
read, before anything numeric is imported (no thread runs yet, so the
fork is safe): the helper imports matplotlib on the other core while the command imports
JAX and runs its job. The command then hands it the figure functions by name, with their
NumPy arguments (:meth:`FigureCalls.draw`), and writes its other files while the helper
draws; the block of :func:`figures_drawn` ends once every figure is on disk, so the
output folder is complete when its writer commits it. The command itself never imports
matplotlib.

The command waits while its figures are drawn, so the helper draws on every core it may
use: it forks a drawing process per job (matplotlib imported and the job's arrays
unpickled once, in the helper, and shared), as many at once as there are cores (four at
most), and splits the calls that draw several figures (``plot_trajectory``,
``plot_optimisation``, ``plot_dispersion``, ``plot_guided_dispersion``, ``plot_ascent``)
into that many parts (their ``part=(k, n)``), each drawn by a process of its own. The
helper and its drawing processes form a process group of their own, stopped as one.

Anything that goes wrong on the helper's side draws the figure in the command's own
process, as if there were no helper: an argument that does not pickle or holds anything
but Python's, NumPy's and the figure modules' own objects (which could import JAX in the
helper), a helper that
died or was never forked, a figure that raised (drawn again in process, it raises there,
where the command reports it). A block left by an exception (an interrupt) stops the
helper first, so that nothing writes into a folder that is being removed.

The helper runs where the command line asks for it (:func:`allow`: a console run that
draws figures and starts no figure workers), on Linux, for a process that may use two
cores or more, and not where ``EDLA_JAX_FIGURE_HELPER`` is ``0``. Library calls draw in
process.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import sys
import threading
from pathlib import Path

__all__ = ["ENV_HELPER", "FigureCalls", "FolderPaths", "allow", "figures_drawn", "start", "stop"]

#: ``0`` (or ``off``): no helper process; the figures are drawn in the command's process.
ENV_HELPER = "EDLA_JAX_FIGURE_HELPER"

_allowed = False
_conn = None  # the command's end of the pipe to its helper, while one runs
_pid: int | None = None


def allow() -> None:
    """Let :func:`start` fork a helper in this process (the command line, for a console run)."""
    global _allowed
    _allowed = True


def _cores() -> int:
    """The cores this process may run on (its affinity, where the system tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _wanted() -> bool:
    text = os.environ.get(ENV_HELPER, "").strip().lower()
    return text not in ("0", "off", "no", "false") and _cores() >= 2


def start() -> bool:
    """Fork the helper, once per process; True where one runs. None is forked where
    :func:`allow` was not called, where this process may use one core only, where
    ``EDLA_JAX_FIGURE_HELPER`` says no, off Linux, or where a fork would not be safe: JAX
    imported, or a thread running besides this one."""
    global _conn, _pid
    if _conn is not None:
        return True
    # Linux alone: a fork without an exec is what its runtime supports for a process
    # that then imports matplotlib; macOS's does not promise it.
    if not (_allowed and _wanted() and sys.platform.startswith("linux")) or "jax" in sys.modules \
            or threading.active_count() > 1:
        return False
    from multiprocessing.connection import Pipe

    ours, theirs = Pipe()
    pid = os.fork()
    if pid == 0:  # the helper: never returns
        ours.close()
        _serve(theirs)
    theirs.close()
    with contextlib.suppress(OSError):  # its own group (the helper sets it too: whichever runs first)
        os.setpgid(pid, pid)
    _conn, _pid = ours, pid
    import atexit

    # Every block has waited for its figures by the time the command ends: the helper is
    # stopped then, and reaped, rather than left to end on its own.
    atexit.register(stop)
    return True


def stop() -> None:
    """End the helper now (an interrupted block, the command's end) and reap it."""
    global _conn, _pid
    conn, pid, _conn, _pid = _conn, _pid, None, None
    if conn is not None:
        conn.close()
    if pid is not None:
        import signal

        try:  # the helper's group: the helper and its drawing processes
            os.killpg(pid, signal.SIGKILL)
        except OSError:  # not a group leader yet
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(OSError):
            os.waitpid(pid, 0)


def _width() -> int:
    """The helper's drawing processes at once: the command waits while they draw, so
    every core of this process's affinity is theirs (four at most: a command has a
    handful of figures)."""
    return max(1, min(_cores(), 4))


def _serve(conn) -> None:
    """The helper's life: matplotlib's import, then the command's jobs until it closes
    its end of the pipe (it ended, or died).

    Each job is unpickled here once and drawn by processes forked from this one (so
    neither matplotlib nor the job's arrays are loaded again), up to :func:`_width` at a
    time: a function that takes ``part`` (:func:`_parts`) as that many parts, each in a
    process of its own, any other whole. Replies go back in the order the jobs came, one per job."""
    try:
        import signal

        # Ctrl-C reaches the command's process group: the command answers it (and stops
        # this one, whose own group holds its drawing processes too).
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with contextlib.suppress(OSError):
            os.setpgid(0, 0)
        # Out of the terminal's foreground group, a write to it (a warning) would stop the
        # process where the terminal says so (``stty tostop``); ignored, it is written.
        signal.signal(signal.SIGTTOU, signal.SIG_IGN)
        # The command's files stay the command's: an inherited descriptor (its output
        # folder's lock) would outlive it here.
        fd = conn.fileno()
        os.closerange(3, fd)
        os.closerange(fd + 1, 1 << 16)
        from . import style  # noqa: F401  (matplotlib, its Agg canvas, the project's style)

        _dispatch(conn, _width())
    finally:
        os._exit(0)


def _parts(function, width: int) -> int:
    """The parts a call of ``function`` is drawn in: ``width`` for a figure function that
    takes ``part=(k, n)`` (:func:`edla_jax.plots.style.of_part`), else one."""
    import inspect

    return width if "part" in inspect.signature(function).parameters else 1


def _dispatch(conn, width: int) -> None:
    """:func:`_serve`'s loop: ``conn`` the command's end, ``width`` processes at most."""
    import importlib
    import signal
    import traceback
    from collections import deque
    from multiprocessing.connection import wait

    waiting: deque = deque()  # (job number, part, parts, call) not started yet
    running: dict = {}  # a drawing process's reply end -> (job number, part, its pid)
    replies: dict[int, list] = {}  # job number -> the replies of its parts, by part
    received = sent = 0
    while True:
        while waiting and len(running) < width:
            number, k, n, call = waiting.popleft()
            reader, pid = _start_part(conn, call, k, n)
            running[reader] = (number, k, pid)
        for end in wait([conn, *running]):
            if end is not conn:
                number, k, pid = running.pop(end)
                replies[number][k] = _reply_of(end, pid)
                continue
            try:
                blob = conn.recv_bytes()
            except (EOFError, OSError):  # the command has ended: so does this
                for _, _, pid in running.values():
                    if pid is not None:
                        with contextlib.suppress(OSError):
                            os.kill(pid, signal.SIGKILL)
                return
            number, received = received, received + 1
            try:
                module, function, args, kwargs = pickle.loads(blob)
                call = (getattr(importlib.import_module(module), function), args, kwargs)
                n = _parts(call[0], width)
            except BaseException:  # drawn again in the command's process, where it is reported
                replies[number] = [("failed", traceback.format_exc())]
                continue
            replies[number] = [None] * n
            waiting.extend((number, k, n, call) for k in range(n))
        while sent in replies and all(r is not None for r in replies[sent]):
            parts = replies.pop(sent)
            failed = [r for r in parts if r[0] != "done"]
            conn.send(failed[0] if failed else ("done", [name for r in parts for name in r[1]]))
            sent += 1


def _start_part(conn, call: tuple, k: int, n: int):
    """Part ``k`` of ``n`` of ``call`` drawn by a process forked from the helper: (the end
    its reply comes from, its pid); drawn in the helper itself (pid None) where no process
    can be forked."""
    from multiprocessing.connection import Pipe

    reader, writer = Pipe(duplex=False)
    try:
        pid = os.fork()
    except OSError:  # no process to spare: drawn here
        writer.send(_run_part(call, k, n))
        pid = None
    if pid == 0:  # a drawing process: one part, then gone
        try:
            conn.close()
            reader.close()
            writer.send(_run_part(call, k, n))
        finally:
            os._exit(0)
    writer.close()
    return reader, pid


def _reply_of(end, pid: int | None) -> tuple:
    """The reply of the drawing process ``pid`` on ``end`` (a failure where it died), the
    process reaped."""
    try:
        reply = end.recv()
    except (EOFError, OSError):
        reply = ("failed", "the figure's drawing process died")
    end.close()
    if pid is not None:
        with contextlib.suppress(OSError):
            os.waitpid(pid, 0)
    return reply


#: The names a :class:`FolderPaths` was asked for in the helper's current job.
_asked: list[str] = []


def _run_part(call: tuple, k: int, n: int) -> tuple:
    """``("done", names)``, the file names part ``k`` of ``n`` of the call asked for, or
    ``("failed", text)``."""
    import traceback

    function, args, kwargs = call
    _asked.clear()
    try:
        function(*args, **kwargs, **({"part": (k, n)} if n > 1 else {}))
        return ("done", list(_asked))
    except BaseException:  # drawn again in the command's process, where it is reported
        return ("failed", traceback.format_exc())


class FolderPaths:
    """The path function of a result writer's figures (``name -> path``): in the
    command's process each name is the writer's (:meth:`edla_jax.io.ResultWriter.path`);
    pickled for the helper, it is a path in the writer's temporary folder, and the names
    asked for there are the writer's once the helper has drawn them."""

    def __init__(self, writer):
        self._writer = writer

    def __call__(self, name: str) -> Path:
        return self._writer.path(name)

    def __reduce__(self):
        return (_HelperPaths, (str(self._writer.temporary_folder),))


class _HelperPaths:
    """:class:`FolderPaths` in the helper: paths in the writer's temporary folder."""

    def __init__(self, folder: str):
        self._folder = Path(folder)

    def __call__(self, name: str) -> Path:
        _asked.append(name)
        path = self._folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        return path


class FigureCalls:
    """The figures of one writer's block (:func:`figures_drawn`)."""

    def __init__(self, writer):
        self.paths = FolderPaths(writer)
        self._writer = writer
        self._sent: list[tuple[str, str, tuple, dict]] = []

    def draw(self, function: str, *args, **kwargs) -> None:
        """``edla_jax.plots.<function>(*args, **kwargs)``: on the helper where one runs
        (its path argument :attr:`paths`, or paths of it), else here at once."""
        from . import _MODULES

        module = f"{__package__}.{_MODULES[function]}"
        if _conn is not None:
            try:
                blob = _dumps_without_jax((module, function, args, kwargs))
            except Exception:  # an argument that does not pickle, or holds JAX: drawn here
                blob = None
            if blob is not None:
                try:
                    _conn.send_bytes(blob)
                    self._sent.append((module, function, args, kwargs))
                    return
                except OSError:  # the helper died
                    stop()
        _call(module, function, args, kwargs)

    def wait(self) -> None:
        """Until every figure sent is on disk; a figure the helper did not draw is drawn here."""
        while self._sent:
            reply = None
            if _conn is not None:
                try:
                    reply = _conn.recv()
                except (EOFError, OSError):  # the helper died: the rest is drawn here
                    stop()
            module, function, args, kwargs = self._sent.pop(0)
            if reply is not None and reply[0] == "done":
                for name in reply[1]:
                    self._writer.path(name)  # the writer's file now
            else:
                _call(module, function, args, kwargs)

    def abandon(self) -> None:
        """Drop the figures not yet drawn (the block ends by an exception, an interrupt
        among them): the helper, which may be drawing one, is stopped."""
        if self._sent:
            self._sent = []
            stop()


#: The modules whose objects a job may hold: unpickled in the helper, an object of any
#: other module imports that module there, and one of JAX's (or of a module that imports
#: JAX) would cost it seconds of start-up and start the threads a fork must not meet.
_PLAIN_MODULES = ("builtins", "collections", "datetime", "numpy", "pathlib", "types")


class _PlainOnly(pickle.Pickler):
    def reducer_override(self, obj):
        module = type(obj).__module__
        if module.partition(".")[0] not in _PLAIN_MODULES and not module.startswith(f"{__package__}."):
            raise TypeError(f"a {module}.{type(obj).__name__} is not for the figure helper")
        return NotImplemented


def _dumps_without_jax(job) -> bytes:
    """``job`` pickled, refusing any object but Python's, NumPy's and the figure modules'
    own (a JAX array, an Equinox module, a job's result among the arguments)."""
    import io

    buffer = io.BytesIO()
    _PlainOnly(buffer, protocol=pickle.HIGHEST_PROTOCOL).dump(job)
    return buffer.getvalue()


def _call(module: str, function: str, args: tuple, kwargs: dict) -> None:
    import importlib

    getattr(importlib.import_module(module), function)(*args, **kwargs)


@contextlib.contextmanager
def figures_drawn(writer):
    """The block of a writer's figures: yields its :class:`FigureCalls`; on leaving it
    every figure is on disk (drawn by the helper, by the figure workers of
    :mod:`edla_jax.plots.workers` where a server started them, or here)."""
    from .workers import drawn_in_parallel

    with drawn_in_parallel():
        calls = FigureCalls(writer)
        try:
            yield calls
            calls.wait()
        except BaseException:
            calls.abandon()
            raise
