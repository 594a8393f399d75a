"""The client of :mod:`edla_jax.cli.server`: a console command hands itself to a running
server of its environment and flavour, relays what the command prints there and returns
its exit status; or answers None, and the command runs in its own process.

A Ctrl-C while a command is served does not raise here: each one is sent to the server
(the byte ``i``), where the command is interrupted and answers 130."""

from __future__ import annotations

import json
import os
import socket
import struct
import sys
import threading

from .server import _BUSY_WAIT_S, _READY, _SWITCH, _USER_ENVIRONMENT, socket_path

__all__ = ["forward"]


def forward(args, argv: list[str], flavour_of, served_commands, environ=None) -> int | None:
    """Run the command ``argv`` (parsed: ``args``, so usage errors and ``--help`` never
    get here) in a running server of its flavour and return its exit status, relaying its
    output; None when it is not to be served or no server answers (the caller runs it
    itself). ``flavour_of(command)`` names a command's flavour; ``served_commands`` are
    the commands a server runs."""
    environ = _USER_ENVIRONMENT if environ is None else environ
    if environ.get(_SWITCH, "").lower() in ("off", "0", "no", "false"):
        return None
    if args.command not in served_commands or not hasattr(socket, "AF_UNIX"):
        return None
    from .. import distributed

    if distributed.requested(getattr(args, "coordinator", None), getattr(args, "processes", None),
                             getattr(args, "process_id", None)):
        return None
    path = socket_path(flavour_of(args.command), environ)
    if path is None or not path.exists():
        return None
    conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        conn.settimeout(2.0)
        conn.connect(str(path))
    except OSError:  # a server that has gone (killed) leaves its socket behind
        conn.close()
        return None
    except KeyboardInterrupt:  # before anything ran
        conn.close()
        return 130
    with conn:
        # A server greets each connection it takes; one that is running another shell's
        # command takes none until that has ended, so the command runs here instead.
        try:
            conn.settimeout(_BUSY_WAIT_S)
            greeted = conn.recv(5) == _READY
        except socket.timeout:
            greeted = False
        except OSError:
            return None
        except KeyboardInterrupt:
            return 130
        if not greeted:
            print(f"edla-jax: the server at {path} is running another command; running this one here",
                  file=sys.stderr)
            return None
        conn.settimeout(None)
        request = {"argv": list(argv), "cwd": os.getcwd(), "tty": bool(sys.stderr.isatty())}
        with _InterruptsPassedOn(conn) as interrupts:
            try:
                conn.sendall(json.dumps(request).encode() + b"\n")
            except OSError:
                return None
            interrupts.request_sent()
            return _relay_answer(conn, interrupts)


class _InterruptsPassedOn:
    """While a request is served, Ctrl-C does not raise in the client: each one is sent to
    the server as ``i`` (the command there cleans up and answers 130), and the client reads
    on. A raised ``KeyboardInterrupt`` could land anywhere in the relay loop (between two
    frames, inside a write), where catching it would be a matter of luck; a handler that
    only sends a byte cannot."""

    def __init__(self, conn: socket.socket):
        self._conn = conn
        self._sent = False
        self._pending = 0
        self.interrupted = False
        self._previous = None

    def __enter__(self) -> "_InterruptsPassedOn":
        import signal

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._on_interrupt)
        return self

    def __exit__(self, *exc) -> None:
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)

    def _on_interrupt(self, signum, frame) -> None:
        self.interrupted = True
        if self._sent:
            self._pass_on()
        else:  # sent with the request, so it never splits the request's line
            self._pending += 1

    def request_sent(self) -> None:
        self._sent = True
        while self._pending:
            self._pending -= 1
            self._pass_on()

    def _pass_on(self) -> None:
        try:
            self._conn.sendall(b"i")
        except OSError:  # the server has gone: the relay sees the closed socket
            pass


def _relay_answer(conn: socket.socket, interrupts: _InterruptsPassedOn) -> int | None:
    """Write the server's frames to this process's streams until its exit status (or its
    "stale")."""
    streams = {b"o": sys.stdout, b"e": sys.stderr}
    buffer = bytearray()
    while True:
        while len(buffer) >= 5 and len(buffer) >= 5 + (size := struct.unpack("<I", buffer[1:5])[0]):
            tag, payload = bytes(buffer[:1]), bytes(buffer[5:5 + size])
            del buffer[:5 + size]
            if tag == b"x":
                return int(payload.decode())
            if tag == b"s":  # stale: nothing was run
                return None
            stream = streams.get(tag)
            if stream is not None:
                stream.write(payload.decode("utf-8", "replace"))
                stream.flush()
        try:
            chunk = conn.recv(1 << 16)
        except OSError:
            chunk = b""
        if not chunk:
            print("edla-jax: error: the server ended without an answer (its log says why); run with "
                  "EDLA_JAX_SERVER=off to run the command here", file=sys.stderr)
            return 130 if interrupts.interrupted else 1
        buffer += chunk
