"""The command line: every shipped config runs; bad configs exit 2 naming the key."""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edla_jax.cli import main
from edla_jax.config import ConfigError, load_config
from edla_jax.io import TRAJECTORY_ARRAY_NAMES
from summary_conventions import check_summary

ROOT = Path(__file__).resolve().parents[2]
ALL_CONFIGS = sorted((ROOT / "configs").glob("*.toml"))


def _is_launch_config(path: Path) -> bool:
    # Launch/staging configs (chapter 3) have their own schema and commands (`ascent`,
    # `staging`); the ascent and staging tests run them.
    import tomllib

    return "stages" in tomllib.loads(path.read_text())


CONFIGS = [p for p in ALL_CONFIGS if not _is_launch_config(p)]
LAUNCH_CONFIGS = [p for p in ALL_CONFIGS if _is_launch_config(p)]
APOLLO = ROOT / "configs" / "apollo10.toml"


def test_every_launch_config_is_exercised_by_the_ascent_tests():
    from edla_jax.config import load_ascent_config

    tested = (ROOT / "tests" / "simulation" / "test_ascent.py").read_text()
    for path in LAUNCH_CONFIGS:
        load_ascent_config(path)  # raises ConfigError if it is not a valid launch config
        assert path.name in tested, f"{path.name} is not run by tests/simulation/test_ascent.py"


# The default suite runs one of each kind of flight: an Apollo entry (whose compiled
# flight apollo10_dispersion shares), an open-loop Shuttle entry and a guided one. The
# others, each a program of its own (10-45 s of tracing and compiling on two cores), run
# under -m slow; their models are tested in tests/models, tests/simulation (flights to the
# ground through parachute phases) and tests/guidance.
_HEAVY_CONFIGS = ("msl_to_ground", "msl_tes_atmosphere", "stardust_to_ground", "stardust", "msl", "msl_guided",
                  "msl_dispersion", "apollo10_target", "apollo10_guided", "apollo_robust", "shuttle_corridor",
                  "shuttle_crossrange", "shuttle_crossrange_heat")


@pytest.mark.parametrize("config", [pytest.param(p, marks=pytest.mark.slow) if p.stem in _HEAVY_CONFIGS else p
                                    for p in CONFIGS], ids=lambda p: p.stem)
def test_every_shipped_config_runs(config, tmp_path):
    out = tmp_path / "out"
    assert main(["simulate", str(config), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    check_summary(summary)
    for key in ("final", "peak_heat_rate_W_m2", "heat_load_J_m2", "peak_load_factor_g",
                "peak_dynamic_pressure_Pa", "t_final_s", "status", "wall_time_s", "config"):
        assert key in summary, key
    # A shipped config must end on its terminal condition, not by running out of time.
    assert summary["status"] in ("altitude_reached", "speed_reached"), summary["status"]
    arrays = np.load(out / "trajectory.npz")
    assert set(TRAJECTORY_ARRAY_NAMES) <= set(arrays.files)
    t = arrays["t_s"]
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(summary["t_final_s"])
    assert arrays["h_m"][-1] == pytest.approx(summary["final"]["altitude_m"])
    for name in TRAJECTORY_ARRAY_NAMES:
        assert np.all(np.isfinite(arrays[name])), name
    for png in ("altitude_speed.png", "time_histories.png", "ground_track.png", "controls.png"):
        assert (out / png).stat().st_size > 1000
    # The same flight for other tools: a tidy table row per point, and the track for maps.
    with open(out / "trajectory.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(t) and float(rows[-1]["t_s"]) == pytest.approx(t[-1])
    track = json.loads((out / "ground_track.geojson").read_text())
    assert track["type"] == "FeatureCollection" and track["features"][0]["properties"]["status"] == summary["status"]
    assert (out / "ground_track.kml").read_text().startswith("<?xml")
    # The resolved config has the defaults filled in.
    assert summary["config"]["simulation"]["rtol"] > 0
    if "guidance" in summary["config"] and summary["config"]["guidance"] is not None:
        _check_guided_simulation(out, summary, arrays)
    if summary["config"].get("phases"):
        # A flight to the ground lands on the terrain in its last phase, every phase flown.
        assert summary["landing"]["altitude_m"] == pytest.approx(summary["config"]["termination"]["altitude_m"], abs=1e-6)
        assert summary["landing"]["longitude_deg"] == summary["final_lon_deg"]
        assert summary["landing"]["speed_mps"] == summary["final"]["speed_mps"]
        assert all(p["reached"] for p in summary["phases"])
        assert not any(c["window_violated"] for c in summary["parachutes"])
        assert arrays["phase"][-1] == len(summary["phases"]) - 1
        assert (out / "descent.png").stat().st_size > 1000


def _check_guided_simulation(out, summary, arrays):
    """A guided simulate: the closed loop lands near its target and writes its history."""
    import csv

    g = summary["guidance"]
    for key in ("miss_m", "miss_downrange_m", "miss_crossrange_m", "reversals", "mean_abs_bank_deg", "cycles"):
        assert key in g, key
    assert g["miss_m"] < 3000.0, g  # the shipped targets are reached within a few km
    assert np.hypot(g["miss_downrange_m"], g["miss_crossrange_m"]) == pytest.approx(g["miss_m"], rel=1e-9)
    assert summary["config"]["guidance"]["target"]["speed_mps"] is not None  # resolved
    with open(out / "guidance_history.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == g["cycles"] == len(arrays["t_s"]) - 1
    assert {"t_s", "command_rad", "bank_rad", "altitude_m", "speed_mps"} <= set(rows[0])
    np.testing.assert_allclose([float(r["t_s"]) for r in rows], arrays["t_s"][:-1])
    np.testing.assert_allclose([float(r["bank_rad"]) for r in rows], arrays["sigma_rad"][:-1])
    # The last entry of trajectory.npz is the end of the flight, where the miss is measured.
    assert arrays["heat_load_J_m2"][-1] == pytest.approx(summary["heat_load_J_m2"])
    assert np.max(arrays["load_factor_g"]) <= summary["peak_load_factor_g"] * (1 + 1e-9)
    assert (out / "bank_command.png").stat().st_size > 1000


def _write(tmp_path, text, name="bad.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _apollo_with(old: str, new: str) -> str:
    text = APOLLO.read_text()
    assert old in text, old
    return text.replace(old, new, 1)


BAD_CONFIGS = {
    # name: (config text, the key the message must name, a word of the expectation)
    "missing key": (_apollo_with("mass_kg = 5498.22\n", ""), "vehicle.mass_kg", "missing"),
    "misspelt key": (_apollo_with("mass_kg = 5498.22", "mas_kg = 5498.22"), "vehicle.mas_kg", "mass_kg"),
    "wrong type": (_apollo_with("mass_kg = 5498.22", 'mass_kg = "heavy"'), "vehicle.mass_kg", "number"),
    "number as a string": (_apollo_with("mass_kg = 5498.22", 'mass_kg = "5498.22"'), "vehicle.mass_kg", "number"),
    "end above the start": (
        _apollo_with("altitude_m = 5683.0", "altitude_m = 200000.0"), "termination.altitude_m", "below the initial",
    ),
    "thrust in free flight": (
        _apollo_with('model = "rotating"', 'model = "free_flight"') + "\n[vehicle.propulsion]\nthrust_N = 1000.0\n",
        "dynamics.model", "no thrust",
    ),
    "save grid too fine": (_apollo_with("save_dt_s = 1.0", "save_dt_s = 1e-6"), "simulation.save_dt_s", "at most"),
    "negative mass": (_apollo_with("mass_kg = 5498.22", "mass_kg = -5498.22"), "vehicle.mass_kg", "> 0"),
    "unknown model": (_apollo_with('model = "ussa1976"', 'model = "ussa1962"'), "atmosphere.model", "ussa1976"),
    "unknown dynamics": (_apollo_with('model = "rotating"', 'model = "spinning"'), "dynamics.model", "rotating"),
    "lower above upper": (
        _apollo_with("lower = -180.0\nupper = 180.0", "lower = 10.0\nupper = -10.0"),
        "controls.bank_deg.lower", "lower <= upper",
    ),
    "bad table shape": (
        (ROOT / "configs" / "stardust.toml").read_text().replace("1.4959, 1.464]]", "1.4959]]"),
        "vehicle.aero.drag", "columns",
    ),
    # TOML spells nan and inf; no config key means either.
    "nan scalar": (_apollo_with("mass_kg = 5498.22", "mass_kg = nan"), "vehicle.mass_kg", "finite"),
    "inf scalar with only a lower bound": (
        _apollo_with("mass_kg = 5498.22", "mass_kg = inf"), "vehicle.mass_kg", "finite",
    ),
    "nan in a list": (_apollo_with("values = [55.0, 65.0", "values = [nan, 65.0"), "controls.bank_deg.values.0", "finite"),
    # Resource bounds (docs/config.md): refused up front, not run out of time or int64.
    "step budget beyond its bound": (
        _apollo_with("save_dt_s = 1.0", "save_dt_s = 1.0\nmax_steps = 100000000000000000000"),
        "simulation.max_steps", "<= 10000000",
    ),
    "newline in a key": (_apollo_with("[vehicle]", '[vehicle]\n"mass\\nkg" = 1.0'), "vehicle.mass\\nkg", "unknown"),
}


@pytest.mark.parametrize("case", sorted(BAD_CONFIGS))
def test_bad_config_exits_2_naming_the_key(case, tmp_path, capsys):
    text, key, expected = BAD_CONFIGS[case]
    path = _write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(path) in err and key in err and expected in err, err
    assert not out.exists()  # no partial results
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


SMALL_DISPERSION = ROOT / "tests" / "data" / "dispersion_small.toml"
BAD_DISPERSIONS = {
    # name: (edit of the small dispersion config, extra arguments, the key, a word of the message)
    "samples beyond int64": (("samples = 64", "samples = 100000000000000000000"), [], "dispersion.samples", "<="),
    "samples override beyond its bound": ((None, None), ["--samples", str(10**20)], "dispersion.samples", "1 ..."),
    "batch beyond its bound": (("batch_size = 32", "batch_size = 100000000000"), [], "dispersion.batch_size", "<="),
    "seed beyond 32 bits": (("seed = 7", "seed = 99999999999"), [], "dispersion.seed", "<="),
    "RK4 step too fine for the flight": (
        ('integrator = "diffrax"', 'integrator = "rk4"\nrk4_dt_s = 1e-6'), [], "dispersion.rk4_dt_s", "RK4 steps",
    ),
    # Memory estimates (half the machine's memory): 10^9 sample rows of ~800 B need
    # ~800 GB; 10^7 adaptive flights of 151 saved points (192 B each) ~290 GB.
    "sample rows beyond memory": (("samples = 64", "samples = 1000000000"), [], "dispersion.samples", "fit in memory"),
    "adaptive batch override beyond memory": ((None, None), ["--batch-size", "10000000"], "dispersion.batch_size",
                                              "fit in memory"),
}


@pytest.mark.parametrize("case", sorted(BAD_DISPERSIONS))
def test_dispersion_resource_bounds_exit_2_before_any_work(case, tmp_path, capsys):
    (old, new), extra, key, expected = BAD_DISPERSIONS[case]
    text = SMALL_DISPERSION.read_text()
    if old is not None:
        assert old in text
        text = text.replace(old, new, 1)
    path = _write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["dispersion", str(path), "--out", str(out), "--no-plots", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and key in err and expected in err, err
    assert not out.exists()


def test_not_toml_exits_2(tmp_path, capsys):
    path = _write(tmp_path, "this is [not toml\n", "notes.toml")
    assert main(["simulate", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "not valid TOML" in err
    assert not (tmp_path / "out").exists()


MALFORMED_FILES = {
    # name: (file bytes, a word of the expectation)
    "empty": (b"", "empty"),
    "blank": (b"  \n\n", "empty"),
    "not UTF-8": (b"\xff\xfe[vehicle]\n", "UTF-8"),
    "duplicate table": (APOLLO.read_bytes() + b"\n[vehicle]\nmass_kg = 1.0\n", "not valid TOML"),
    "deep array": (APOLLO.read_bytes() + b"\nx = " + b"[" * 500 + b"1" + b"]" * 500 + b"\n", "nested"),
    "deep inline table": (b"a = " + b"{b = " * 300 + b"1" + b"}" * 300 + b"\n", "nested"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED_FILES))
def test_malformed_file_exits_2_in_one_line(case, tmp_path, capsys):
    data, expected = MALFORMED_FILES[case]
    path = tmp_path / "bad.toml"
    path.write_bytes(data)
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and expected in err, err
    assert not out.exists()


def _out_is_a_file(tmp_path):
    (tmp_path / "taken").write_text("a file of the user's")
    return tmp_path / "taken"


def _out_inside_a_file(tmp_path):
    (tmp_path / "taken").write_text("a file of the user's")
    return tmp_path / "taken" / "out"


BAD_OUTS = {
    # name: (the --out argument made in tmp_path, a word of the message)
    "an existing file": (_out_is_a_file, "is not a folder"),
    "a folder inside a file": (_out_inside_a_file, "is a file"),
    "an empty string": (lambda tmp_path: "", "empty string"),
}


@pytest.mark.parametrize("case", sorted(BAD_OUTS))
def test_unusable_out_exits_2_before_any_work(case, tmp_path, capsys, monkeypatch):
    make, expected = BAD_OUTS[case]
    out = make(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    # A config that would fail late: the folder must be refused before it is read.
    assert main(["simulate", str(tmp_path / "not-read.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and expected in err, err
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before  # nothing touched


def test_out_in_a_folder_without_write_permission_is_refused(tmp_path, monkeypatch):
    # Root may write anywhere, so the permission is the answer of os.access, as the check asks it.
    from edla_jax.io import OutputFolderError, check_output_folder

    locked = (tmp_path / "locked").resolve()
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p) == locked else real_access(p, mode))
    with pytest.raises(OutputFolderError, match="cannot write in"):
        check_output_folder(locked / "a" / "b")
    assert check_output_folder(tmp_path / "free") == (tmp_path / "free").resolve()


def test_missing_file_exits_2(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "out")]) == 2
    assert "nope.toml" in capsys.readouterr().err


def test_config_error_message_is_one_line():
    with pytest.raises(ConfigError) as info:
        load_config(ROOT / "configs" / "does-not-exist.toml")
    assert "\n" not in str(info.value)


def test_console_script_runs_without_traceback(tmp_path):
    """The installed entry point: a bad config gives exit 2 and no traceback."""
    exe = shutil.which("edla-jax")
    cmd = [exe] if exe else [sys.executable, "-m", "edla_jax"]
    path = _write(tmp_path, _apollo_with("mass_kg = 5498.22", "mass_kg = -1.0"))
    proc = subprocess.run([*cmd, "simulate", str(path), "--out", str(tmp_path / "out")], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "vehicle.mass_kg" in proc.stderr


def test_console_dispersion_uses_one_cpu_device_per_core(tmp_path):
    """`edla-jax dispersion` started from the console, with no XLA_FLAGS of the user's,
    shards over one CPU device per core (XLA's default is one device, run on one core)."""
    import os

    exe = shutil.which("edla-jax")
    if exe is None:
        pytest.skip("the console script is not installed")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["EDLA_JAX_CACHE_DIR"] = "off"
    out = tmp_path / "out"
    config = ROOT / "tests" / "data" / "dispersion_small.toml"
    proc = subprocess.run(
        [exe, "dispersion", str(config), "--samples", "8", "--batch-size", "8", "--no-plots", "--out", str(out)],
        capture_output=True, text=True, timeout=600, env=env,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["platform"] != "cpu" or summary["devices"] == len(os.sched_getaffinity(0))


def test_design_skeleton_config_loads():
    """The contract keys of the design document's config skeleton all load (other
    programs write them), including the tables the later commands read."""
    cfg = load_config(Path(__file__).resolve().parents[1] / "data" / "design_skeleton.toml")
    from edla_jax.config import build_problem

    problem = build_problem(cfg)
    assert float(problem.initial_state[0]) == 121900.0
    assert cfg.dispersion["vary"]["vehicle.mass_kg"]["distribution"] == "uniform"
    assert cfg.stages[0]["structural_ratio"] == 0.1
