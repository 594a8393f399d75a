"""The lock of an output folder (one running process per --out) and the durability of
the result files (fsync before the final rename)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from edla_jax.io import OutputFolderError, OutputLockedError, ResultWriter, lock_path, output_lock
from edla_jax.io import writer as writer_module


def _dead_pid() -> int:
    """The pid of a process that has just ended (not reused within a test's time)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _write_lock(out, **record):
    lock = lock_path(out)
    lock.parent.mkdir(parents=True, exist_ok=True)
    lock.write_text(json.dumps({"host": socket.gethostname(), "start": None, "token": "other", **record}))
    return lock


def test_the_lock_holds_the_owner_and_goes_with_the_folders_it_made(tmp_path):
    out = tmp_path / "a" / "b" / "out"
    with output_lock(out) as lock:
        assert lock == tmp_path / "a" / "b" / ".out.lock"
        owner = json.loads(lock.read_text())
        assert owner["pid"] == os.getpid() and owner["host"] == socket.gethostname()
    assert os.listdir(tmp_path) == []  # the lock, and the folders made for it, removed


def test_a_second_lock_is_refused_in_one_line_and_touches_nothing(tmp_path):
    out = tmp_path / "out"
    with output_lock(out) as lock:
        before = lock.read_bytes()
        with pytest.raises(OutputLockedError) as err:
            with output_lock(out):
                pytest.fail("a second holder of the lock")
        assert "\n" not in str(err.value) and f"process {os.getpid()}" in str(err.value)
        assert isinstance(err.value, OutputFolderError)  # the CLI's exit 2
        assert lock.read_bytes() == before and sorted(os.listdir(tmp_path)) == [".out.lock"]
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_the_lock_is_removed_when_the_run_fails(tmp_path, error):
    with pytest.raises(error):
        with output_lock(tmp_path / "out"):
            raise error()
    assert os.listdir(tmp_path) == []


def test_sigterm_while_the_lock_is_held_ends_the_run_through_its_clean_up(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as stop:
        with output_lock(out), ResultWriter(out) as w:
            w.write_text("a.txt", "a")
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):  # the handler runs at the next bytecode boundaries
                pass
            pytest.fail("SIGTERM did not stop the run")
    assert stop.value.code == 128 + signal.SIGTERM
    assert os.listdir(tmp_path) == []  # no lock, no temporary folder, no results
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_a_stale_lock_is_taken_over_with_a_notice(tmp_path):
    out = tmp_path / "out"
    pid = _dead_pid()
    _write_lock(out, pid=pid)
    notices = []
    with output_lock(out, notice=notices.append) as lock:
        assert json.loads(lock.read_text())["pid"] == os.getpid()
    assert len(notices) == 1 and f"process {pid}" in notices[0] and "no longer running" in notices[0]
    assert os.listdir(tmp_path) == []


def test_a_reused_pid_does_not_keep_a_lock_alive(tmp_path):
    """The pid is running (this process) but started at another time: another process."""
    if not os.path.exists(f"/proc/{os.getpid()}/stat"):
        pytest.skip("no /proc: process start times unknown")
    _write_lock(tmp_path / "out", pid=os.getpid(), start=1)
    notices = []
    with output_lock(tmp_path / "out", notice=notices.append):
        pass
    assert len(notices) == 1


def test_a_lock_of_another_host_is_respected(tmp_path):
    lock = _write_lock(tmp_path / "out", pid=_dead_pid(), host="elsewhere.invalid")
    with pytest.raises(OutputLockedError, match="on elsewhere.invalid"):
        with output_lock(tmp_path / "out"):
            pass
    assert lock.exists()


def test_an_empty_lock_is_one_being_written_until_it_is_old(tmp_path):
    lock = lock_path(tmp_path / "out")
    lock.write_text("")
    with pytest.raises(OutputLockedError, match="being written"):
        with output_lock(tmp_path / "out"):
            pass
    os.utime(lock, (0, 0))  # long ago: the writer died between creating and writing it
    notices = []
    with output_lock(tmp_path / "out", notice=notices.append):
        pass
    assert notices and "damaged" in notices[0] and not lock.exists()


def test_a_lock_taken_over_by_a_later_run_is_not_removed_by_the_first(tmp_path):
    out = tmp_path / "out"
    with output_lock(out) as lock:
        lock.write_text(json.dumps({"pid": 1, "host": "x", "token": "later"}))
    assert json.loads(lock.read_text())["token"] == "later"


def test_every_file_is_on_disk_before_it_is_renamed_into_place(tmp_path, monkeypatch):
    synced, order = set(), []
    real_fsync, real_replace = writer_module._fsync, os.replace

    def fsync(path):
        synced.add(os.path.realpath(path))
        real_fsync(path)

    def replace(src, dst):
        if ".partial-" in str(src):  # the results' moves (the manifest beside is fsynced as it is written)
            order.append((os.path.realpath(src), os.path.realpath(src) in synced))
        real_replace(src, dst)

    monkeypatch.setattr(writer_module, "_fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    out = tmp_path / "out"
    out.mkdir()  # an existing folder: the files move one by one
    with ResultWriter(out) as w:
        w.write_text("a.txt", "a")
        w.write_json("sub/b.json", {"b": 1})
        (w.path("c.bin")).write_bytes(b"c")  # a file written by another library
    assert len(order) == 3 and all(was_synced for _, was_synced in order)
    assert os.path.realpath(out) in synced and os.path.realpath(out / "sub") in synced
    # A new folder: published by one rename, after its files and itself are synced.
    synced.clear(), order.clear()
    with ResultWriter(tmp_path / "new") as w:
        w.write_text("a.txt", "a")
    assert len(order) == 1 and order[0][1] and os.path.realpath(tmp_path) in synced


def test_sigterm_during_the_final_move_is_held_until_all_files_are_in_place(tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    real_replace, calls = os.replace, []

    def replace_and_terminate(src, dst):
        if not calls:
            os.kill(os.getpid(), signal.SIGTERM)
        if Path(dst).parent == out:  # the results (then the manifest beside the folder)
            calls.append(dst)
        real_replace(src, dst)

    def stop(signum, frame):
        raise SystemExit(143)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        monkeypatch.setattr(os, "replace", replace_and_terminate)
        with pytest.raises(SystemExit):
            with ResultWriter(out) as w:
                for name in ("a.txt", "b.txt", "c.txt"):
                    w.write_text(name, name)
            for _ in range(1000):  # the re-sent signal's handler runs at a bytecode boundary
                pass
        assert signal.getsignal(signal.SIGTERM) is stop  # restored
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert len(calls) == 3 and sorted(os.listdir(out)) == ["a.txt", "b.txt", "c.txt"]


def test_a_sigterm_during_jax_s_import_is_taken_after_it(monkeypatch):
    """An exception raised by the SIGTERM handler inside JAX's import unwinds through its
    C++ extension and aborts the process (seen: exit -6, lock left behind). While JAX is
    being imported the handler sends the signal again shortly instead; otherwise it ends
    the run with 128 + the signal."""
    import importlib.machinery
    import types

    from edla_jax.io import lock as lock_module

    sent = []

    class Timer:
        def __init__(self, delay, function, args):
            self.delay, self.function, self.args = delay, function, args
            self.daemon = False

        def start(self):
            sent.append((self.delay, self.function, self.args))

    monkeypatch.setattr(lock_module.threading, "Timer", Timer)
    importing = types.ModuleType("jax")
    importing.__spec__ = importlib.machinery.ModuleSpec("jax", None)
    importing.__spec__._initializing = True
    monkeypatch.setitem(sys.modules, "jax", importing)
    assert lock_module._terminate(signal.SIGTERM, None) is None
    ((delay, function, args),) = sent
    assert 0 < delay < 1 and function is os.kill and args == (os.getpid(), signal.SIGTERM)

    importing.__spec__._initializing = False  # the import has finished
    with pytest.raises(SystemExit) as ended:
        lock_module._terminate(signal.SIGTERM, None)
    assert ended.value.code == 128 + signal.SIGTERM and len(sent) == 1
