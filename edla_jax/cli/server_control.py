"""``edla-jax serve --status`` and ``--stop``: the running servers of this environment.

A server of a flavour listens at :func:`~edla_jax.cli.server.socket_path` for this
shell's environment and keeps its process id beside the socket
(:func:`~edla_jax.cli.server.pid_file`). A socket counts as a running server only when a
connection to it is taken: a server that was killed leaves its socket behind, and its
process id may since name another process, which must not be signalled. Both answers run
without starting JAX.
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import time
from pathlib import Path

from .server import pid_file, socket_path

__all__ = ["report_servers", "stop_servers"]


def _listening(path: Path) -> bool:
    """A process listens at the socket ``path`` (a busy server's backlog takes the
    connection too; an idle one greets it and, given no request, waits for the next)."""
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.settimeout(2.0)
        probe.connect(str(path))
        return True
    except OSError:
        return False
    finally:
        probe.close()


def _server_pid(path: Path) -> int | None:
    try:
        return int(pid_file(path).read_text().strip())
    except (OSError, ValueError):
        return None


def _running(flavours) -> list[tuple[str, Path, int | None]]:
    """(flavour, socket, process id or None) of each flavour's running server; a socket
    left by a killed server is removed on the way (the next ``serve`` would remove it too)."""
    found = []
    for flavour in flavours:
        path = socket_path(flavour)
        if path is None or not path.exists():
            continue
        if _listening(path):
            found.append((flavour, path, _server_pid(path)))
        else:
            path.unlink(missing_ok=True)
            pid_file(path).unlink(missing_ok=True)
    return found


def report_servers(flavours, out=None) -> int:
    """Print one line per running server of this environment (or that none runs); 0."""
    out = sys.stdout if out is None else out
    found = _running(flavours)
    if not found:
        print("edla-jax serve: no server runs for this environment", file=out)
    for flavour, path, pid in found:
        print(f"edla-jax serve: {flavour} server running at {path} (pid {pid if pid is not None else 'unknown'})",
              file=out)
    return 0


def stop_servers(flavours, timeout_s: float = 30.0, out=None) -> int:
    """SIGTERM each running server of this environment (a command it is running is cut
    short, as a console run's is) and wait until each has removed its socket. Returns 0
    when every server stopped (or none ran), 1 otherwise, saying which."""
    out = sys.stdout if out is None else out
    found = _running(flavours)
    if not found:
        print("edla-jax serve: no server runs for this environment", file=out)
        return 0
    signalled = []
    failed = False
    for flavour, path, pid in found:
        if pid is None:
            print(f"edla-jax: error: serve --stop: the {flavour} server at {path} has no readable process id in "
                  f"{pid_file(path)}; its log names it", file=sys.stderr)
            failed = True
            continue
        try:
            os.kill(pid, signal.SIGTERM)
        except OSError as err:
            print(f"edla-jax: error: serve --stop: the {flavour} server (pid {pid}): {err.strerror}",
                  file=sys.stderr)
            failed = True
            continue
        signalled.append((flavour, path, pid))
    deadline = time.monotonic() + timeout_s
    for flavour, path, pid in signalled:
        while path.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        if path.exists():
            print(f"edla-jax: error: serve --stop: the {flavour} server (pid {pid}) still runs after "
                  f"{timeout_s:g} s", file=sys.stderr)
            failed = True
        else:
            print(f"edla-jax serve: stopped the {flavour} server (pid {pid})", file=out)
    return 1 if failed else 0
