"""A dispersion run as several processes (``jax.distributed``, Gloo on CPU): the same
samples, bit for bit, and the same statistics as one process over as many devices; a
resume on the checkpoints of another run; the command line's flags and environment."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
import time
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest
from xla_settings import xla_flags_with_devices

from edla_jax import distributed
from edla_jax.cli.main import build_parser
from edla_jax.dispersion import Batch
from edla_jax.dispersion.distributed import from_first, pack_batches, share_batches, unpack_batches
from edla_jax.jobs.common import batch_file_name

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "tests" / "data" / "dispersion_small.toml"
# What a process's environment must not carry into these runs: a launcher's or JAX's own
# multi-process settings, or a device count of the caller's.
_FOREIGN = ("SLURM_", "OMPI_", "JAX_COORDINATOR", "JAX_LOCAL_DEVICE_IDS", "JAX_NUM_CPU_DEVICES", "XLA_FLAGS")
# The summary's entries that measure time, which legitimately differ between runs.
_TIMINGS = {"wall_time_s", "samples_per_second", "first_batch_s", "samples_per_second_after_first_batch",
            "total_wall_time_s"}


def _environment(devices: int) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(_FOREIGN)}
    env.update(PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu", EDLA_JAX_CACHE_DIR="off",
               XLA_FLAGS=xla_flags_with_devices(devices))
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _parse(*flags: str) -> Namespace:
    return build_parser().parse_args(["dispersion", "c.toml", *flags])


# --- the command line's flags, and when a run starts the runtime (no JAX needed) ---

@pytest.mark.parametrize("flags, message", [
    (["--coordinator", "localhost"], "expected HOST:PORT"),
    (["--coordinator", "host:0"], "a port in 1 ... 65535"),
    (["--coordinator", "host:65536"], "a port in 1 ... 65535"),
    (["--coordinator", ":1234"], "expected HOST:PORT"),
    (["--coordinator", "::1:1234"], "IPv6 host in brackets"),
    (["--processes", "0"], "an integer >= 1"),
    (["--processes", "two"], "an integer >= 1"),
    (["--process-id", "-1"], "an integer >= 0"),
])
def test_bad_flags_are_one_line_usage_errors(flags, message, capsys):
    with pytest.raises(SystemExit) as exit:
        _parse(*flags)
    assert exit.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("edla-jax dispersion: error: argument ") and flags[0] in err and message in err, err


def test_good_flags_are_read():
    args = _parse("--coordinator", "10.0.0.1:1234", "--processes", "4", "--process-id", "3")
    assert (args.coordinator, args.processes, args.process_id) == ("10.0.0.1:1234", 4, 3)
    assert _parse("--coordinator", "[::1]:80").coordinator == "[::1]:80"
    plain = _parse()
    assert (plain.coordinator, plain.processes, plain.process_id) == (None, None, None)


def test_the_environment_decides_only_where_the_flags_say_nothing():
    slurm = {"SLURM_JOB_ID": "7", "SLURM_STEP_NODELIST": "n[1-2]", "SLURM_PROCID": "0", "SLURM_LOCALID": "0"}
    assert not distributed.requested(environ={})
    assert distributed.requested(environ={"JAX_COORDINATOR_ADDRESS": "n1:1234"})
    assert distributed.requested(environ={**slurm, "SLURM_NTASKS": "2"})
    assert not distributed.requested(environ={**slurm, "SLURM_NTASKS": "1"})  # a one-task srun: a plain run
    assert not distributed.requested(environ={"SLURM_NTASKS": "2"})  # not a launch JAX detects
    assert distributed.requested(environ={"OMPI_MCA_orte_hnp_uri": "x", "OMPI_COMM_WORLD_SIZE": "3",
                                          "OMPI_COMM_WORLD_RANK": "1"})
    # Flags first: one process never starts the runtime; a coordinator or index asks for it.
    assert not distributed.requested(processes=1, environ={**slurm, "SLURM_NTASKS": "2"})
    assert distributed.requested(coordinator="h:1", environ={})
    assert distributed.requested(process_id=0, environ={})


def test_a_process_index_past_the_count_ends_the_command_before_jax_starts(capsys):
    args = _parse("--coordinator", "127.0.0.1:1234", "--processes", "2", "--process-id", "2")
    with pytest.raises(SystemExit) as exit:
        distributed.start_for_command(args)
    assert exit.value.code == 2
    assert capsys.readouterr().err.strip() == ("edla-jax: error: --process-id: expected an index below --processes 2, "
                                               "got 2")
    # One process: nothing starts, and the process keeps its output folder.
    one = _parse("--processes", "1", "--out", "here")
    assert distributed.start_for_command(one) is False  # not a secondary process
    assert one.out == "here"


def test_several_processes_with_no_coordinator_is_a_one_line_error(tmp_path):
    # JAX finds no coordinator (no flag, no variable, no launcher): exit 2 before any work.
    done = subprocess.run([sys.executable, "-m", "edla_jax", "dispersion", str(SMALL), "--processes", "2",
                           "--process-id", "1", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, env=_environment(1), timeout=120)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("edla-jax: error: coordinator_address should be defined"), lines
    assert "--coordinator HOST:PORT" in lines[0]
    assert not (tmp_path / "out").exists()


# --- what the processes exchange: with one process, the input itself ---

def test_batches_travel_between_processes_exactly():
    batches = [Batch(0, 3, {"values": np.arange(6.0).reshape(3, 2), "log_density_nodes": np.zeros((3, 0))},
                     {"status": np.array([0, 2, 5], dtype=np.int32), "final_state": np.full((3, 7), -0.0),
                      "t_final_s": np.array([np.nan, np.inf, 1e-300])}),
               Batch(3, 5, {"values": np.ones((2, 2))}, {"status": np.zeros(2, dtype=np.int32)})]
    note = {"path": "out/checkpoints", "key": None, "expected": "checkpoints of a different config"}
    for sent, said in ((batches, note), ([], None)):
        got, heard = unpack_batches(pack_batches(sent, said))
        assert heard == said and len(got) == len(sent)
        for a, b in zip(got, sent):
            assert (a.start, a.stop) == (b.start, b.stop)
            for x, y in ((a.inputs, b.inputs), (a.outcomes, b.outcomes)):
                assert x.keys() == y.keys()
                for k in x:
                    assert x[k].dtype == y[k].dtype and x[k].shape == y[k].shape
                    assert x[k].tobytes() == y[k].tobytes(), k  # bit for bit, -0.0 and NaN included
    # One process: the batches and the decisions are its own.
    assert share_batches(batches, note) == (batches, note)
    assert from_first((np.int32(1), np.float64(0.25))) == (1, 0.25)


# --- two processes against one ---

def _config(tmp_path: Path) -> Path:
    """The small dispersion on the fixed-step integrator (the cheapest program), in three
    batches, so that a resume has a batch to take and two to fly."""
    text = SMALL.read_text().replace('integrator = "diffrax"', 'integrator = "rk4"\nrk4_dt_s = 4.0')
    text = text.replace("samples = 64", "samples = 48").replace("batch_size = 32", "batch_size = 16")
    assert "samples = 48" in text and "batch_size = 16" in text and 'integrator = "rk4"' in text
    path = tmp_path / "small.toml"
    path.write_text(text)
    return path


# The one-process reference, run through the command line as a console run is, keeping a
# copy of its first batch's checkpoint (a run deletes its checkpoints when it finishes).
_REFERENCE = """
import shutil, sys
import edla_jax.jobs.dispersion as job
from edla_jax.cli.main import main
save = job.save_dispersion_batch
def keep_first(folder, batch, fingerprint):
    save(folder, batch, fingerprint)
    if batch.start == 0:
        shutil.copytree(folder, {kept!r})
job.save_dispersion_batch = keep_first
sys.exit(main({argv!r}))
"""


def _two_processes(config: Path, out: Path, *flags: str, timeout_s: float = 300) -> tuple[float, list[str]]:
    """Run the dispersion as two processes of one device each; the wall time and each
    process's stderr. (experiments/bench_latency.py --distributed times the same.)"""
    address = f"127.0.0.1:{_free_port()}"
    start = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-m", "edla_jax", "dispersion", str(config), "--no-plots",
                               "--out", str(out), "--coordinator", address, "--processes", "2",
                               "--process-id", str(i), *flags],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_environment(1))
             for i in (0, 1)]
    outputs = []
    try:
        for p in procs:
            outputs.append(p.communicate(timeout=timeout_s))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    wall = time.perf_counter() - start
    for i, (p, (_, err)) in enumerate(zip(procs, outputs)):
        assert p.returncode == 0, f"process {i}: {err[-3000:]}"
    return wall, [err for _, err in outputs]


def _samples(out: Path) -> dict[str, np.ndarray]:
    with np.load(out / "samples.npz") as data:
        return {k: data[k] for k in data.files}


def _without_timings(summary):
    if isinstance(summary, dict):
        return {k: _without_timings(v) for k, v in summary.items() if k not in _TIMINGS}
    return summary


def _assert_same_run(got: Path, want: Path, resumed: int):
    a, b = _samples(got), _samples(want)
    assert a.keys() == b.keys()
    for key in a:  # every array, bit for bit (NaN where the reference has NaN)
        assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape, key
        assert a[key].tobytes() == b[key].tobytes(), key
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (got, want))
    assert sa["devices"] == sb["devices"] == 2 and sa["samples"] == 48
    assert sa["resumed_samples"] == resumed and sa["batches"] == 3 - resumed // 16
    for s in (sa, sb):  # what legitimately differs: the timings, and what a resume skipped
        s.pop("resumed_samples"), s.pop("batches")
    assert _without_timings(sa) == _without_timings(sb)
    assert not (got / "checkpoints").exists()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The config, the one-process run's output folder (two devices, as the two
    processes have together) and a copy of its first batch's checkpoint."""
    tmp_path = tmp_path_factory.mktemp("distributed")
    config = _config(tmp_path)
    out, kept = tmp_path / "one", tmp_path / "kept"
    argv = ["dispersion", str(config), "--no-plots", "--out", str(out)]
    done = subprocess.run([sys.executable, "-c", _REFERENCE.format(kept=str(kept), argv=argv)],
                          capture_output=True, text=True, env=_environment(2), timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert [p.name for p in kept.glob("*.ckpt")] == [batch_file_name(0, 16)]
    return config, out, kept


@pytest.mark.slow
def test_two_processes_fly_the_samples_and_statistics_of_one(reference, tmp_path):
    # Process 0 writes the results, process 1 nothing (both are given the same --out).
    config, one, _ = reference
    two = tmp_path / "two"
    _, errors = _two_processes(config, two)
    _assert_same_run(two, one, resumed=0)
    assert "edla-jax: compil" not in errors[1]  # the compile notices: process 0's alone
    # Nothing beside what one process writes (the results and the writer's list of them).
    assert sorted(p.name for p in tmp_path.iterdir()) == [".two.files.json", "two"]
    assert sorted(p.name for p in two.iterdir()) == sorted(p.name for p in one.iterdir())


@pytest.mark.slow
def test_two_processes_resume_on_the_checkpoints_process_0_finds(reference, tmp_path):
    # Process 0 reads the checkpoint and hands the batch to process 1: both fly the rest.
    config, one, kept = reference
    resumed = tmp_path / "resumed"
    (resumed / "checkpoints").mkdir(parents=True)
    for f in kept.glob("*.ckpt"):
        (resumed / "checkpoints" / f.name).write_bytes(f.read_bytes())
    _, errs = _two_processes(config, resumed, "--resume")
    _assert_same_run(resumed, one, resumed=16)
    assert "dispersion:" in errs[0] and "dispersion:" not in errs[1]  # the progress bar is process 0's alone


@pytest.mark.slow
def test_a_resume_on_another_runs_checkpoints_stops_every_process(tmp_path):
    # Process 0 refuses the foreign checkpoints; process 1, which reads none, learns it
    # from process 0 and stops with the same one-line error instead of waiting for it.
    config = _config(tmp_path)
    out = tmp_path / "out"
    (out / "checkpoints").mkdir(parents=True)
    script = textwrap.dedent(f"""
        import numpy as np
        from pathlib import Path
        from edla_jax.dispersion import Batch
        from edla_jax.jobs.common import save_dispersion_batch
        save_dispersion_batch(Path({str(out / 'checkpoints')!r}),
                              Batch(0, 1, {{"values": np.zeros((1, 6))}}, {{"status": np.zeros(1, np.int32)}}),
                              "another run")
    """)
    subprocess.run([sys.executable, "-c", script], check=True, env=_environment(1), timeout=120)
    address = f"127.0.0.1:{_free_port()}"
    procs = [subprocess.Popen([sys.executable, "-m", "edla_jax", "dispersion", str(config), "--no-plots", "--resume",
                               "--out", str(out), "--coordinator", address, "--processes", "2", "--process-id", str(i)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_environment(1))
             for i in (0, 1)]
    try:
        errs = [p.communicate(timeout=200)[1] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for i, (p, err) in enumerate(zip(procs, errs)):
        assert p.returncode == 2, f"process {i}: {err[-3000:]}"
        assert "checkpoints of a different config or dispersion" in err.strip().splitlines()[-1], err[-2000:]
