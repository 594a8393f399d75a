"""A resident ``edla-jax`` process that answers commands without starting again.

A command run in a fresh process spends most of a warm run's time before and around its
work: Python's start and the imports (JAX, Equinox, pydantic, matplotlib), reading and
deserialising its kept executables, the first figure's font and text set-up. ``edla-jax
serve`` keeps processes with all of that done: a later ``edla-jax COMMAND ...`` in a
shell finds the server, hands it its arguments, working folder and whether its stderr is
a terminal, and relays what the command prints and its exit status. Its files are those
of the same command run on its own (the same programs, compiled under the same
settings); only the timings differ.

A command's process is set up before JAX starts (:mod:`edla_jax.cli.main`): one CPU
device per core for the dispersion and the tuning, XLA's elemental emitters for the
others (:data:`~edla_jax.cli.main.ELEMENTAL_COMMANDS`, :func:`edla_jax.cli.main.flavour_of`).
Each of these *flavours* has its own server process; ``edla-jax serve`` starts one per
flavour asked for (``--commands``) and waits for them. The command line hands this module
what it needs of its own: its parser, its flavours and its runner of one command.

A client is served only by a server of its own installation and environment: the
socket's name holds a digest of the Python environment's prefix, the package's folder,
the cache folder, the flavour and every ``EDLA_JAX_*``, ``JAX_*``, ``XLA_*``, ``EQX_*``
variable (and the accelerators' ``CUDA_*``, ``HIP_*``, ``ROCR_*``, ``TPU_*``), so a shell
with another checkout, virtual environment or setting runs its commands itself. So does a
command when no server is running, when ``EDLA_JAX_SERVER=off``, for ``check`` and
``serve``, and for a dispersion of several processes. A server whose package source or
installed dependencies (JAX, Equinox, ...) have changed since it started answers "stale":
the client runs the command itself and the server exits. An interrupt (Ctrl-C) of the
client interrupts the command in the server, which cleans up as an interrupted run does
(exit status 130); a client that goes away interrupts it too. A server runs one command
at a time: a shell whose server is busy runs its command itself, and the threads a command
started (the package's own, named ``edla-...``: a compilation ahead of its use, an
executable being kept) end before the server takes the next one. A server exits after
``--idle-timeout`` seconds without a request.

A server's SIGINT is its own: a client's interrupt reaches the command it sent, and only
while that runs (one that arrives as it ends is dropped, not taken for a Ctrl-C of the
server's); a Ctrl-C where the server runs stops it, unless the server was started with
SIGINT ignored (``edla-jax serve &`` in a script: a shell without job control ignores
SIGINT for the commands it starts in the background), where client interrupts still work.

Frames on the socket: a tag byte, a 4-byte little-endian length and the payload. The
server greets a connection it takes with ``r``; a client not greeted within half a second
(the server is running another shell's command) runs its command itself. The client
(:mod:`edla_jax.cli.server_client`) then sends one JSON line of request; ``o``/``e``
frames carry stdout/stderr text (UTF-8), ``x`` the exit status (a decimal), ``s`` says
stale. The client sends the byte ``i`` to interrupt.
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
import json
import os
import socket
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path

from .cache_location import cache_folder
from .interrupts import INTERRUPTED

__all__ = ["pid_file", "serve", "socket_path"]

#: Environment variables that change what a command computes, on which devices, or where
#: it keeps things.
_ENV_PREFIXES = ("EDLA_JAX_", "JAX_", "XLA_", "EQX_", "CUDA_", "HIP_", "ROCR_", "TPU_")
#: Which installation a process runs: its environment's prefix (the packages it imports,
#: JAX's version among them) and this package's folder (another checkout is another
#: source).
_INSTALLATION = (sys.prefix, str(Path(__file__).resolve().parents[1]))
_SWITCH = "EDLA_JAX_SERVER"
_REQUEST_LIMIT = 1 << 20
#: The frame a server sends on taking a connection, and how long a client waits for it.
_READY = b"r" + struct.pack("<I", 0)
_BUSY_WAIT_S = 0.5
#: How long a server that has answered a command waits for the next client before it
#: collects the command's garbage (a few tenths of a second in a process holding JAX).
_COLLECT_AFTER_S = 0.05
#: The environment as the user set it: the command line sets variables of its own before
#: JAX starts (the cache's, EQX_ON_ERROR, XLA_FLAGS), and a server's identity must be
#: that of the shells it serves. Taken when the command line first imports this module,
#: before any of those.
_USER_ENVIRONMENT = dict(os.environ)


def socket_path(flavour: str, environ=None) -> Path | None:
    """Where the server of ``flavour`` for the environment ``environ`` (default: this
    process's, as the user set it) listens; None when the compilation cache is off (a
    server is worth its memory only with its programs kept)."""
    environ = _USER_ENVIRONMENT if environ is None else environ
    cache = cache_folder(environ)
    if cache is None:
        return None
    cache = str(Path(cache).expanduser().resolve())  # one folder, however it is spelt
    settings = sorted((k, v) for k, v in environ.items() if k.startswith(_ENV_PREFIXES) and k != _SWITCH)
    digest = hashlib.sha256(json.dumps([cache, flavour, settings, _INSTALLATION]).encode()).hexdigest()[:24]
    # A folder of the user's own (socket paths are limited to about 100 characters, so
    # not under the cache folder, which may be deep).
    user = os.getuid() if hasattr(os, "getuid") else os.environ.get("USERNAME", "user")
    base = Path(environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir()) / f"edla-jax-{user}"
    return base / f"{flavour}-{digest}.sock"


def pid_file(path: Path) -> Path:
    """The file beside a server's socket ``path`` that holds its process id (what
    ``edla-jax serve --stop`` signals)."""
    return path.with_suffix(".pid")


# -- frames --------------------------------------------------------------------------

def _send(conn: socket.socket, tag: bytes, payload: bytes) -> None:
    conn.sendall(tag + struct.pack("<I", len(payload)) + payload)


class _Relay:
    """A text stream whose writes go to the client as frames of one tag."""

    encoding = "utf-8"
    errors = "replace"

    def __init__(self, conn: socket.socket, tag: bytes, tty: bool):
        self._conn, self._tag, self._tty = conn, tag, tty
        self.closed = False

    def write(self, text: str) -> int:
        if text:
            try:
                _send(self._conn, self._tag, text.encode("utf-8", "replace"))
            except OSError:  # the client has gone: its watcher interrupts the command
                pass
        return len(text)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return self._tty

    def close(self) -> None:  # a logging handler that kept this stream closes it at exit
        self.closed = True

    def writable(self) -> bool:
        return True


# -- the server ----------------------------------------------------------------------

#: The installed packages whose upgrade makes a running server stale (their versions are
#: read from the installation, not from the imported modules).
_DEPENDENCIES = ("jax", "jaxlib", "equinox", "diffrax", "optax", "optimistix", "numpy", "matplotlib", "pyarrow")


def _source_digest() -> str:
    """The package's source and its dependencies' installed versions as they are on disk
    now (not cached: a server notices an edit or an upgrade)."""
    from importlib.metadata import PackageNotFoundError, version

    from ..simulation.executable_cache import source_digest_now

    digest = hashlib.sha256(source_digest_now().encode())
    for name in _DEPENDENCIES:
        try:
            digest.update(f"{name}={version(name)}".encode())
        except PackageNotFoundError:
            digest.update(f"{name} absent".encode())
    return digest.hexdigest()


def _warm_up() -> None:
    """What every command of the flavour would start by: JAX and its devices, the jobs,
    the plots (matplotlib and its fonts)."""
    import jax

    jax.devices()
    import edla_jax.cli.commands  # noqa: F401
    import edla_jax.jobs  # noqa: F401
    import edla_jax.plots  # noqa: F401
    from edla_jax.plots import workers

    workers.start()  # the figures' workers, warm for every command (stopped on exit)


def _listener(path: Path) -> socket.socket:
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    if path.exists():
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(str(path))
        except OSError:
            path.unlink(missing_ok=True)  # left by a server that was killed
        else:
            probe.close()
            raise RuntimeError(f"a server already listens at {path}")
    # Bound and listening under a name of its own first, then renamed into place: a
    # client that finds the socket can connect (between bind and listen a connection is
    # refused, and the client would run its command itself).
    making = path.with_name(f"{path.name}.{os.getpid()}")
    making.unlink(missing_ok=True)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        listener.bind(str(making))
        os.chmod(making, 0o600)
        listener.listen(16)
        os.replace(making, path)
    except BaseException:
        listener.close()
        making.unlink(missing_ok=True)
        raise
    return listener


class _Terminated(BaseException):
    """SIGTERM: not an exit status of the command that may be running."""


class _Watch:
    """Interrupts the running command when the client asks (``i``) or goes away, until
    the command has ended; ``fired`` tells an interrupt of the client's from the server's
    own (a Ctrl-C where it runs, which stops it).

    An interrupt that lands where Python ignores it (a garbage-collector callback) is
    delivered again (:meth:`redeliver`, by :func:`edla_jax.cli.interrupts.on_lost`);
    none is delivered twice otherwise, so a command's clean-up runs to its end."""

    def __init__(self, conn: socket.socket):
        # Reentrant: the SIGINT handler (:meth:`claim`) runs in the main thread, which may
        # hold the lock at that moment (in :meth:`end`).
        self.conn, self.lock, self.ended, self.fired = conn, threading.RLock(), False, False
        self.owed = False  # an interrupt fired that the SIGINT handler has not claimed yet
        self.thread = threading.Thread(target=self._run, daemon=True, name="edla-serve-watch")

    def _fire(self) -> None:
        from .interrupts import deliver

        self.fired = self.owed = True
        deliver()

    def redeliver(self) -> None:
        """Deliver again an interrupt of the client's that Python had to ignore, while the
        command runs."""
        with self.lock:
            if self.fired and not self.ended:
                self._fire()

    def claim(self) -> bool | None:
        """For the server's SIGINT handler: True for an interrupt of the client's that the
        running command is to take, False for one that the handler takes only after the
        command has ended (dropped), None where none is owed (a Ctrl-C of the server's)."""
        with self.lock:
            if not self.owed:
                return None
            self.owed = False
            return not self.ended

    def _run(self) -> None:
        while True:  # each ``i`` interrupts again
            try:
                data = self.conn.recv(1)
            except OSError:
                data = b""
            with self.lock:
                if self.ended:
                    return
                if data in (b"i", b""):
                    self._fire()
            if not data:
                return

    def end(self) -> None:
        with self.lock:
            self.ended = True


#: The watch of the command running or last run: the SIGINT handler asks it whose an
#: interrupt is.
_watch: _Watch | None = None


def _sigint_handler(ctrl_c_stops: bool):
    """The server's SIGINT handler. A client's interrupt is a SIGINT sent to the main
    thread (:func:`edla_jax.cli.interrupts.deliver`); Python takes it when the main thread
    next runs Python code, which may be after the command has ended (the thread was in
    XLA's code): that one is dropped rather than taken for a Ctrl-C of the server's.
    ``ctrl_c_stops``: whether a Ctrl-C where the server runs (no client's interrupt owed)
    raises ``KeyboardInterrupt`` (it stops the server); not for a server started with
    SIGINT ignored. Either waits for a compilation under way to end
    (:mod:`edla_jax.cli.interrupts`)."""
    from .interrupts import handler

    def take():
        watch = _watch
        whose = None if watch is None else watch.claim()
        if whose is False:
            return
        if whose or ctrl_c_stops:
            raise KeyboardInterrupt

    return handler(take)


#: How long a server waits for the threads a command started before it takes the next
#: command anyway (a compilation ahead of its use takes seconds).
_THREADS_WAIT_S = 120.0


def _own_threads() -> set[threading.Thread]:
    """The package's threads running now (the server's own watches aside)."""
    return {t for t in threading.enumerate()
            if t.name.startswith("edla-") and not t.name.startswith("edla-serve-") and t.is_alive()}


def _join_threads(threads, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    for thread in threads:
        thread.join(max(0.0, deadline - time.monotonic()))


def _answer(conn: socket.socket, request: dict, run, log, interrupted: bool = False) -> int:
    """Run the request's command here (``run(argv)``) with its output relayed, log it and
    answer its exit status (logged first: once answered, the client may read the log);
    returns the status. ``interrupted``: the client was interrupted before the command
    started, which then does not run (130)."""
    t0 = time.perf_counter()
    if interrupted:
        print(f"edla-jax serve: {' '.join(request['argv'])} -> exit 130 in 0.00 s (interrupted before it ran)",
              file=log, flush=True)
        with contextlib.suppress(OSError):
            _send(conn, b"e", INTERRUPTED.encode() + b"\n")
            _send(conn, b"x", b"130")
        return 130
    global _watch
    watch = _watch = _Watch(conn)
    before = _own_threads()
    saved = sys.stdout, sys.stderr, os.getcwd()
    tty = bool(request.get("tty"))
    code = 1
    try:
        try:
            sys.stdout, sys.stderr = _Relay(conn, b"o", tty), _Relay(conn, b"e", tty)
            watch.thread.start()
            os.chdir(request["cwd"])
            code = run(list(request["argv"]))
        except SystemExit as exc:  # argparse, a refused setting
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        except (KeyboardInterrupt, Exception) as err:
            if watch.fired:  # the client's interrupt (come out of compiled code as its error, maybe)
                print(INTERRUPTED, file=sys.stderr)
                code = 130
            elif isinstance(err, KeyboardInterrupt):  # a Ctrl-C where the server runs: it stops
                raise
            else:  # a failure of the command: its traceback, as a console run shows it
                import traceback

                traceback.print_exc()
                code = 1
        finally:
            watch.end()
    except KeyboardInterrupt:  # the client's interrupt, arriving as the command ended
        if not watch.fired:
            raise
    finally:
        sys.stdout, sys.stderr = saved[0], saved[1]
        os.chdir(saved[2])
    print(f"edla-jax serve: {' '.join(request['argv'])} -> exit {int(code or 0)} in "
          f"{time.perf_counter() - t0:.2f} s", file=log, flush=True)
    try:
        _send(conn, b"x", str(int(code or 0)).encode())
    except OSError:
        pass
    # Answered first (an interrupted client returns at once); the next command then finds
    # no thread of this one still writing into the stderr of the moment or competing for
    # the cores.
    _join_threads(_own_threads() - before, _THREADS_WAIT_S)
    return int(code or 0)


def _serve_one(flavour: str, idle_timeout_s: float, run, log) -> int:
    """The server of one flavour, in this process (set up for that flavour already)."""
    import faulthandler

    # A resident process that crashes (a fault in compiled code) leaves every thread's
    # stack in its log, where its user looks for why the commands run alone now.
    with contextlib.suppress(AttributeError, OSError, ValueError):  # a log without a file descriptor
        faulthandler.enable(file=log, all_threads=True)
    started_source = _source_digest()
    path = socket_path(flavour)
    if not hasattr(socket, "AF_UNIX"):
        print("edla-jax: error: serve: this system has no Unix sockets", file=log)
        return 2
    if path is None:
        print("edla-jax: error: serve: the compilation cache is off (EDLA_JAX_CACHE_DIR); a server keeps "
              "nothing without it", file=log)
        return 2
    try:
        _warm_up()
    except ValueError as err:  # a setting of the figures' workers
        print(f"edla-jax: error: serve: {err}", file=log)
        return 2
    try:
        listener = _listener(path)
    except RuntimeError as err:
        print(f"edla-jax: error: serve: {err}", file=log)
        return 2
    pid = pid_file(path)
    pid.write_text(f"{os.getpid()}\n")
    print(f"edla-jax serve: {flavour} commands at {path} (pid {os.getpid()}; idle timeout {idle_timeout_s:g} s)",
          file=log, flush=True)
    import signal

    stopping: list[int] = []

    def terminate(signum, frame):
        # The exception cuts a running command short; raised where Python ignores
        # exceptions (a garbage-collector callback), the closed listener and the flag
        # still end the loop.
        stopping.append(signum)
        listener.close()
        raise _Terminated

    signal.signal(signal.SIGTERM, terminate)  # the socket is removed on the way out
    # Started with SIGINT ignored (in the background), a Ctrl-C does not stop it.
    ctrl_c_stops = signal.getsignal(signal.SIGINT) is not signal.SIG_IGN
    signal.signal(signal.SIGINT, _sigint_handler(ctrl_c_stops))
    from .interrupts import listen, on_lost

    listen(sys.modules["jax"])  # imported by the warm-up
    on_lost(lambda: _watch is not None and _watch.redeliver())
    try:
        collect = False  # the last command's garbage: collected once no client is waiting
        while not stopping:
            try:
                listener.settimeout(_COLLECT_AFTER_S if collect else idle_timeout_s)
                conn, _ = listener.accept()
            except socket.timeout:
                if collect:
                    # Not before: a client arriving meanwhile would wait for the collection
                    # and might take the server for busy.
                    gc.collect()
                    collect = False
                    continue
                print(f"edla-jax serve: {flavour}: idle for {idle_timeout_s:g} s, exiting", file=log, flush=True)
                return 0
            except KeyboardInterrupt:  # a Ctrl-C where the server runs
                print(f"edla-jax serve: {flavour}: stopped", file=log, flush=True)
                return 0
            except OSError:
                if stopping:  # the listener closed by SIGTERM
                    break
                raise
            with conn:
                try:
                    conn.sendall(_READY)
                except OSError:  # a client that stopped waiting (this server was busy)
                    continue
                request, early = _read_request(conn)
                if request is None:
                    continue
                if _source_digest() != started_source:
                    _send(conn, b"s", b"")
                    print(f"edla-jax serve: {flavour}: the package or its dependencies changed since this "
                          "server started; exiting", file=log, flush=True)
                    return 0
                _answer(conn, request, run, log, interrupted=b"i" in early)
                collect = True
        raise _Terminated
    except _Terminated:  # a command running then is cut short, as a console run's is
        print(f"edla-jax serve: {flavour}: terminated", file=log, flush=True)
        return 143
    finally:
        listener.close()
        path.unlink(missing_ok=True)
        pid.unlink(missing_ok=True)


def _read_request(conn: socket.socket) -> tuple[dict | None, bytes]:
    """The request line, and what the client sent after it: an ``i`` there is an interrupt
    that came before the command started (read with the line, it is not in the socket any
    more for the watch to see)."""
    conn.settimeout(10.0)
    data = b""
    try:
        while b"\n" not in data and len(data) < _REQUEST_LIMIT:
            chunk = conn.recv(65536)
            if not chunk:
                return None, b""
            data += chunk
        line, _, rest = data.partition(b"\n")
        request = json.loads(line)
    except (OSError, ValueError):
        return None, b""
    finally:
        conn.settimeout(None)
    ok = (isinstance(request, dict) and isinstance(request.get("argv"), list)
          and all(isinstance(a, str) for a in request["argv"]) and isinstance(request.get("cwd"), str))
    return (request if ok else None), rest


def serve(flavours: list[str], idle_timeout_s: float, set_up, run, log=None) -> int:
    """Serve the commands of ``flavours`` until each server has been idle for
    ``idle_timeout_s`` s: one flavour in this process (``set_up(flavour)`` prepares the
    process before JAX starts; ``run(argv)`` runs one command and returns its exit
    status), several as child processes of this one."""
    log = sys.stderr if log is None else log
    if len(flavours) == 1:
        set_up(flavours[0])
        return _serve_one(flavours[0], idle_timeout_s, run, log)
    import signal
    import subprocess

    # Each child sets itself up from the environment the user gave this process.
    children = [subprocess.Popen([sys.executable, "-m", "edla_jax", "serve", "--flavour", f,
                                  "--idle-timeout", str(idle_timeout_s)], env=dict(_USER_ENVIRONMENT))
                for f in flavours]

    def stop(signum, frame):
        for child in children:
            child.send_signal(signum)

    # A SIGINT ignored (a server started in the background) stays ignored here; the
    # children inherit that too.
    for signum in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, stop)
    codes = [child.wait() for child in children]
    return max(codes)
