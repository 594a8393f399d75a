import jax

jax.config.update("jax_enable_x64", True)

import csv
import json
import math
import os
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.io import (
    STATE_COLUMNS,
    TABLE_COLUMNS,
    TRAJECTORY_ARRAY_NAMES,
    ResultWriter,
    to_jsonable,
    trajectory_table,
    trajectory_arrays,
    trajectory_summary,
)

STATUS_NAMES = ("altitude_reached", "speed_reached", "max_time", "skip_out", "non_finite", "solver_failure")
N_GRID = 11
N_VALID = 7
T_FINAL = 6.5
RADIUS_M = 6.371e6


def _profile(t):
    """Every saved quantity as a distinct smooth function of time, so a wrong index or
    a stale grid point shows up as a wrong value."""
    t = np.asarray(t, dtype=float)
    return {
        "t_s": t,
        "h_m": 120e3 - 10e3 * t,
        "lon_rad": 0.1 + 0.01 * t,
        "lat_rad": -0.2 + 0.005 * t,
        "v_mps": 7000.0 - 300.0 * t,
        "gamma_rad": -0.1 - 0.01 * t,
        "psi_rad": 1.2 + 0.001 * t,
        "m_kg": 5000.0 - t,
        "heat_load_J_m2": 1e5 * t**2,
        "alpha_rad": 0.3 + 0.002 * t,
        "sigma_rad": 0.5 + 0.01 * t,
        "heat_rate_W_m2": 1e5 * (1.0 + t),
        "dynamic_pressure_Pa": 1e3 * (1.0 + t),
        "load_factor_g": 0.5 * t,
        "mach": (7000.0 - 300.0 * t) / 300.0,
    }


def make_trajectory(t_final=T_FINAL, n_valid=N_VALID, status=0):
    """A hand-built Trajectory laid out as simulate() lays it out: a uniform grid, the
    points past the end marked invalid and filled with the final state."""
    from edla_jax.simulation import Trajectory
    from edla_jax.simulation import FlightCondition

    grid = np.arange(N_GRID, dtype=float)
    valid = np.arange(N_GRID) < n_valid
    on_grid = _profile(grid)
    final = _profile(np.asarray(t_final))
    values = {k: np.where(valid, on_grid[k], final[k]) for k in on_grid}

    def condition(v):
        return FlightCondition(
            airspeed_mps=jnp.asarray(v["v_mps"]),
            alpha_rad=jnp.asarray(v["alpha_rad"]),
            sigma_rad=jnp.asarray(v["sigma_rad"]),
            density_kg_m3=jnp.asarray(1e-3 * np.ones_like(v["t_s"])),
            mach=jnp.asarray(v["mach"]),
            lift_N=jnp.asarray(np.ones_like(v["t_s"])),
            drag_N=jnp.asarray(np.ones_like(v["t_s"])),
            dynamic_pressure_Pa=jnp.asarray(v["dynamic_pressure_Pa"]),
            heat_rate_W_m2=jnp.asarray(v["heat_rate_W_m2"]),
            load_factor_g=jnp.asarray(v["load_factor_g"]),
        )

    state = np.stack([values[k] for k in STATE_COLUMNS], axis=1)
    final_state = np.array([final[k] for k in STATE_COLUMNS])
    return Trajectory(
        t_s=jnp.asarray(grid),
        state=jnp.asarray(state),
        valid=jnp.asarray(valid),
        condition=condition(values),
        t_final_s=jnp.asarray(t_final),
        final_state=jnp.asarray(final_state),
        final_condition=condition(final),
        status=jnp.asarray(status, dtype=jnp.int32),
        num_steps=jnp.asarray(42, dtype=jnp.int32),
        peak_heat_rate_W_m2=jnp.asarray(float(final["heat_rate_W_m2"])),
        peak_heat_rate_time_s=jnp.asarray(t_final),
        peak_load_factor_g=jnp.asarray(float(final["load_factor_g"])),
        peak_load_factor_time_s=jnp.asarray(t_final),
        peak_dynamic_pressure_Pa=jnp.asarray(float(final["dynamic_pressure_Pa"])),
        peak_dynamic_pressure_time_s=jnp.asarray(t_final),
        heat_load_J_m2=jnp.asarray(float(final["heat_load_J_m2"])),
    )


# --- trajectory_arrays --------------------------------------------------------------


def test_arrays_are_valid_points_then_exact_final_state():
    arrays = trajectory_arrays(make_trajectory())
    assert tuple(arrays) == TRAJECTORY_ARRAY_NAMES
    expected = _profile(np.array([0, 1, 2, 3, 4, 5, 6, T_FINAL], dtype=float))
    for name in TRAJECTORY_ARRAY_NAMES:
        assert arrays[name].shape == (N_VALID + 1,), name
        assert arrays[name].dtype == np.float64, name
        np.testing.assert_allclose(arrays[name], expected[name], rtol=1e-14, err_msg=name)
    assert arrays["t_s"][-1] == T_FINAL
    assert np.all(np.diff(arrays["t_s"]) > 0)


@pytest.mark.parametrize("t_final", [6.0, 6.0 + 1e-12, 6.0 - 1e-12])
def test_no_duplicate_when_the_end_is_on_the_grid(t_final):
    arrays = trajectory_arrays(make_trajectory(t_final=t_final))
    assert arrays["t_s"].shape == (N_VALID,)
    np.testing.assert_allclose(arrays["t_s"], [0, 1, 2, 3, 4, 5, t_final], rtol=0, atol=0)
    final = _profile(np.asarray(t_final))
    for name in TRAJECTORY_ARRAY_NAMES:
        assert arrays[name][-1] == pytest.approx(float(final[name]), rel=1e-14), name


def test_arrays_reject_a_batched_trajectory():
    traj = make_trajectory()
    batched = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), traj)
    with pytest.raises(ValueError, match="one trajectory"):
        trajectory_arrays(batched)


# --- trajectory_summary -------------------------------------------------------------

REQUIRED_SUMMARY_KEYS = {
    "final",
    "peak_heat_rate_W_m2",
    "heat_load_J_m2",
    "peak_load_factor_g",
    "peak_dynamic_pressure_Pa",
    "t_final_s",
    "status",
    "status_code",
    "num_steps",
    "final_lat_deg",
    "final_lon_deg",
    "downrange_m",
}


def test_summary_keys_values_and_json():
    summary = trajectory_summary(make_trajectory(status=3), STATUS_NAMES, radius_m=RADIUS_M)
    assert REQUIRED_SUMMARY_KEYS <= set(summary)
    # The end in the trajectory.csv names and units (degrees, wrapped), not the state's radians.
    assert tuple(summary["final"]) == tuple(name for name, _, _ in TABLE_COLUMNS)
    final = _profile(np.asarray(T_FINAL))
    header, rows = trajectory_table({name: np.atleast_1d(value) for name, value in final.items()})
    for name, value in zip(header, rows[-1]):
        assert type(summary["final"][name]) is float
        assert summary["final"][name] == pytest.approx(float(value), rel=1e-14), name
    assert summary["status"] == "skip_out" and summary["status_code"] == 3
    assert type(summary["status_code"]) is int and type(summary["num_steps"]) is int
    assert summary["num_steps"] == 42
    assert summary["t_final_s"] == T_FINAL
    assert summary["heat_load_J_m2"] == pytest.approx(1e5 * T_FINAL**2)
    assert summary["peak_heat_rate_W_m2"] == pytest.approx(1e5 * (1 + T_FINAL))
    assert summary["final_lat_deg"] == pytest.approx(math.degrees(-0.2 + 0.005 * T_FINAL))
    assert summary["final_lon_deg"] == pytest.approx(math.degrees(0.1 + 0.01 * T_FINAL))
    assert summary["nonfinite"] is None  # every saved quantity finite
    for key, value in summary.items():
        if key not in ("final", "nonfinite"):
            assert type(value) in (float, int, str), key
    # Strict JSON: the standard library round-trips it without NaN/Infinity tokens.
    assert json.loads(json.dumps(summary, allow_nan=False)) == summary


def test_downrange_is_the_great_circle_distance():
    summary = trajectory_summary(make_trajectory(), STATUS_NAMES, radius_m=RADIUS_M)
    lon0, lat0 = 0.1, -0.2
    lon1, lat1 = 0.1 + 0.01 * T_FINAL, -0.2 + 0.005 * T_FINAL
    # Spherical law of cosines: fine at this range, and independent of the haversine.
    angle = math.acos(
        math.sin(lat0) * math.sin(lat1) + math.cos(lat0) * math.cos(lat1) * math.cos(lon1 - lon0)
    )
    assert summary["downrange_m"] == pytest.approx(RADIUS_M * angle, rel=1e-9)
    assert summary["downrange_deg"] == pytest.approx(math.degrees(angle), rel=1e-9)
    # Without a radius there is no distance, only the angle.
    assert "downrange_m" not in trajectory_summary(make_trajectory(), STATUS_NAMES)


def test_summary_degrees_are_wrapped():
    traj = make_trajectory()
    final_state = traj.final_state.at[1].set(math.radians(190.0)).at[5].set(math.radians(-30.0))
    traj = eqx.tree_at(lambda t: t.final_state, traj, final_state)
    summary = trajectory_summary(traj, STATUS_NAMES)
    assert summary["final_lon_deg"] == pytest.approx(-170.0)
    assert summary["final_heading_deg"] == pytest.approx(330.0)
    assert summary["final"]["longitude_deg"] == pytest.approx(-170.0)
    assert summary["final"]["heading_deg"] == pytest.approx(330.0)
    assert not any(key.endswith("_rad") for key in (*summary, *summary["final"]))


def test_summary_unknown_status_and_default_names():
    assert trajectory_summary(make_trajectory(status=17), STATUS_NAMES)["status"] == "unknown_17"
    from edla_jax.simulation import STATUS_NAMES as names

    assert trajectory_summary(make_trajectory(status=1))["status"] == names[1]


def test_to_jsonable_conversions():
    obj = {
        "a": jnp.asarray(1.5),
        "b": np.float32(2.5),
        "c": np.arange(3),
        "d": jnp.ones((2, 2)),
        "e": (np.int64(4), np.bool_(True)),
        "f": float("nan"),
        "g": [float("inf"), -np.inf],
        3: "int key",
    }
    out = to_jsonable(obj)
    assert out == {
        "a": 1.5,
        "b": 2.5,
        "c": [0, 1, 2],
        "d": [[1.0, 1.0], [1.0, 1.0]],
        "e": [4, True],
        "f": None,
        "g": [None, None],
        "3": "int key",
    }
    json.dumps(out, allow_nan=False)
    with pytest.raises(TypeError):
        to_jsonable({"x": object()})


def test_keys_are_written_as_json_writes_them_whether_or_not_values_need_converting():
    """The writer sends plain data straight to JSON's encoder and converts the rest first:
    a mapping's keys must come out the same either way."""
    keys = {True: 1, False: 2, None: 3, 1.5: 4, 7: 5, "s": 6}
    assert to_jsonable(keys) == json.loads(json.dumps(keys))
    assert to_jsonable({True: np.float64(1.0)}) == {"true": 1.0}


# --- ResultWriter -------------------------------------------------------------------


def _write_everything(w, arrays, summary):
    w.write_npz("trajectory.npz", arrays)
    w.write_json("summary.json", summary)
    w.write_csv("history.csv", ["iteration", "objective"], [(0, np.float64(1.5)), (1, jnp.asarray(0.25))])
    w.write_text("notes.txt", "hello\n")
    with open(w.path("figure.png"), "wb") as f:
        f.write(b"\x89PNG fake")


def _leftovers(parent, name="out"):
    """Hidden entries beside the folder other than its manifest (the temporary folders)."""
    return [p for p in os.listdir(parent) if p.startswith(f".{name}.") and p != f".{name}.files.json"]


def test_writer_success_writes_all_files(tmp_path):
    traj = make_trajectory()
    arrays = trajectory_arrays(traj)
    summary = trajectory_summary(traj, STATUS_NAMES, radius_m=RADIUS_M)
    out = tmp_path / "out"
    with ResultWriter(out) as w:
        _write_everything(w, arrays, summary)
        assert not out.exists()  # nothing visible until the block succeeds
    assert sorted(os.listdir(out)) == ["figure.png", "history.csv", "notes.txt", "summary.json", "trajectory.npz"]
    assert _leftovers(tmp_path) == []
    with np.load(out / "trajectory.npz") as data:
        assert set(data.files) == set(TRAJECTORY_ARRAY_NAMES)
        for name in TRAJECTORY_ARRAY_NAMES:
            np.testing.assert_array_equal(data[name], arrays[name])
    text = (out / "summary.json").read_text()
    assert json.loads(text) == summary
    assert text.startswith('{\n  "')  # indented
    with open(out / "history.csv", newline="") as f:
        assert list(csv.reader(f)) == [["iteration", "objective"], ["0", "1.5"], ["1", "0.25"]]
    assert (out / "notes.txt").read_text() == "hello\n"
    # The new folder has ordinary permissions, not the private ones of a temp dir.
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == (0o777 & ~umask)


def test_writer_into_existing_folder_replaces_only_its_files(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("old")
    (out / "keep.txt").write_text("keep")
    with ResultWriter(out) as w:
        w.write_json("summary.json", {"x": 1})
        w.write_text("sub/deeper.txt", "deep")
        assert (out / "summary.json").read_text() == "old"
    assert json.loads((out / "summary.json").read_text()) == {"x": 1}
    assert (out / "keep.txt").read_text() == "keep"
    assert (out / "sub" / "deeper.txt").read_text() == "deep"
    assert _leftovers(tmp_path) == []


def test_a_second_run_into_the_folder_leaves_none_of_the_first_runs_other_files(tmp_path):
    """The first run's figures and subfolder files are gone after a second run that does
    not write them (no apollo10 figures beside an msl summary); the user's own file and a
    checkpoint written into the folder by the job itself (neither listed) stay."""
    out = tmp_path / "out"
    with ResultWriter(out) as w:
        w.write_json("summary.json", {"run": 1})
        w.write_text("figure_a.png", "a")
        w.write_text("sub/only_first.txt", "1")
        w.write_text("both.txt", "1")
    assert json.loads((tmp_path / ".out.files.json").read_text())["files"] == [
        "summary.json", "figure_a.png", "sub/only_first.txt", "both.txt"]
    (out / "notes_of_mine.txt").write_text("mine")
    (out / "checkpoint.ckpt").write_bytes(b"resume")
    with ResultWriter(out) as w:
        w.write_json("summary.json", {"run": 2})
        w.write_text("both.txt", "2")
        w.write_text("figure_b.png", "b")
    assert sorted(os.listdir(out)) == ["both.txt", "checkpoint.ckpt", "figure_b.png", "notes_of_mine.txt", "summary.json"]
    assert (out / "both.txt").read_text() == "2" and json.loads((out / "summary.json").read_text()) == {"run": 2}
    assert _leftovers(tmp_path) == []
    # A failed third run changes nothing, the manifest included.
    manifest = (tmp_path / ".out.files.json").read_bytes()
    with pytest.raises(RuntimeError):
        with ResultWriter(out) as w:
            w.write_text("summary.json", "never")
            raise RuntimeError
    assert (tmp_path / ".out.files.json").read_bytes() == manifest
    assert sorted(os.listdir(out)) == ["both.txt", "checkpoint.ckpt", "figure_b.png", "notes_of_mine.txt", "summary.json"]


def test_a_tampered_manifest_removes_nothing_outside_the_folder(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "precious.txt").write_text("keep")
    (tmp_path / ".out.files.json").write_text(json.dumps({"files": ["../precious.txt", str(tmp_path / "precious.txt")]}))
    with ResultWriter(out) as w:
        w.write_text("a.txt", "a")
    assert (tmp_path / "precious.txt").read_text() == "keep"
    (tmp_path / ".out.files.json").write_text("not json")
    with ResultWriter(out) as w:
        w.write_text("b.txt", "b")
    assert sorted(os.listdir(out)) == ["a.txt", "b.txt"]  # an unreadable list: nothing taken away


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_writer_failure_leaves_no_files(tmp_path, error):
    traj = make_trajectory()
    out = tmp_path / "out"
    with pytest.raises(error):
        with ResultWriter(out) as w:
            _write_everything(w, trajectory_arrays(traj), trajectory_summary(traj, STATUS_NAMES))
            raise error("stopped part-way")
    assert not out.exists()
    assert os.listdir(tmp_path) == []


def test_writer_failure_removes_the_folders_it_made(tmp_path):
    with pytest.raises(RuntimeError):
        with ResultWriter(tmp_path / "a" / "b" / "out") as w:
            w.write_text("x.txt", "x")
            raise RuntimeError
    assert os.listdir(tmp_path) == []
    with ResultWriter(tmp_path / "a" / "b" / "out") as w:
        w.write_text("x.txt", "x")
    assert (tmp_path / "a" / "b" / "out" / "x.txt").read_text() == "x"


def test_writer_failure_keeps_the_previous_results(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("previous run")
    with pytest.raises(ValueError):
        with ResultWriter(out) as w:
            w.write_json("summary.json", {"new": True})
            w.write_text("extra.txt", "x")
            raise ValueError("bad input")
    assert os.listdir(out) == ["summary.json"]
    assert (out / "summary.json").read_text() == "previous run"
    assert _leftovers(tmp_path) == []


def test_writer_clears_folders_of_dead_runs(tmp_path):
    stale = tmp_path / ".out.partial-999999999-deadbeef"
    stale.mkdir()
    (stale / "summary.json").write_text("half")
    mine = tmp_path / f".out.partial-{os.getpid()}-cafe0000"  # a live process: left alone
    mine.mkdir()
    with ResultWriter(tmp_path / "out") as w:
        w.write_text("a.txt", "a")
    assert not stale.exists()
    assert mine.exists()


def test_writer_rejects_bad_names_and_use_outside_with(tmp_path):
    w = ResultWriter(tmp_path / "out")
    with pytest.raises(RuntimeError):
        w.path("a.txt")
    with pytest.raises(ValueError):
        with w:
            w.path("../escape.txt")
    with pytest.raises(ValueError):
        with w:
            w.path(str(tmp_path / "absolute.txt"))
    assert os.listdir(tmp_path) == []


def test_npz_keeps_the_given_name(tmp_path):
    with ResultWriter(tmp_path / "out") as w:
        w.write_npz("samples.data", {"x": jnp.arange(3.0)})
    with np.load(tmp_path / "out" / "samples.data") as data:
        np.testing.assert_array_equal(data["x"], [0.0, 1.0, 2.0])


def test_arrays_from_a_simulated_trajectory():
    """The real simulate(): the last entry is the state at the event, on the threshold."""
    from edla_jax.models.aero import ConstantAero
    from edla_jax.models.atmosphere import Exponential
    from edla_jax.simulation.controls import constant_controls
    from edla_jax.models.heating import SuttonGraves
    from edla_jax.models.planet import planet_preset
    from edla_jax.simulation import EntryProblem, SolverSettings, Termination, simulate
    from edla_jax.models.vehicle import Vehicle

    problem = EntryProblem(
        planet=planet_preset("earth"),
        atmosphere=Exponential(1.225, 7200.0),
        vehicle=Vehicle(5000.0, 12.0, ConstantAero(0.4, 1.2), SuttonGraves(nose_radius_m=4.0)),
        controls=constant_controls(0.0, 0.0),
        initial_state=jnp.array([120e3, 0.0, 0.0, 7500.0, math.radians(-5.0), math.radians(90.0), 5000.0]),
        termination=Termination(altitude_m=60e3, max_time_s=400.0),
        settings=SolverSettings(rtol=1e-7, atol=1e-7, save_dt_s=2.0),
    )
    traj = eqx.filter_jit(simulate)(problem)
    arrays = trajectory_arrays(traj)
    summary = trajectory_summary(traj, radius_m=float(problem.planet.radius_m))
    assert summary["status"] == "altitude_reached"
    assert arrays["t_s"][-1] == pytest.approx(float(traj.t_final_s))
    assert arrays["h_m"][-1] == pytest.approx(60e3, abs=1e-3)
    assert np.all(np.diff(arrays["t_s"]) > 0)
    assert np.all(np.isfinite(np.stack(list(arrays.values()))))
    n_grid = int(np.floor(float(traj.t_final_s) / 2.0 - 1e-9)) + 1
    assert arrays["t_s"].shape == (n_grid + 1,)
    assert summary["downrange_m"] > 0
    json.dumps(summary, allow_nan=False)


def test_ctrl_c_during_the_final_move_is_held_until_all_files_are_in_place(tmp_path, monkeypatch):
    import signal

    out = tmp_path / "out"
    out.mkdir()  # an existing folder: files are moved one by one
    real_replace = os.replace
    calls = []

    def replace_and_interrupt(src, dst):
        if not calls:
            os.kill(os.getpid(), signal.SIGINT)
        if Path(dst).parent == out:  # the results (then the manifest beside the folder)
            calls.append(dst)
        real_replace(src, dst)

    handler = signal.getsignal(signal.SIGINT)
    monkeypatch.setattr(os, "replace", replace_and_interrupt)
    with pytest.raises(KeyboardInterrupt):
        with ResultWriter(out) as w:
            for name in ("a.txt", "b.txt", "c.txt"):
                w.write_text(name, name)
    assert len(calls) == 3
    assert sorted(os.listdir(out)) == ["a.txt", "b.txt", "c.txt"]
    assert _leftovers(tmp_path) == []
    assert signal.getsignal(signal.SIGINT) is handler  # restored


def test_compact_json_is_the_same_document_without_whitespace(tmp_path):
    doc = {"type": "FeatureCollection", "features": [{"coordinates": [[1.5, -2.25], [np.float64(3.0), 4]],
                                                      "nan": float("nan")}]}
    with ResultWriter(tmp_path / "out") as w:
        w.write_json("indented.json", doc)
        w.write_json("compact.json", doc, compact=True)
    indented = (tmp_path / "out" / "indented.json").read_text()
    compact = (tmp_path / "out" / "compact.json").read_text()
    assert json.loads(compact) == json.loads(indented)
    assert compact.endswith("\n") and not any(c in compact.rstrip("\n") for c in " \n")
    assert len(compact) < len(indented) / 2
