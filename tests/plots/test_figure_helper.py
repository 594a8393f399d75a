"""The figure helper of a console run (:mod:`edla_jax.plots.helper`): a process forked
before JAX is imported draws the figures handed to it, the same PNGs byte for byte as
those drawn in process, into the writer's folder and under the writer's names; a figure
that fails there, or the figures of a helper that died, are drawn in the command's own
process (an error is raised there); the helper keeps none of the command's descriptors;
an interrupted block stops it; and none is forked where a fork would not be safe.

The helper's side runs in a child Python process that imports no JAX, as a console run
has not by the time it forks (this test process has imported JAX, so it forks nothing)."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_plots import LIMITS, synthetic_arrays

from edla_jax.plots import helper
from edla_jax.plots.trajectory import plot_trajectory

ROOT = Path(__file__).resolve().parents[2]

#: The child's script: the arrays from ``arrays.npz``, the helper forked, then the
#: figures of ``plot_trajectory`` drawn in a writer's block; ``setup``, ``before``,
#: ``after`` and ``end`` are statements run before the fork, after it, after the figures
#: were handed over, and after the block.
SCRIPT = """
import json, os, sys
import numpy as np
from edla_jax.plots import helper
from edla_jax.io import ResultWriter
arrays = dict(np.load(sys.argv[1]))
limits = json.loads(sys.argv[3])
held = os.open(sys.argv[1], os.O_RDONLY)  # a descriptor of the command's, as its output lock
helper.allow()
{setup}
forked = helper.start()
{before}
with ResultWriter(sys.argv[2]) as w, helper.figures_drawn(w) as figures:
    figures.draw("plot_trajectory", {arrays}, figures.paths, limits=limits)
    {after}
{end}
print(json.dumps({{"forked": forked, "written": w.written, "jax": "jax" in sys.modules}}))
"""


def _child(tmp_path: Path, before: str = "", after: str = "pass", end: str = "",
           arrays: str = "arrays", setup: str = "") -> subprocess.CompletedProcess:
    np.savez(tmp_path / "arrays.npz", **synthetic_arrays())
    script = SCRIPT.format(before=before, after=after, end=end, arrays=arrays, setup=setup)
    return subprocess.run([sys.executable, "-c", script, str(tmp_path / "arrays.npz"), str(tmp_path / "out"),
                           json.dumps(LIMITS)], capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env={**_environment(), "EDLA_JAX_FIGURE_HELPER": "1"})


def _environment() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def _pngs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.png"))}


@pytest.fixture(scope="module")
def drawn_here(tmp_path_factory) -> dict[str, bytes]:
    folder = tmp_path_factory.mktemp("here")
    plot_trajectory(synthetic_arrays(), lambda n: folder / n, limits=LIMITS)
    return _pngs(folder)


#: Run after the block: the helper, which runs on, holds none of the command's files (an
#: output folder's lock would outlive the command there).
NO_DESCRIPTOR_OF_THE_COMMAND = (
    "fds = {os.readlink(f'/proc/{helper._pid}/fd/' + n) for n in os.listdir(f'/proc/{helper._pid}/fd')}; "
    "assert os.readlink(f'/proc/self/fd/{held}') == sys.argv[1]; assert sys.argv[1] not in fds, fds")


def test_the_helper_draws_the_figures_drawn_in_process_into_the_writer_s_folder(tmp_path, drawn_here):
    # The helper has drawn the figures, not the command: the command's process never
    # imported matplotlib's figure module (checked after the block, before it exits).
    done = _child(tmp_path, after="assert 'matplotlib.figure' not in sys.modules", end=NO_DESCRIPTOR_OF_THE_COMMAND)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.splitlines()[-1])
    assert report["forked"] and not report["jax"]
    assert sorted(report["written"]) == sorted(drawn_here)  # the writer's names, committed
    assert _pngs(tmp_path / "out") == drawn_here


#: Run before the fork: two cores for the helper's drawing processes, and each figure's
#: file says which process drew it (in ``<name>.pid`` beside it).
TWO_DRAWERS_SAYING_WHO_DREW = (
    "import edla_jax.plots.trajectory as t; helper._cores = lambda: 2; save = t.save_figure\n"
    "def saying(fig, path):\n"
    "    save(fig, path); open(str(path) + '.pid', 'w').write(str(os.getpid()))\n"
    "t.save_figure = saying")

#: Run after the block: the helper has reaped every drawing process, and neither it nor
#: the command drew a figure.
DRAWN_BY_TWO_OTHERS = (
    "children = open(f'/proc/{helper._pid}/task/{helper._pid}/children').read().split(); assert not children, children\n"
    "pids = {open(p).read() for p in __import__('glob').glob(sys.argv[2] + '/*.pid')}\n"
    "assert len(pids) == 2 and not pids & {str(os.getpid()), str(helper._pid)}, pids")


def test_two_processes_of_the_helper_draw_a_call_s_figures_between_them(tmp_path, drawn_here):
    # The helper forks a process per part of plot_trajectory's four figures, two at a
    # time: the same PNGs, each drawn once, and none of those processes left running.
    done = _child(tmp_path, setup=TWO_DRAWERS_SAYING_WHO_DREW, end=DRAWN_BY_TWO_OTHERS)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.splitlines()[-1])
    assert report["forked"] and sorted(report["written"]) == sorted(drawn_here)
    assert _pngs(tmp_path / "out") == drawn_here


def test_the_helper_splits_the_figure_calls_that_take_a_part():
    import edla_jax.plots as plots

    for name in ("plot_trajectory", "plot_optimisation", "plot_dispersion", "plot_guided_dispersion", "plot_ascent"):
        assert helper._parts(getattr(plots, name), 3) == 3, name
    for name in ("plot_bank_command", "plot_descent", "plot_staging"):
        assert helper._parts(getattr(plots, name), 3) == 1, name


def test_a_figure_that_fails_on_the_helper_is_drawn_in_process_and_raises_there(tmp_path):
    # Arrays without the altitude: the helper's figure fails; drawn again in the
    # command's process, it raises there, and the writer commits nothing.
    done = _child(tmp_path, arrays="{k: v for k, v in arrays.items() if k != 'h_m'}")
    assert done.returncode == 1
    assert done.stderr.rstrip().splitlines()[-1] == "KeyError: 'h_m'"
    assert "edla_jax/plots/helper.py" in done.stderr  # raised by the in-process draw
    assert not (tmp_path / "out").exists()


def test_the_figures_of_a_helper_that_died_are_drawn_in_process(tmp_path, drawn_here):
    kill = "import signal; os.kill(helper._pid, signal.SIGKILL)"
    for when in ("before", "after"):  # dead before the figures are handed over, or while it draws them
        out = tmp_path / when
        out.mkdir()
        done = _child(out, **{when: kill})
        assert done.returncode == 0, done.stderr[-3000:]
        assert json.loads(done.stdout.splitlines()[-1])["forked"]
        assert _pngs(out / "out") == drawn_here


def test_no_helper_is_forked_where_jax_runs_or_it_is_not_asked_for(monkeypatch):
    monkeypatch.setattr(helper, "_allowed", False)
    assert helper.start() is False  # not asked for (a library call)
    helper.allow()
    assert "jax" in sys.modules
    assert helper.start() is False and helper._conn is None  # this process has JAX's threads
    monkeypatch.setenv(helper.ENV_HELPER, "0")
    assert helper._wanted() is False
    monkeypatch.setenv(helper.ENV_HELPER, "")
    assert helper._wanted() is (len(os.sched_getaffinity(0)) >= 2)
    monkeypatch.setattr(helper, "_cores", lambda: 1)
    assert helper._wanted() is False  # one core to share with the command: no helper


def test_an_interrupted_block_stops_the_helper_and_leaves_nothing_behind(tmp_path):
    # Ctrl-C while the helper draws: the block stops the helper before the writer
    # removes its folder, so no figure lands there (or re-creates it) afterwards.
    done = _child(tmp_path, after="raise KeyboardInterrupt")
    assert done.returncode != 0 and done.stderr.rstrip().endswith("KeyboardInterrupt")
    time.sleep(1.0)  # longer than the helper takes to draw the four figures
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arrays.npz"]


@pytest.mark.slow  # an optimisation of its own (tests/optimise/test_optimise.py checks the data's leaves)
def test_the_optimise_figures_data_draws_without_jax_the_figures_of_the_result(tmp_path):
    # What the optimise command hands its helper: the figures' data, limit mesh included,
    # unpickled and drawn in a process that never imports JAX, are the figures that
    # plot_optimisation draws from the optimisation's result in process.
    from edla_jax.config import load_config
    from edla_jax.jobs import run_optimise
    from edla_jax.plots.optimise import plot_optimisation
    from edla_jax.plots.optimise_data import figure_data

    text = (ROOT / "tests" / "data" / "glide_max_range.toml").read_text()
    config = tmp_path / "glide.toml"
    config.write_text(text.replace("[constraints.final]", "[constraints]\nmax_load_factor_g = 2.5\n[constraints.final]"))
    result = run_optimise(load_config(config), iterations=3)
    data = figure_data(result)
    assert data.limit_mesh is not None and data.limits == {"max_load_factor_g": 2.5}
    (tmp_path / "data.pkl").write_bytes(pickle.dumps(data))
    (tmp_path / "here").mkdir()
    names = plot_optimisation(result, lambda n: tmp_path / "here" / n)
    script = ("import pickle, sys; from pathlib import Path; from edla_jax.plots.optimise import plot_optimisation; "
              "data = pickle.loads(Path(sys.argv[1]).read_bytes()); out = Path(sys.argv[2]); out.mkdir(); "
              "plot_optimisation(data, lambda n: out / n); assert 'jax' not in sys.modules")
    done = subprocess.run([sys.executable, "-c", script, str(tmp_path / "data.pkl"), str(tmp_path / "there")],
                          capture_output=True, text=True, timeout=300, cwd=ROOT, env=_environment())
    assert done.returncode == 0, done.stderr[-3000:]
    assert len(names) == 8 and _pngs(tmp_path / "there") == _pngs(tmp_path / "here")


def test_a_job_holding_anything_but_plain_objects_is_refused_for_the_helper():
    # Unpickled there, an object of another module imports that module in the helper (JAX,
    # for a JAX array or a job's result): such a figure is drawn in the command's process
    # instead (FigureCalls.draw falls back on any pickling error).
    import jax.numpy as jnp

    from edla_jax.config import load_config
    from edla_jax.plots.optimise_data import OptimisationFigureData

    arrays = synthetic_arrays()
    plain = {"arrays": arrays, "where": Path("x.png"), "n": np.float64(2.0), "names": ("a", "b")}
    assert pickle.loads(helper._dumps_without_jax(("m", "f", (plain,), {})))[2][0].keys() == plain.keys()
    helper._dumps_without_jax(OptimisationFigureData(arrays, {}, {}, [], [], {}, None))  # the figures' own
    with pytest.raises(TypeError, match="jaxlib"):
        helper._dumps_without_jax(("m", "f", ({**arrays, "h_m": jnp.asarray(arrays["h_m"])},), {}))
    with pytest.raises(TypeError, match="edla_jax.config"):
        helper._dumps_without_jax(("m", "f", (load_config(ROOT / "configs" / "apollo10.toml"),), {}))


#: A console run of ``edla-jax`` (``main()`` on this process's arguments, as the entry
#: point runs it) that says at its exit whether its own process imported matplotlib's
#: figures: it has not where every figure went to the helper.
CONSOLE_RUN = """
import atexit, sys
atexit.register(lambda: print("matplotlib.figure in the command:", "matplotlib.figure" in sys.modules, file=sys.stderr))
sys.argv = ["edla-jax", *sys.argv[1:]]
from edla_jax.cli.main import main
main()
"""


@pytest.mark.slow  # five commands in fresh processes, each compiling its programs
@pytest.mark.parametrize("args, figures", [
    (["simulate", "configs/apollo10.toml"], 4),
    (["dispersion", "configs/apollo10_dispersion.toml", "--samples", "200", "--batch-size", "200"], 5),
    (["optimise", "configs/shuttle_crossrange.toml"], 8),
    (["staging", "configs/staging_saturn_v.toml"], 2),
    (["ascent", "configs/saturn_v.toml"], 4),
], ids=lambda v: v[0] if isinstance(v, list) else None)
def test_a_console_command_hands_every_figure_to_the_helper(tmp_path, args, figures):
    # Nothing a command hands over may fall back to its own process unnoticed: a job
    # holding one JAX array would be drawn there, slower, with the same files.
    env = {k: v for k, v in _environment().items() if k not in (helper.ENV_HELPER, "EDLA_JAX_FIGURE_WORKERS")}
    done = subprocess.run([sys.executable, "-c", CONSOLE_RUN, *args, "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=600, cwd=ROOT, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stderr.rstrip().splitlines()[-1] == "matplotlib.figure in the command: False", done.stderr[-3000:]
    assert len(list((tmp_path / "out").glob("*.png"))) >= figures
