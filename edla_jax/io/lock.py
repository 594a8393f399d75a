"""One running process per output folder: a lock file beside the folder.

:func:`output_lock` holds ``.<name>.lock`` next to the output folder ``<name>`` for the
length of a run. The file is created atomically (``O_CREAT | O_EXCL``: of two processes
only one can create it) and holds its owner's pid, host and process start time as one
line of JSON; it is removed when the run ends, also by an exception, Ctrl-C (SIGINT) or
SIGTERM (turned into :class:`SystemExit` while the lock is held, so that the clean-up
code runs). It lies beside the folder, not in it, because a run publishes a new folder
with a single rename of its temporary folder (:class:`~edla_jax.io.ResultWriter`).

A lock whose owner is no longer running (killed with SIGKILL, or a crashed machine) is
stale: the next run takes it over with a notice. A lock of a live process refuses the
run with :class:`OutputLockedError`, a one-line message naming the owner.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from ..lazy_imports import being_imported
from .writer import OutputFolderError

__all__ = ["OutputLockedError", "lock_path", "output_lock"]

# A lock file is written right after it is created; an empty or unreadable one younger
# than this is taken to be one being written (its owner alive), an older one as damaged.
_FRESH_S = 10.0


class OutputLockedError(OutputFolderError):
    """An output folder that another running process writes to; ``str(err)`` is one line."""


def lock_path(out_dir: str | os.PathLike[str]) -> Path:
    """The lock file of the output folder ``out_dir`` (resolved): ``.<name>.lock`` beside it."""
    out = Path(out_dir).resolve()
    return out.parent / f".{out.name}.lock"


def _start_time(pid: int) -> int | None:
    """The start time of process ``pid`` in clock ticks since boot (Linux ``/proc``), or
    None where it cannot be read: with the pid it names one process even after the pid
    has been reused."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # The command name (field 2) is in parentheses and may hold spaces: split after it.
    fields = text[text.rfind(")") + 2 :].split()
    try:
        return int(fields[19])  # field 22 of the whole line
    except (IndexError, ValueError):
        return None


def _pid_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # PermissionError: it exists, owned by another user
        return True
    return True


def _owner_alive(owner: dict) -> bool:
    """Whether the process that wrote ``owner`` may still run: a lock of another host is
    taken to be live (its processes cannot be seen from here)."""
    if owner.get("host") != socket.gethostname():
        return True
    pid = owner.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    if not _pid_running(pid):
        return False
    started = owner.get("start")
    now = _start_time(pid)
    return started is None or now is None or started == now


def _read_owner(lock: Path) -> dict | None:
    """The record in ``lock``; ``{}`` for an empty or unreadable one; None if it is gone."""
    try:
        text = lock.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError):
        return {}
    try:
        owner = json.loads(text)
    except json.JSONDecodeError:
        return {}
    return owner if isinstance(owner, dict) else {}


def _describe(owner: dict) -> str:
    return f"process {owner.get('pid')} on {owner.get('host')}"


def _take_over(lock: Path, owner: dict) -> bool:
    """Remove the stale ``lock`` if it still holds ``owner``. Two processes that find the
    same stale lock serialise here on an advisory lock of its file, and each checks the
    path still names the file it opened, so only one removes it (the other then finds the
    winner's new lock)."""
    try:
        fd = os.open(lock, os.O_RDONLY)
    except FileNotFoundError:
        return True
    try:
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX)
        except (ImportError, OSError):  # no advisory locks here: the check below still holds
            pass
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            return True
        if not same or _read_owner(lock) != owner:
            return False
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)
        return True
    finally:
        os.close(fd)


def _acquire(lock: Path, record: dict, notice: Callable[[str], None]) -> None:
    data = (json.dumps(record, sort_keys=True) + "\n").encode()
    for _ in range(20):
        try:
            fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            owner = _read_owner(lock)
            if owner is None:  # removed meanwhile: try again
                continue
            if not owner:
                try:
                    age = time.time() - lock.stat().st_mtime
                except FileNotFoundError:
                    continue
                if age < _FRESH_S:
                    raise OutputLockedError(f"in use by another process (its lock file {lock} is being written)") from None
                if _take_over(lock, owner):
                    notice(f"{lock}: took over a damaged lock file")
                continue
            if _owner_alive(owner):
                raise OutputLockedError(f"in use by {_describe(owner)} (lock file {lock}; remove it if that "
                                        "process is gone)") from None
            if _take_over(lock, owner):
                notice(f"{lock}: took over the lock of {_describe(owner)}, which is no longer running")
            continue
        except OSError as err:
            if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
                raise OutputFolderError(f"cannot create the lock file {lock} ({err.strerror})") from None
            raise
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        except BaseException:  # interrupted while writing: leave no half-written lock
            with contextlib.suppress(OSError):
                os.unlink(lock)
            raise
        return
    raise OutputLockedError(f"could not take the lock file {lock}: other processes keep replacing it")


def _release(lock: Path, token: str) -> None:
    """Remove ``lock`` if it is still this run's (a later owner's lock is left alone)."""
    owner = _read_owner(lock)
    if owner and owner.get("token") == token:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)


def _terminate(signum, frame):
    if being_imported("jax", "jaxlib"):
        # An exception raised inside JAX's import unwinds through its C++ extension, which
        # aborts the process (no clean-up: the lock and the temporary folder left behind).
        # The signal is sent again shortly, to be taken once the import has finished.
        again = threading.Timer(0.05, os.kill, args=(os.getpid(), signum))
        again.daemon = True
        again.start()
        return
    raise SystemExit(128 + signum)


def _stderr_notice(text: str) -> None:
    print(f"edla-jax: note: {text}", file=sys.stderr)


@contextlib.contextmanager
def output_lock(out_dir: str | os.PathLike[str] | None,
                notice: Callable[[str], None] = _stderr_notice) -> Iterator[Path | None]:
    """Hold the lock of the output folder ``out_dir`` for the ``with`` block (nothing for
    ``None``): the lock file's path.

    The folders on the way to ``out_dir`` are made for the lock file, and those of them
    still empty at the end are removed again. While the lock is held (in the main thread,
    where SIGTERM has its default action) SIGTERM raises ``SystemExit(143)``, so that the
    lock and the run's temporary files are removed as for Ctrl-C.

    Args:
        notice: called with a one-line notice when a stale lock is taken over.

    Raises:
        OutputLockedError: another running process holds the lock (nothing is created).
        OutputFolderError: the lock file cannot be created (permission).
    """
    if out_dir is None:
        yield None
        return
    lock = lock_path(out_dir)
    made = [p for p in (lock.parent, *lock.parent.parents) if not p.exists()]
    lock.parent.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(8)
    record = {"pid": os.getpid(), "host": socket.gethostname(), "start": _start_time(os.getpid()), "token": token}
    # The handler goes in before the lock file exists: a SIGTERM that arrives as soon as
    # the file can be seen must still end the run through the clean-up below.
    handle_term = (threading.current_thread() is threading.main_thread()
                   and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL)
    if handle_term:
        signal.signal(signal.SIGTERM, _terminate)
    try:
        _acquire(lock, record, notice)
    except BaseException:
        if handle_term:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
        _remove_empty(made)
        raise
    try:
        yield lock
    finally:
        if handle_term:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
        _release(lock, token)
        _remove_empty(made)


def _remove_empty(folders: list[Path]) -> None:
    for folder in folders:  # innermost first; only while empty
        try:
            folder.rmdir()
        except OSError:
            break
