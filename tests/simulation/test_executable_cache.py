"""The on-disk executable cache: a second process (here: a second call) loads the compiled
program instead of tracing it, with the same results; a damaged file is rebuilt."""

import os
import subprocess
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from edla_jax.simulation import executable_cache as ec  # noqa: E402


def _fn(params, x):
    return {"y": jnp.sin(params["a"] * x) + params["b"], "n": jnp.sum(x)}


@pytest.fixture
def without_jax_persistent_cache():
    """JAX's own persistent cache off for the test. A CLI test run earlier in the same
    process turns it on (with every program cached, however quick its compilation); a
    program JAX serves from it is, by design, not kept here (see the module under test),
    so the files this test counts would depend on which tests ran before it."""
    from jax._src import compilation_cache

    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    compilation_cache.reset_cache()
    yield
    jax.config.update("jax_compilation_cache_dir", before)
    compilation_cache.reset_cache()


def test_compiled_program_is_kept_loaded_and_rebuilt_when_damaged(tmp_path, monkeypatch, without_jax_persistent_cache):
    monkeypatch.setattr(ec, "cache_directory", lambda: tmp_path)
    args = ({"a": jnp.asarray(2.0), "b": jnp.arange(3.0)}, jnp.linspace(0.0, 1.0, 3))
    out_treedef = jax.tree_util.tree_structure({"y": 0.0, "n": 0.0})
    want = _fn(*args)

    first = ec.compile_cached(_fn, args, out_treedef, name="t")
    np.testing.assert_array_equal(first(*args)["y"], want["y"])
    ec.wait_for_kept()
    (path,) = tmp_path.glob("t-*.bin")  # kept once it has run

    stamp = path.stat().st_mtime_ns
    second = ec.compile_cached(_fn, args, out_treedef, name="t")  # loaded, not rebuilt
    assert path.stat().st_mtime_ns == stamp
    other = ({"a": jnp.asarray(-1.0), "b": jnp.ones(3)}, jnp.linspace(1.0, 2.0, 3))
    got = second(*other)
    np.testing.assert_array_equal(got["y"], _fn(*other)["y"])
    np.testing.assert_array_equal(got["n"], _fn(*other)["n"])

    # A different static setting is a different program.
    ec.compile_cached(_fn, args, out_treedef, name="t", extra="lanes=8")(*args)
    ec.wait_for_kept()
    assert len(list(tmp_path.glob("t-*.bin"))) == 2

    path.write_bytes(b"not an executable")
    third = ec.compile_cached(_fn, args, out_treedef, name="t")
    np.testing.assert_array_equal(third(*args)["y"], want["y"])
    ec.wait_for_kept()
    assert path.read_bytes() != b"not an executable"


def test_a_program_built_again_in_the_same_process_is_not_read_again(tmp_path, monkeypatch,
                                                                     without_jax_persistent_cache):
    # The loaded executable is reused while its file is the one it came from; a file
    # written since (another process's, of the same key) is read again.
    from jax.experimental import serialize_executable

    monkeypatch.setattr(ec, "cache_directory", lambda: tmp_path)
    args = ({"a": jnp.asarray(0.5), "b": jnp.arange(4.0)}, jnp.linspace(0.0, 2.0, 4))
    out_treedef = jax.tree_util.tree_structure({"y": 0.0, "n": 0.0})
    ec.compile_cached(_fn, args, out_treedef, name="again")(*args)  # compiled, kept, remembered
    ec.wait_for_kept()
    loads = []
    real = serialize_executable.deserialize_and_load
    monkeypatch.setattr(serialize_executable, "deserialize_and_load",
                        lambda *a, **k: loads.append(1) or real(*a, **k))
    other = ({"a": jnp.asarray(3.0), "b": jnp.ones(4)}, jnp.linspace(1.0, 2.0, 4))
    for _ in range(2):
        got = ec.compile_cached(_fn, args, None, name="again")(*other)  # its result structure kept too
        np.testing.assert_array_equal(got["y"], _fn(*other)["y"])
    assert loads == []
    (path,) = tmp_path.glob("again-*.bin")
    path.write_bytes(path.read_bytes())  # the same bytes, a new file
    os.utime(path, ns=(1, 1))
    np.testing.assert_array_equal(ec.compile_cached(_fn, args, out_treedef, name="again")(*other)["n"],
                                  _fn(*other)["n"])
    assert loads == [1]


def test_the_hooks_name_a_compilation_and_a_load_from_the_file_and_nothing_else(tmp_path, monkeypatch,
                                                                                 without_jax_persistent_cache):
    # What the optimise command starts its other programs on: a first run's compilation
    # (after the trace) or a repeated run's load from the file, never an in-process recall.
    from jax.experimental import serialize_executable

    monkeypatch.setattr(ec, "cache_directory", lambda: tmp_path)
    args = ({"a": jnp.asarray(1.5), "b": jnp.arange(2.0)}, jnp.linspace(0.0, 1.0, 2))
    calls = []

    def hooks(when):
        return dict(before_compile=lambda: calls.append(f"compiled ({when})"),
                    after_load=lambda: calls.append(f"loaded ({when})"))

    ec.compile_cached(_fn, args, name="hook", **hooks("first"))(*args)
    ec.wait_for_kept()
    assert calls == ["compiled (first)"]
    ec.compile_cached(_fn, args, name="hook", **hooks("recalled"))(*args)
    assert calls == ["compiled (first)"]
    ec._LOADED.clear()  # as a later process, which reads the file
    loads = []
    real = serialize_executable.deserialize_and_load
    monkeypatch.setattr(serialize_executable, "deserialize_and_load",
                        lambda *a, **k: loads.append(1) or real(*a, **k))
    got = ec.compile_cached(_fn, args, name="hook", **hooks("later process"))(*args)
    np.testing.assert_array_equal(got["y"], _fn(*args)["y"])
    assert loads == [1] and calls == ["compiled (first)", "loaded (later process)"]


def test_a_program_built_again_while_it_is_being_kept_takes_the_compiled_one(tmp_path, monkeypatch,
                                                                              without_jax_persistent_cache):
    # The first call runs the compiled executable and leaves the keeping (load back, run,
    # write) to a thread: until that thread has written the file, building the program
    # again in this process neither traces nor compiles it, and the file appears only
    # once the loaded executable has run.
    import threading

    from jax.experimental import serialize_executable

    monkeypatch.setattr(ec, "cache_directory", lambda: tmp_path)
    release = threading.Event()
    real = serialize_executable.deserialize_and_load

    def held(*a, **k):
        release.wait(timeout=60)
        return real(*a, **k)

    monkeypatch.setattr(serialize_executable, "deserialize_and_load", held)
    traces = []

    def fn(params, x):
        traces.append(1)
        return _fn(params, x)

    args = ({"a": jnp.asarray(1.25), "b": jnp.arange(3.0)}, jnp.linspace(0.0, 1.0, 3))
    first = ec.compile_cached(fn, args, name="pending")(*args)
    assert traces == [1] and not list(tmp_path.glob("pending-*.bin"))
    again = ec.compile_cached(fn, args, name="pending")(*args)
    assert traces == [1]
    np.testing.assert_array_equal(again["y"], first["y"])
    release.set()
    ec.wait_for_kept()
    assert len(list(tmp_path.glob("pending-*.bin"))) == 1


def test_compiler_options_reach_xla_and_key_a_program_of_their_own(tmp_path, monkeypatch,
                                                                   without_jax_persistent_cache):
    # The batched optimisation compiles with the fusion emitters in a process of the
    # elemental ones: the option must reach XLA (a bad value is refused by it), and the
    # program so compiled is another file than the one under the process's settings.
    monkeypatch.setattr(ec, "cache_directory", lambda: tmp_path)
    args = ({"a": jnp.asarray(0.5), "b": jnp.arange(4.0)}, jnp.linspace(0.0, 1.0, 4))
    with pytest.raises(Exception, match="xla_cpu_use_fusion_emitters"):
        ec.compile_cached(_fn, args, name="options", compiler_options={"xla_cpu_use_fusion_emitters": "maybe"})
    plain = ec.compile_cached(_fn, args, name="options")(*args)
    fused = ec.compile_cached(_fn, args, name="options", compiler_options=ec.fusion_emitters())(*args)
    np.testing.assert_allclose(fused["y"], plain["y"], rtol=1e-15)
    ec.wait_for_kept()
    assert len(list(tmp_path.glob("options-*.bin"))) == 2


def test_without_a_cache_directory_it_is_plain_jit(monkeypatch):
    monkeypatch.setattr(ec, "cache_directory", lambda: None)
    args = ({"a": jnp.asarray(2.0), "b": jnp.arange(3.0)}, jnp.linspace(0.0, 1.0, 3))
    f = ec.compile_cached(_fn, args, None, name="t")
    np.testing.assert_array_equal(f(*args)["y"], _fn(*args)["y"])


def test_an_executable_that_does_not_run_is_dropped_and_not_kept(tmp_path, monkeypatch):
    """As an executable served from JAX's own cache serialises (see the module): the run
    falls back to the compiled program and nothing is written."""
    from jax.experimental import serialize_executable

    monkeypatch.setattr(ec, "cache_directory", lambda: tmp_path)

    def broken(*a, **k):
        def run(*args):
            raise RuntimeError("Function fusion.1 not found")

        return run

    monkeypatch.setattr(serialize_executable, "deserialize_and_load", broken)
    args = ({"a": jnp.asarray(2.0), "b": jnp.arange(3.0)}, jnp.linspace(0.0, 1.0, 3))
    out_treedef = jax.tree_util.tree_structure({"y": 0.0, "n": 0.0})
    f = ec.compile_cached(_fn, args, out_treedef, name="t")
    np.testing.assert_array_equal(f(*args)["y"], _fn(*args)["y"])
    ec.wait_for_kept()
    assert not list(tmp_path.glob("t-*.bin"))


def test_a_program_with_a_host_callback_is_not_kept(tmp_path, monkeypatch):
    monkeypatch.setattr(ec, "cache_directory", lambda: tmp_path)
    seen = []

    def fn(x):
        jax.debug.callback(lambda v: seen.append(float(v)), x)
        return 2.0 * x

    f = ec.compile_cached(fn, (jnp.asarray(3.0),), jax.tree_util.tree_structure(0.0), name="cb")
    assert float(f(jnp.asarray(3.0))) == 6.0 and seen == [3.0]
    assert not list(tmp_path.glob("cb-*.bin"))


_FRESH_PROCESS = '''
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", sys.argv[1])
from edla_jax.simulation import executable_cache as ec

traces = []


class Factors(eqx.Module):
    q: jax.Array
    r: jax.Array
    label: str = eqx.field(static=True)


def factor(a):
    traces.append(1)
    q, r = jnp.linalg.qr(a)  # a LAPACK kernel of XLA:CPU
    return Factors(q, r, "qr")


a = jnp.arange(9.0).reshape(3, 3) + jnp.eye(3)
out = ec.compile_cached(factor, (a,), name="qr")(a)
np.testing.assert_allclose(np.asarray(out.q @ out.r), np.asarray(a), rtol=0, atol=1e-12)
print(len(traces), type(out).__name__, out.label)
if jax.device_count() > 1:
    # A program over every device, the mesh in reverse device order (as a dispersion's
    # batch is sharded), beside the one-device program above.
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.array(jax.devices()[::-1]), ("samples",))
    x = jax.device_put(jnp.arange(4.0 * jax.device_count()), NamedSharding(mesh, PartitionSpec("samples")))

    def double(v):
        traces.append(1)
        return 2.0 * v

    y = ec.compile_cached(double, (x,), name="double")(x)
    np.testing.assert_array_equal(np.asarray(y), 2.0 * np.asarray(x))
    assert y.sharding.is_equivalent_to(x.sharding, 1)
    print(len(traces))
'''


@pytest.mark.parametrize("devices", [1, 2])
def test_a_later_process_loads_the_program_and_its_result_structure_without_tracing(tmp_path, devices):
    """What the command line relies on: a second process runs the kept executable without
    tracing the function, rebuilds the result's structure (an equinox module, whose tree
    definition holds Equinox's absent-field marker) from the file, and runs a program
    calling LAPACK, whose kernels a process sets up only when it lowers such a program
    (without that set-up the second process crashes). With two CPU devices (a dispersion's
    process has one per core) a one-device program loads onto its own device, not onto
    every device (where it would not run and was never kept), and a program sharded over
    both devices loads onto them in its mesh's order."""
    script = tmp_path / "fresh.py"
    script.write_text(_FRESH_PROCESS)
    cache = tmp_path / "cache"

    env = {k: v for k, v in os.environ.items() if k != "EDLA_JAX_KEEP_EXECUTABLES"}
    if devices > 1:
        env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}".strip()

    def run() -> str:
        done = subprocess.run([sys.executable, str(script), str(cache)], capture_output=True, text=True, timeout=300,
                              env=env)
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout.split()

    first, second = (["1", "Factors", "qr", "2"], ["0", "Factors", "qr", "0"]) if devices > 1 else (
        ["1", "Factors", "qr"], ["0", "Factors", "qr"])
    assert run() == first  # traced once, compiled and kept
    assert len(list((cache / "edla_executables").glob("qr-*.bin"))) == 1
    assert len(list((cache / "edla_executables").glob("double-*.bin"))) == (devices > 1)
    assert run() == second  # loaded: no trace


ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def repeated_simulate(tmp_path_factory):
    """``edla-jax simulate`` of the shipped Apollo 10 config run twice in fresh processes
    with the executables kept: the folder, each run's summary and the modules each
    imported (read from ``-X importtime``), and the kept file's modification time after
    the first run and after the second."""
    import json
    import re

    tmp_path = tmp_path_factory.mktemp("repeated_simulate")
    imported: list[set[str]] = []
    env = {k: v for k, v in os.environ.items() if k != "EDLA_JAX_KEEP_EXECUTABLES"}
    env.update(EDLA_JAX_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(ROOT))

    def simulate(out: str) -> dict:
        done = subprocess.run([sys.executable, "-X", "importtime", "-m", "edla_jax", "simulate",
                               str(ROOT / "configs" / "apollo10.toml"),
                               "--no-plots", "--out", str(tmp_path / out)], capture_output=True, text=True,
                              timeout=600, env=env, cwd=tmp_path)
        assert done.returncode == 0, done.stderr[-2000:]
        imported.append(set(re.findall(r"^import time:.*\|\s*(\S+)$", done.stderr, flags=re.MULTILINE)))
        return json.loads((tmp_path / out / "summary.json").read_text())

    first = simulate("first")
    kept = list((tmp_path / "cache" / "edla_executables").glob("simulate-*.bin"))
    stamps = [kept[0].stat().st_mtime_ns] if len(kept) == 1 else []
    second = simulate("second")
    if len(kept) == 1:
        stamps.append(kept[0].stat().st_mtime_ns)
    return tmp_path, (first, second), imported, kept, stamps


def test_a_repeated_simulate_command_loads_its_flight_and_writes_the_same_files(repeated_simulate):
    """The command line end to end: the first ``edla-jax simulate`` keeps its compiled
    flight, the second loads it (the file is read, not rewritten) and writes the same
    trajectory and summary (its wall time aside). The second never imports diffrax (it
    traces nothing), and neither imports the guidance or dispersion layers (the config
    flies open loop); the modules imported are read from ``-X importtime``."""
    tmp_path, summaries, imported, kept, stamps = repeated_simulate
    assert len(kept) == 1
    assert stamps[1] == stamps[0]
    assert all("wall_time_s" in summary for summary in summaries)
    first, second = ({k: v for k, v in summary.items() if k != "wall_time_s"} for summary in summaries)
    assert second == first
    assert (tmp_path / "second" / "trajectory.csv").read_bytes() == (tmp_path / "first" / "trajectory.csv").read_bytes()
    # diffrax's own import runs inside the lazy module's first attribute access, where
    # -X importtime does not see it; its submodules' imports it sees.
    diffrax = [{m for m in modules if m.startswith("diffrax.")} for modules in imported]
    assert diffrax[0] and not diffrax[1]
    assert "edla_jax.simulation.adaptive" in imported[1]
    for modules in imported:
        assert not {"edla_jax.guidance", "edla_jax.dispersion", "edla_jax.optimise"} & modules


def test_apollo10_reproduces_the_results_before_the_library_redesign(repeated_simulate):
    """The shipped Apollo 10 config gives the numbers the code gave before the layers
    were reorganised (tests/data/baseline_results.json): to 1e-9 relative (the adaptive
    solver's path is the same; only the order of a few floating-point operations in the
    peak refinement changed). Checked on the command line's first flight above (the
    command writes what :func:`edla_jax.jobs.run_simulate` returns: the summary, and the
    arrays in ``trajectory.npz``), which spares a flight of its own."""
    import json

    tmp_path, (got, _), _, _, _ = repeated_simulate
    want = json.loads((ROOT / "tests" / "data" / "baseline_results.json").read_text())["simulate_apollo10"]
    arrays = np.load(tmp_path / "first" / "trajectory.npz")
    assert got["status"] == want["status"]
    for key in ("t_final_s", "peak_heat_rate_W_m2", "heat_load_J_m2", "peak_load_factor_g", "peak_dynamic_pressure_Pa",
                "downrange_m"):
        assert got[key] == pytest.approx(want[key], rel=1e-9), key
    for key, value in want["final"].items():  # the state under the trajectory.npz names
        assert arrays[key][-1] == pytest.approx(value, rel=1e-9, abs=1e-9), key
