"""Figures drawn on worker processes (:mod:`edla_jax.plots.workers`): the same PNGs, byte
for byte, as those drawn in process; a worker's error raised where the figures are
collected; a dead worker's figures drawn in process; an interrupted block writing
nothing after it ends; the setting's bad values refused in one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_plots import LIMITS, synthetic_arrays

from edla_jax.plots import workers
from edla_jax.plots.ascent import plot_staging
from edla_jax.plots.style import new_figure, save_figure
from edla_jax.plots.trajectory import plot_trajectory

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def pool():
    """Two workers for the module's tests (spawned once: each imports matplotlib)."""
    assert workers.start(2) == 2
    for future in workers._warming:  # until they are up, a figure is drawn in process
        future.result()
    yield
    workers.shutdown()


def _pngs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.png"))}


def test_figures_drawn_on_workers_are_the_figures_drawn_in_process(pool, tmp_path):
    arrays = synthetic_arrays()
    (tmp_path / "here").mkdir()
    (tmp_path / "workers").mkdir()
    plot_trajectory(arrays, lambda n: tmp_path / "here" / n, limits=LIMITS)  # no block: in process
    with workers.drawn_in_parallel():
        plot_trajectory(arrays, lambda n: tmp_path / "workers" / n, limits=LIMITS)
        drawn_later = set(_pngs(tmp_path / "workers"))
    assert len(drawn_later) < 4  # handed over, not drawn, while the block was open
    here, there = _pngs(tmp_path / "here"), _pngs(tmp_path / "workers")
    assert len(here) == 4 and here == there
    assert workers._pool.submit(workers._imports_jax).result() is False


def test_a_relative_path_is_the_command_s_folder_not_the_worker_s(pool, tmp_path, monkeypatch):
    # A server moves to each client's folder; its workers stay where they started.
    monkeypatch.chdir(tmp_path)
    fig = new_figure(4, 3)
    fig.add_subplot().plot([0, 1], [1, 0])
    with workers.drawn_in_parallel():
        save_figure(fig, "relative.png")
    assert (tmp_path / "relative.png").exists()


def test_a_worker_s_error_is_raised_where_the_figures_are_collected(pool, tmp_path):
    fig = new_figure(4, 3)
    fig.add_subplot().plot([0, 1], [1, 0])
    with pytest.raises(FileNotFoundError):
        with workers.drawn_in_parallel():
            save_figure(fig, tmp_path / "no such folder" / "figure.png")
            save_figure(fig, tmp_path / "figure.png")
    assert (tmp_path / "figure.png").exists()  # the other figure was waited for


def test_an_interrupted_block_writes_nothing_after_it_ends(pool, tmp_path):
    arrays = synthetic_arrays()
    with pytest.raises(KeyboardInterrupt):
        with workers.drawn_in_parallel():
            for k in range(3):
                plot_trajectory(arrays, lambda n, k=k: tmp_path / f"{k}-{n}", limits=LIMITS)
            raise KeyboardInterrupt
    written = _pngs(tmp_path)
    assert len(written) < 12  # the figures no worker had begun were dropped
    time.sleep(1.0)
    assert _pngs(tmp_path) == written


def test_a_dead_worker_s_figures_are_drawn_in_process_and_fresh_workers_started(tmp_path):
    workers.start(1)
    try:
        arrays = synthetic_arrays()
        (tmp_path / "here").mkdir()
        (tmp_path / "workers").mkdir()
        plot_trajectory(arrays, lambda n: tmp_path / "here" / n, limits=LIMITS)
        workers._pool.submit(workers._warm).result()  # the worker is up
        with workers.drawn_in_parallel():
            for process in list(workers._pool._processes.values()):
                os.kill(process.pid, 9)
            plot_trajectory(arrays, lambda n: tmp_path / "workers" / n, limits=LIMITS)
        assert _pngs(tmp_path / "workers") == _pngs(tmp_path / "here")
        assert workers._pool is None  # the broken pool was stopped ...
        with workers.drawn_in_parallel():  # ... and the next block starts a fresh one
            assert workers._pool is not None
    finally:
        workers.shutdown()


def test_the_worker_count_setting(monkeypatch):
    assert workers.worker_count({"EDLA_JAX_FIGURE_WORKERS": "0"}) == 0
    assert workers.worker_count({"EDLA_JAX_FIGURE_WORKERS": " 3 "}) == 3
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    assert workers.worker_count({}) == 0
    monkeypatch.setattr(os, "cpu_count", lambda: 16)
    assert workers.worker_count({}) == 2
    for bad in ("-1", "two", "1.5"):
        with pytest.raises(ValueError, match="EDLA_JAX_FIGURE_WORKERS"):
            workers.worker_count({"EDLA_JAX_FIGURE_WORKERS": bad})


def _console(argv, tmp: Path, **env):
    environ = {**os.environ, "PYTHONPATH": str(ROOT), **env}
    return subprocess.run([sys.executable, "-m", "edla_jax", *argv], capture_output=True, text=True,
                          env=environ, cwd=tmp, timeout=600)


def test_a_console_command_s_figures_on_workers_are_those_drawn_in_process(tmp_path):
    config = str(ROOT / "configs" / "staging_saturn_v.toml")
    # The setting starts a console run's workers (unset, a console run draws in process).
    on = _console(["staging", config, "--out", "on"], tmp_path, EDLA_JAX_FIGURE_WORKERS="2")
    assert on.returncode == 0, on.stderr[-2000:]
    # The same figures drawn here, from the summary the command wrote.
    (tmp_path / "here").mkdir()
    plot_staging(json.loads((tmp_path / "on" / "summary.json").read_text()), lambda n: tmp_path / "here" / n)
    assert _pngs(tmp_path / "on") and _pngs(tmp_path / "on") == _pngs(tmp_path / "here")


def test_a_bad_worker_setting_is_refused_in_one_line_with_nothing_written(tmp_path):
    config = str(ROOT / "configs" / "staging_saturn_v.toml")
    done = _console(["staging", config, "--out", "out"], tmp_path, EDLA_JAX_FIGURE_WORKERS="many")
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "edla-jax: error: EDLA_JAX_FIGURE_WORKERS='many': expected a whole number of processes >= 0 (0 draws the "
        "figures in the command's own process)"]
    assert not (tmp_path / "out").exists()


_KILLED_PARENT = r"""
import os, sys, time
from edla_jax.plots import workers
if __name__ == "__main__":
    workers.start(2)
    for future in workers._warming:
        future.result()
    print(" ".join(str(p.pid) for p in workers._pool._processes.values()), flush=True)
    time.sleep(600)
"""


def test_the_workers_of_a_killed_process_end_with_it(tmp_path):
    # A command or server killed outright (SIGKILL) cannot stop its workers: they notice.
    script = tmp_path / "parent.py"
    script.write_text(_KILLED_PARENT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        pids = [int(p) for p in parent.stdout.readline().split()]
        assert len(pids) == 2
    finally:
        parent.kill()
        parent.wait(timeout=60)
    deadline = time.monotonic() + 30.0
    alive = pids
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [pid for pid in alive if _running(pid)]
    assert not alive, f"workers {alive} outlived their killed parent"


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (ended, not yet reaped by its new parent) has ended too.
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return True
