"""kill -9 during a dispersion or an optimisation (the console script), then --resume: the
stale lock is taken over with a note and the results are those of an uninterrupted run,
bit for bit (timings aside)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from edla_jax.cli import main
from edla_jax.io import lock_path

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "tests" / "data" / "dispersion_small.toml"
# What differs between two runs of the same samples: timings, and how many were resumed.
RUN_KEYS = {"wall_time_s", "total_wall_time_s", "samples_per_second", "first_batch_s",
            "samples_per_second_after_first_batch", "resumed_samples", "batches", "devices"}


@pytest.mark.slow  # three runs of a 12,000-sample dispersion, one in a fresh process
def test_kill_9_during_a_dispersion_then_resume_gives_the_uninterrupted_results(tmp_path, capsys):
    config = tmp_path / "small.toml"
    config.write_text(SMALL.read_text().replace('integrator = "diffrax"', 'integrator = "rk4"\nrk4_dt_s = 4.0'))
    args = ["dispersion", str(config), "--samples", "12000", "--batch-size", "1000", "--no-plots"]
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "EDLA_JAX_CACHE_DIR": "off", "JAX_PLATFORMS": "cpu"}
    proc = subprocess.Popen([sys.executable, "-m", "edla_jax", *args, "--out", str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    checkpoints = out / "checkpoints"
    try:
        deadline = time.monotonic() + 300
        while proc.poll() is None and time.monotonic() < deadline and not list(checkpoints.glob("samples_*.ckpt")):
            time.sleep(0.02)
    finally:
        proc.kill()
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read()[-2000:]
    done = len(list(checkpoints.glob("samples_*.ckpt")))
    assert 1 <= done < 12
    assert lock_path(out).exists() and not (out / "summary.json").exists()

    capsys.readouterr()
    assert main([*args, "--out", str(out), "--resume"]) == 0
    err = capsys.readouterr().err
    assert f"took over the lock of process {proc.pid}" in err and "no longer running" in err
    reference = tmp_path / "reference"
    assert main([*args, "--out", str(reference)]) == 0
    resumed = json.loads((out / "summary.json").read_text())
    whole = json.loads((reference / "summary.json").read_text())
    assert resumed["resumed_samples"] == 1000 * done and whole["resumed_samples"] == 0
    assert {k: v for k, v in resumed.items() if k not in RUN_KEYS} == {k: v for k, v in whole.items() if k not in RUN_KEYS}
    with np.load(out / "samples.npz") as a, np.load(reference / "samples.npz") as b:
        assert a.files == b.files
        for name in a.files:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert (out / "samples.csv").read_bytes() == (reference / "samples.csv").read_bytes()
    assert not lock_path(out).exists() and not (out / "checkpoints").exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == [".out.files.json",
                                                                                 ".reference.files.json"]


GLIDE = ROOT / "tests" / "data" / "glide_max_range.toml"


def _history_without_times(path: Path) -> list[list[str]]:
    rows = [line.split(",") for line in path.read_text().splitlines()]
    keep = [i for i, name in enumerate(rows[0]) if not name.endswith("_s")]
    return [[row[i] for i in keep] for row in rows]


@pytest.mark.slow  # two optimisations to convergence, one in a fresh process
def test_kill_9_during_an_optimisation_then_resume_gives_the_uninterrupted_results(tmp_path, capsys):
    config = tmp_path / "glide.toml"
    config.write_text(GLIDE.read_text().replace("[optimiser]\n", "[optimiser]\ncheckpoint_every = 1\n"))
    args = ["optimise", str(config), "--no-plots"]
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "EDLA_JAX_CACHE_DIR": "off", "JAX_PLATFORMS": "cpu"}
    proc = subprocess.Popen([sys.executable, "-m", "edla_jax", *args, "--out", str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    checkpoint = out / "checkpoint.ckpt"
    try:
        deadline = time.monotonic() + 300
        while proc.poll() is None and time.monotonic() < deadline and not checkpoint.exists():
            time.sleep(0.02)
    finally:
        proc.kill()
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read()[-2000:]
    assert checkpoint.exists() and not (out / "summary.json").exists()
    from edla_jax.io import read_checkpoint_header

    done = read_checkpoint_header(checkpoint)["meta"]["history_shape"][0]  # iterations it had finished
    assert done >= 1

    capsys.readouterr()
    assert main([*args, "--out", str(out), "--resume"]) == 0
    assert f"took over the lock of process {proc.pid}" in capsys.readouterr().err
    reference = tmp_path / "reference"
    assert main([*args, "--out", str(reference)]) == 0
    resumed = json.loads((out / "summary.json").read_text())["optimisation"]
    whole = json.loads((reference / "summary.json").read_text())["optimisation"]
    assert resumed["status"] == "converged" and resumed["iterations"] > done
    times = {"setup_s", "first_iteration_s", "iterations_s", "resimulation_s"}
    assert {k: v for k, v in resumed.items() if k not in times} == {k: v for k, v in whole.items() if k not in times}
    assert _history_without_times(out / "history.csv") == _history_without_times(reference / "history.csv")
    with np.load(out / "controls.npz") as a, np.load(reference / "controls.npz") as b:
        assert a.files == b.files
        for name in a.files:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert not lock_path(out).exists()
