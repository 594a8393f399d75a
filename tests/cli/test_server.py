"""``edla-jax serve``: a command answered by a resident server writes what the command
writes run on its own, says the same on its streams and exits the same; a config error
is answered in one line; a shell of another environment is not served, nor one whose
server is busy; an interrupted client interrupts the command there (exit 130, no results) and the server goes on; a
server stopped (idle, or by SIGTERM) removes its socket. The suite's other tests run with
``EDLA_JAX_SERVER=off`` (tests/conftest.py); these start a server of their own on a
cache folder of their own."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers import LosesAnInterrupt, without_wall_times

from edla_jax.cli.main import flavour_of
from edla_jax.cli.server import socket_path

ROOT = Path(__file__).resolve().parents[2]
STAGING = str(ROOT / "configs" / "staging_saturn_v.toml")
STAGING_FLAVOUR = flavour_of("staging")  # optimise's too


def _environment(tmp: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("EDLA_JAX_SERVER", "EDLA_JAX_KEEP_EXECUTABLES")}
    env.update(EDLA_JAX_CACHE_DIR=str(tmp / "cache"), PYTHONPATH=str(ROOT))
    return env


def _with_sigint(disposition: str) -> str:
    """A ``python -c`` program that runs ``edla-jax ARGV`` with SIGINT's disposition set
    first (the process keeps its id): ``SIG_IGN`` as a shell starts a command in the
    background (``edla-jax serve &`` in a script), ``SIG_DFL`` as in a terminal's
    foreground, whatever this test run's own is."""
    return (f"import os, signal, sys; signal.signal(signal.SIGINT, signal.{disposition}); "
            "os.execv(sys.executable, [sys.executable, '-m', 'edla_jax', *sys.argv[1:]])")


_IGNORING_SIGINT = _with_sigint("SIG_IGN")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """A server of the flavour of staging and optimise, started as in the background
    (SIGINT ignored), its environment and its log."""
    tmp = tmp_path_factory.mktemp("served")
    env = _environment(tmp)
    log = tmp / "server.log"
    with open(log, "w") as f:
        proc = subprocess.Popen([sys.executable, "-c", _IGNORING_SIGINT, "serve", "--commands", "staging,optimise",
                                 "--idle-timeout", "300"], env=env, stdout=f, stderr=subprocess.STDOUT, cwd=tmp)
    path = socket_path(STAGING_FLAVOUR, env)
    deadline = time.monotonic() + 120
    while not path.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert path.exists(), log.read_text()[-2000:]
    yield {"proc": proc, "env": env, "log": log, "tmp": tmp, "socket": path}
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 143  # as a console run ends on SIGTERM
        assert not path.exists()


def _run(argv, env, cwd, timeout=600):
    return subprocess.run([sys.executable, "-m", "edla_jax", *argv], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=timeout)


def _requests(log: Path) -> list[str]:
    return [ln for ln in log.read_text().splitlines() if " -> exit " in ln]


def _state(server) -> str:
    """What a failed assertion shows: whether the server runs, and its log's end."""
    return f"server exit status {server['proc'].poll()}; its log:\n{server['log'].read_text()[-3000:]}"


def _wait_until_free(server, timeout_s: float = 120.0) -> None:
    """Until the server greets a connection: it has ended its last command, and the
    threads that command started."""
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    with probe:
        probe.settimeout(timeout_s)
        probe.connect(str(server["socket"]))
        assert probe.recv(5) == b"r" + bytes(4), _state(server)


def test_a_served_command_writes_and_says_what_it_does_on_its_own(server):
    tmp, env = server["tmp"], server["env"]
    before = len(_requests(server["log"]))
    served = _run(["staging", STAGING, "--no-plots", "--out", "served"], env, tmp)
    assert served.returncode == 0, served.stderr[-2000:]
    assert len(_requests(server["log"])) == before + 1, served.stderr[-3000:]  # it went to the server
    alone = _run(["staging", STAGING, "--no-plots", "--out", "alone"], dict(env, EDLA_JAX_SERVER="off"), tmp)
    assert alone.returncode == 0, alone.stderr[-2000:]
    assert len(_requests(server["log"])) == before + 1  # this one did not
    read = [json.loads((tmp / out / "summary.json").read_text()) for out in ("served", "alone")]
    assert without_wall_times(read[0]) == without_wall_times(read[1])
    # Relative paths are the client's: the report names the same folder.
    folder = {out: str((tmp / out).resolve()) for out in ("served", "alone")}
    assert served.stdout.replace(folder["served"], "X") == alone.stdout.replace(folder["alone"], "X")


def test_a_config_error_is_answered_in_one_line_with_exit_2(server):
    tmp, env = server["tmp"], server["env"]
    before = len(_requests(server["log"]))
    served = _run(["staging", "missing.toml", "--out", "bad"], env, tmp)
    alone = _run(["staging", "missing.toml", "--out", "bad"], dict(env, EDLA_JAX_SERVER="off"), tmp)
    assert len(_requests(server["log"])) == before + 1
    assert served.returncode == alone.returncode == 2
    assert served.stderr == alone.stderr and len(served.stderr.strip().splitlines()) == 1, served.stderr
    assert not (tmp / "bad").exists()


def test_a_shell_of_another_environment_runs_its_command_itself(server):
    # Another setting (here EQX_ON_ERROR) names another server, which is not running:
    # the client answers None and runs the command itself, the server sees nothing.
    from edla_jax.cli.main import SERVED_COMMANDS, build_parser, flavour_of
    from edla_jax.cli.server_client import forward

    before = len(_requests(server["log"]))
    other = dict(server["env"], EQX_ON_ERROR="raise")
    assert socket_path(STAGING_FLAVOUR, other) != server["socket"]
    argv = ["staging", STAGING, "--no-plots", "--out", str(server["tmp"] / "other")]
    args = build_parser().parse_args(argv)
    assert forward(args, argv, flavour_of, SERVED_COMMANDS, environ=other) is None
    off = dict(server["env"], EDLA_JAX_SERVER="off")
    assert forward(args, argv, flavour_of, SERVED_COMMANDS, environ=off) is None
    assert len(_requests(server["log"])) == before and not (server["tmp"] / "other").exists()


def test_another_checkout_or_environment_names_another_server(monkeypatch):
    # A client importing another copy of the package, or running in another virtual
    # environment (other packages, another JAX), must not be served by this one.
    from edla_jax.cli import server as srv

    env = {"EDLA_JAX_CACHE_DIR": "/tmp/x"}
    here = srv.socket_path("default", env)
    monkeypatch.setattr(srv, "_INSTALLATION", (srv._INSTALLATION[0], "/elsewhere/edla_jax"))
    assert srv.socket_path("default", env) != here
    monkeypatch.setattr(srv, "_INSTALLATION", ("/other/venv", srv._INSTALLATION[1]))
    assert srv.socket_path("default", env) != here
    monkeypatch.undo()
    assert srv.socket_path("default", env) == here
    assert srv.socket_path("default", dict(env, CUDA_VISIBLE_DEVICES="1")) != here
    assert srv.socket_path("elemental", env) != here
    assert srv.socket_path("default", {**env, "EDLA_JAX_CACHE_DIR": "off"}) is None  # no cache, no server


def test_an_upgraded_dependency_makes_a_server_stale(monkeypatch):
    # The digest a server compares before each command reads the installed versions.
    import importlib.metadata

    from edla_jax.cli import server as srv

    before = srv._source_digest()
    assert srv._source_digest() == before
    real = importlib.metadata.version
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "99.0" if name == "jax" else real(name))
    assert srv._source_digest() != before


def test_a_shell_whose_server_is_busy_runs_its_command_itself(server):
    tmp, env = server["tmp"], server["env"]
    # A connection that was greeted and sends no request keeps the server busy (it waits
    # for the request line): another shell's command must not wait behind it.
    holder = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        holder.settimeout(30.0)
        holder.connect(str(server["socket"]))
        assert holder.recv(5) == b"r" + bytes(4)  # the greeting
        before = len(_requests(server["log"]))
        meanwhile = _run(["staging", STAGING, "--no-plots", "--out", "meanwhile"], env, tmp)
    finally:
        holder.close()
    assert meanwhile.returncode == 0 and (tmp / "meanwhile" / "summary.json").exists(), meanwhile.stderr[-2000:]
    assert "running another command; running this one here" in meanwhile.stderr
    assert len(_requests(server["log"])) == before  # not served


def test_an_interrupted_client_interrupts_the_command_and_the_server_goes_on(server):
    tmp, env = server["tmp"], server["env"]
    # The Shuttle optimisation compiles for several seconds on the server's fresh cache
    # (no test here runs it to its end): the interrupt arrives while it runs.
    client = subprocess.Popen([sys.executable, "-m", "edla_jax", "optimise", str(ROOT / "configs" /
                               "shuttle_crossrange.toml"), "--no-plots", "--out", "cut"], env=env, cwd=tmp,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    before = len(_requests(server["log"]))
    time.sleep(2.0)
    assert client.poll() is None, "the optimisation ended before it could be interrupted"
    client.send_signal(signal.SIGINT)
    out, err = client.communicate(timeout=300)
    assert client.returncode == 130, err[-2000:]
    assert "interrupted" in err.strip().splitlines()[-1]
    assert not (tmp / "cut" / "summary.json").exists()
    assert " -> exit 130 in " in _requests(server["log"])[-1], _state(server)
    assert len(_requests(server["log"])) == before + 1, _state(server)  # the optimisation's only
    # The server goes on, and serves the next command once the interrupted one's threads
    # (its programs compiled ahead) have ended.
    _wait_until_free(server)
    assert server["proc"].poll() is None, _state(server)
    again = _run(["staging", STAGING, "--no-plots", "--out", "after"], env, tmp)
    assert again.returncode == 0 and (tmp / "after" / "summary.json").exists(), again.stderr[-2000:]
    assert "running this one here" not in again.stderr
    assert len(_requests(server["log"])) == before + 2, _state(server)
    # Nothing of the interrupted command's reached the next one's streams.
    assert "dense_check" not in again.stderr, again.stderr[-2000:]


def test_a_server_started_in_the_background_ignores_a_ctrl_c_of_its_own(server):
    # Started with SIGINT ignored (as `edla-jax serve &`), a SIGINT sent to the server
    # itself is ignored, as its shell asked; the interrupts of its clients still work
    # (the test above).
    tmp, env = server["tmp"], server["env"]
    server["proc"].send_signal(signal.SIGINT)
    time.sleep(0.5)
    assert server["proc"].poll() is None, _state(server)
    before = len(_requests(server["log"]))
    served = _run(["staging", STAGING, "--no-plots", "--out", "ignored"], env, tmp)
    assert served.returncode == 0, served.stderr[-2000:]
    assert len(_requests(server["log"])) == before + 1, _state(server)


_INTERRUPTED_RELAY = r"""
import os, signal, socket, struct, sys, threading, time
from edla_jax.cli import server_client as server

client, fake = socket.socketpair()
sys.stderr = open(os.devnull, "w")  # the relay writes the flood here
received = []
deadline = time.monotonic() + 60.0

def fake_server():
    frame = b"e" + struct.pack("<I", 64) + b"x" * 64
    fake.setblocking(False)
    while len(received) < COUNT and time.monotonic() < deadline:
        try:
            received.extend(fake.recv(16))
        except BlockingIOError:
            pass
        try:
            fake.send(frame * 16)
        except BlockingIOError:
            time.sleep(0.0005)
    fake.setblocking(True)
    code = b"130" if len(received) >= COUNT else b"1"
    fake.sendall(b"x" + struct.pack("<I", len(code)) + code)

def interrupter():
    # One signal at a time: two sent before the handler runs would be one (signals are
    # not queued), so each waits until the last one's "i" has arrived.
    for k in range(COUNT):
        os.kill(os.getpid(), signal.SIGINT)
        while len(received) <= k and time.monotonic() < deadline:
            time.sleep(0.001)
        time.sleep(0.002)

threading.Thread(target=fake_server, daemon=True).start()
with server._InterruptsPassedOn(client) as interrupts:
    interrupts.request_sent()
    threading.Thread(target=interrupter, daemon=True).start()
    code = server._relay_answer(client, interrupts)
print(code, bytes(received).count(b"i"))
"""


def test_every_interrupt_of_a_relaying_client_is_passed_on_wherever_it_lands():
    # Ctrl-C pressed while the client is busy writing a flood of frames (not waiting in
    # recv) lands between frames or inside a write: each one must still reach the server
    # as "i", and the client must go on to the server's exit status.
    count = 40
    proc = subprocess.run([sys.executable, "-c", _INTERRUPTED_RELAY.replace("COUNT", str(count))],
                          capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["130", str(count)]


def _staging_server(env: dict, cwd: Path) -> subprocess.Popen:
    """A server of staging's flavour for ``env``, once it listens (its output piped)."""
    path = socket_path(STAGING_FLAVOUR, env)
    proc = subprocess.Popen([sys.executable, "-c", _with_sigint("SIG_DFL"), "serve", "--commands", "staging",
                             "--idle-timeout", "300"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, cwd=cwd)
    deadline = time.monotonic() + 120
    while not path.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert path.exists(), proc.communicate(timeout=60)[0][-2000:]
    return proc


def test_a_ctrl_c_where_the_server_runs_stops_it(tmp_path):
    env = _environment(tmp_path)
    path = socket_path(STAGING_FLAVOUR, env)
    proc = _staging_server(env, tmp_path)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0 and f"{STAGING_FLAVOUR}: stopped" in out, out[-2000:]
    assert not path.exists()


def test_a_client_interrupt_that_python_takes_after_its_command_ended_is_dropped():
    # Python takes an interrupt sent by interrupt_main when the main thread next runs
    # Python code, which can be after the command ended: the server must not take it for
    # a Ctrl-C of its own (which stops it), nor for one of the next command's client.
    import _thread
    from io import StringIO

    from edla_jax.cli import server as srv

    client, there = socket.socketpair()
    previous = signal.signal(signal.SIGINT, srv._sigint_handler(ctrl_c_stops=True))
    saved = srv._watch
    try:
        taken = []

        def command(argv):  # interrupted by its client while it runs
            try:
                client.sendall(b"i")
                time.sleep(30.0)
            except KeyboardInterrupt:
                taken.append("command")
                raise
            return 0

        log = StringIO()
        assert srv._answer(there, {"argv": ["staging", "x.toml"], "cwd": os.getcwd()}, command, log) == 130
        assert taken == ["command"] and "-> exit 130" in log.getvalue()
        watch = srv._watch
        assert watch.ended
        watch.owed = True  # fired as the command ended; taken only now
        _thread.interrupt_main()
        time.sleep(0.2)  # the handler runs here, and drops it
        assert not watch.owed
        with pytest.raises(KeyboardInterrupt):  # a Ctrl-C of the server's (none owed) still stops it
            signal.raise_signal(signal.SIGINT)
            time.sleep(5.0)
        quiet = srv._sigint_handler(ctrl_c_stops=False)  # a server started in the background
        quiet(signal.SIGINT, None)
    finally:
        signal.signal(signal.SIGINT, previous)
        srv._watch = saved
        client.close()
        there.close()


def test_a_client_interrupt_python_had_to_ignore_is_delivered_again(monkeypatch):
    # Landed in a garbage-collector callback, a client's interrupt is reported to
    # sys.unraisablehook and lost; the server delivers it again (a server started in the
    # background, which ignores a SIGINT of its own, too).
    from io import StringIO

    from edla_jax.cli import interrupts
    from edla_jax.cli import server as srv

    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)  # restored after
    monkeypatch.setattr(srv, "_watch", None)
    interrupts.on_lost(lambda: srv._watch is not None and srv._watch.redeliver())
    client, there = socket.socketpair()
    previous = signal.signal(signal.SIGINT, srv._sigint_handler(ctrl_c_stops=False))
    try:
        def command(argv):
            with srv._watch.lock:  # the client's interrupt, fired: taken in the finaliser, and lost
                srv._watch.fired = srv._watch.owed = True
            LosesAnInterrupt()
            time.sleep(30.0)
            return 0

        log = StringIO()
        t0 = time.monotonic()
        assert srv._answer(there, {"argv": ["staging", "x.toml"], "cwd": os.getcwd()}, command, log) == 130
        assert time.monotonic() - t0 < 10.0 and "-> exit 130" in log.getvalue()
    finally:
        signal.signal(signal.SIGINT, previous)
        interrupts.on_lost(interrupts.redeliver_console)
        client.close()
        there.close()


def test_a_served_command_is_answered_before_the_server_waits_for_the_threads_it_started():
    from io import StringIO

    from edla_jax.cli import server as srv

    client, there = socket.socketpair()
    release = threading.Event()
    started = []

    def command(argv):  # leaves a thread of the package's behind (a compilation ahead, say)
        thread = threading.Thread(target=release.wait, args=(60.0,), name="edla-ahead", daemon=True)
        thread.start()
        started.append(thread)
        return 0

    with client, there:
        answering = threading.Thread(target=srv._answer, args=(there, {"argv": ["staging", "x.toml"],
                                                                       "cwd": os.getcwd()}, command, StringIO()))
        answering.start()
        client.settimeout(30.0)
        frames = b""
        while not frames.endswith(b"x" + (1).to_bytes(4, "little") + b"0"):
            frames += client.recv(1 << 16)
        time.sleep(0.2)
        assert answering.is_alive() and started[0].is_alive()  # answered, and waiting for it
        release.set()
        answering.join(30.0)
        assert not answering.is_alive() and not started[0].is_alive()


def test_a_socket_appears_once_it_listens(tmp_path, monkeypatch):
    # A client that finds a server's socket connects at once: between bind and listen a
    # connection is refused, and the client would run its command itself.
    from edla_jax.cli import server as srv

    path = tmp_path / "s.sock"
    seen = []
    listen = socket.socket.listen

    def listening(self, backlog):
        seen.append(path.exists())
        return listen(self, backlog)

    monkeypatch.setattr(socket.socket, "listen", listening)
    with srv._listener(path):
        assert seen == [False] and [p.name for p in tmp_path.iterdir()] == ["s.sock"]
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
            probe.connect(str(path))


def test_a_stopped_server_removes_its_socket(tmp_path):
    env = _environment(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "edla_jax", "serve", "--commands", "staging", "--idle-timeout",
                             "2"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    out, _ = proc.communicate(timeout=180)
    assert proc.returncode == 0, out[-2000:]
    assert "idle for 2 s, exiting" in out
    assert not socket_path(STAGING_FLAVOUR, env).exists()


def test_serve_status_names_the_running_server_and_stop_ends_it(tmp_path):
    env = _environment(tmp_path)
    path = socket_path(STAGING_FLAVOUR, env)
    status = _run(["serve", "--status"], env, tmp_path, timeout=60)
    assert status.returncode == 0 and "no server runs for this environment" in status.stdout
    proc = _staging_server(env, tmp_path)
    status = _run(["serve", "--status"], env, tmp_path, timeout=60)
    assert status.returncode == 0
    assert f"{STAGING_FLAVOUR} server running at {path} (pid {proc.pid})" in status.stdout
    stop = _run(["serve", "--stop"], env, tmp_path, timeout=120)
    assert stop.returncode == 0, stop.stderr
    assert f"stopped the {STAGING_FLAVOUR} server (pid {proc.pid})" in stop.stdout
    assert proc.wait(timeout=60) == 143
    assert not path.exists() and not path.with_suffix(".pid").exists()


def test_serve_stop_leaves_a_killed_servers_process_id_alone(tmp_path):
    # A killed server leaves its socket and process id behind; the id may since name
    # another process. --stop must not signal it: nothing listens at the socket.
    env = _environment(tmp_path)
    path = socket_path(STAGING_FLAVOUR, env)
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    bystander = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        path.write_text("")  # a plain file where the socket was: no connection is taken
        path.with_suffix(".pid").write_text(f"{bystander.pid}\n")
        stop = _run(["serve", "--stop"], env, tmp_path, timeout=60)
        assert stop.returncode == 0 and "no server runs for this environment" in stop.stdout
        assert bystander.poll() is None
        assert not path.exists() and not path.with_suffix(".pid").exists()
    finally:
        bystander.kill()


def test_an_interrupt_read_with_the_request_line_stops_the_command_before_it_runs():
    # The client passes on a Ctrl-C that came before its request was sent right after the
    # request: a server slow to read gets both in one read, and must see the interrupt.
    from io import StringIO

    from edla_jax.cli import server as srv

    client, there = socket.socketpair()
    with client, there:
        client.sendall(json.dumps({"argv": ["staging", "x.toml"], "cwd": "/"}).encode() + b"\ni")
        time.sleep(0.05)
        request, early = srv._read_request(there)
        assert request == {"argv": ["staging", "x.toml"], "cwd": "/"} and early == b"i"
        ran = []
        log = StringIO()
        assert srv._answer(there, request, ran.append, log, interrupted=b"i" in early) == 130
        assert ran == []  # the command never ran
        frames = client.recv(1 << 16)
        assert frames.endswith(b"x" + (3).to_bytes(4, "little") + b"130")
        assert b"interrupted; no partial results were kept" in frames
        assert "-> exit 130" in log.getvalue()


def test_a_served_command_s_figures_are_drawn_by_the_server_s_workers_into_the_client_s_folder(server):
    # The client's folder is not the server's (nor its workers'): relative paths are the client's.
    tmp, env = server["tmp"], server["env"]
    elsewhere = tmp / "elsewhere"
    elsewhere.mkdir()
    before = len(_requests(server["log"]))
    served = _run(["staging", STAGING, "--out", "figures"], env, elsewhere)
    assert served.returncode == 0, served.stderr[-2000:]
    assert len(_requests(server["log"])) == before + 1, _state(server)
    from edla_jax.plots.ascent import plot_staging

    (tmp / "here").mkdir()
    plot_staging(json.loads((elsewhere / "figures" / "summary.json").read_text()), lambda n: tmp / "here" / n)
    pngs = {p.name: p.read_bytes() for p in (elsewhere / "figures").glob("*.png")}
    assert pngs and pngs == {p.name: p.read_bytes() for p in (tmp / "here").glob("*.png")}
    assert not list(tmp.glob("*.png")) and not (tmp / "figures").exists()
