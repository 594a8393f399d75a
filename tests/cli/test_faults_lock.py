"""Faults of concurrent runs: two processes on one --out (the second refuses in one line,
exit 2, touching nothing; SIGTERM ends the first through its clean-up), and a resume
from a checkpoint folder that another run has written into (each batch file carries its
run's fingerprint, so no row of the other run is taken)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from edla_jax.cli import main
from edla_jax.config import parse_config, read_toml
from edla_jax.io import lock_path
from edla_jax.jobs import run_dispersion

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "tests" / "data" / "dispersion_small.toml"
RK4 = {"integrator": "rk4", "rk4_dt_s": 4.0}


def _tree(folder: Path) -> dict[str, tuple[int, int] | None]:
    """Every path under ``folder``, a file with its size and modification time (ns)."""
    out = {}
    for path in sorted(folder.rglob("*")):
        st = path.stat()
        out[str(path.relative_to(folder))] = (st.st_size, st.st_mtime_ns) if path.is_file() else None
    return out


def test_a_second_process_on_the_same_out_refuses_in_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"older": "results"}\n')  # results of an earlier run
    env = {**os.environ, "PYTHONPATH": str(ROOT), "EDLA_JAX_CACHE_DIR": "off", "JAX_PLATFORMS": "cpu"}
    first = subprocess.Popen(
        [sys.executable, "-m", "edla_jax", "dispersion", str(SMALL), "--out", str(out), "--samples", "20000",
         "--batch-size", "1000", "--no-plots"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lock = lock_path(out)
    try:
        deadline = time.monotonic() + 120
        while not lock.exists() and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert lock.exists(), first.stderr.read() if first.poll() is not None else "no lock within 120 s"
        owner = json.loads(lock.read_text())
        assert owner["pid"] == first.pid
        # Only what the second run could touch: the first writes its checkpoints meanwhile.
        before = {k: v for k, v in _tree(tmp_path).items() if not k.startswith("out/checkpoints")}
        capsys.readouterr()
        assert main(["dispersion", str(SMALL), "--out", str(out), "--no-plots"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("edla-jax: error: --out")
        assert f"in use by process {first.pid}" in err
        assert first.poll() is None, "the first run ended before the second was tried"
        after = {k: v for k, v in _tree(tmp_path).items() if not k.startswith("out/checkpoints")}
        assert after == before and json.loads(lock.read_text()) == owner
    finally:
        if first.poll() is None:
            first.send_signal(signal.SIGTERM)
        try:
            first.wait(timeout=300)
        except subprocess.TimeoutExpired:
            first.kill()
            raise
    # SIGTERM ends the first run through its clean-up: its lock and temporary folder
    # removed, the earlier results untouched.
    assert first.returncode == 128 + signal.SIGTERM, first.stderr.read()[-2000:]
    assert not lock.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    assert json.loads((out / "summary.json").read_text()) == {"older": "results"}


def _config(seed: int):
    data = read_toml(SMALL)
    data["dispersion"] = {**data["dispersion"], **RK4, "seed": seed}
    return parse_config(data, source=str(SMALL))


@pytest.mark.slow  # the resume tests of tests/dispersion stay in the default suite
def test_a_resume_after_another_run_wrote_into_the_checkpoints_uses_none_of_its_rows(tmp_path):
    """Run A (seed 0) leaves both of its batch files; run B (seed 7) wrote its first batch
    into the same folder, replacing A's file of the same name, and was stopped. B's resume
    takes its own batch, reruns the second instead of taking A's, and gives B's
    uninterrupted result bit for bit."""
    a_dir, b_dir = tmp_path / "a", tmp_path / "b"
    run_dispersion(_config(0), samples=64, batch_size=32, checkpoint_dir=a_dir)
    b_full = run_dispersion(_config(7), samples=64, batch_size=32, checkpoint_dir=b_dir)
    mixed = tmp_path / "mixed"
    shutil.copytree(a_dir, mixed)
    first = "samples_0000000000_0000000032.ckpt"
    shutil.copy2(b_dir / first, mixed / first)
    assert sorted(p.name for p in mixed.iterdir()) == [first, "samples_0000000032_0000000064.ckpt"]
    resumed = run_dispersion(_config(7), samples=64, batch_size=32, checkpoint_dir=mixed, resume=True)
    assert resumed.summary["resumed_samples"] == 32 and resumed.record.batches == 1
    assert resumed.samples.keys() == b_full.samples.keys()
    for key, value in b_full.samples.items():
        np.testing.assert_array_equal(resumed.samples[key], value, err_msg=key)
    # The rerun batch is B's, not A's (which differ: another seed draws other inputs).
    rows = slice(32, 64)
    a_mass = run_dispersion(_config(0), samples=64, batch_size=32, checkpoint_dir=a_dir, resume=True).samples
    assert not np.array_equal(a_mass["vehicle.mass_kg"][rows], resumed.samples["vehicle.mass_kg"][rows])


def test_batch_files_are_taken_by_the_fingerprint_each_carries_not_by_name(tmp_path):
    """A folder of files of two runs, one of them renamed: the resume of one run takes
    exactly its own files, whatever their names."""
    from edla_jax.dispersion import Batch
    from edla_jax.jobs.common import load_dispersion_batches, save_dispersion_batch

    def batch(start, stop, value):
        rows = np.full(stop - start, value)
        return Batch(start, stop, {"x": rows}, {"y": 2 * rows})

    save_dispersion_batch(tmp_path, batch(0, 4, 1.0), "run-b")
    save_dispersion_batch(tmp_path, batch(4, 8, -1.0), "run-a")
    save_dispersion_batch(tmp_path, batch(8, 12, 3.0), "run-b")
    # Run A's file under the name run B's next batch would have.
    shutil.copy2(tmp_path / "samples_0000000004_0000000008.ckpt", tmp_path / "samples_0000000012_0000000016.ckpt")
    got = load_dispersion_batches(tmp_path, "run-b")
    assert [(b.start, b.stop) for b in got] == [(0, 4), (8, 12)]
    assert all(np.all(b.inputs["x"] > 0) and np.all(b.outcomes["y"] > 0) for b in got)
    assert [(b.start, b.stop) for b in load_dispersion_batches(tmp_path, "run-a")] == [(4, 8)]
    # A batch of the same run over rows already taken (another batch size) is not taken again.
    save_dispersion_batch(tmp_path, batch(0, 8, 5.0), "run-b")
    assert [(b.start, b.stop) for b in load_dispersion_batches(tmp_path, "run-b")] == [(0, 4), (8, 12)]
