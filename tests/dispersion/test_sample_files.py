"""What ``edla-jax dispersion`` writes (samples, summary, footprint, figures), a dispersion's
samples and a trajectory in every file format read back as written (values, units, row
counts), and a sample taken from ``samples`` re-flies to its landing point."""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import json
from pathlib import Path

import numpy as np
import pytest

from edla_jax import cli
from edla_jax.config import load_config, parse_config, read_toml
from edla_jax.dispersion import OUTCOME_NAMES
from edla_jax.io import read_netcdf, read_parquet, trajectory_table, unit_of
from edla_jax.jobs import nominal_landing_deg, refly_sample, sample_problem
from edla_jax.jobs.samples import EXACT_OUTCOMES, PROFILE_AXES
from edla_jax.models import EARTH, great_circle_angle_rad

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "tests" / "data" / "dispersion_small.toml"
SAMPLES = 300


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One dispersion command, with its figures and every table format, that the tests of
    its files share: the nominal flight it marks on the footprint figure is the flight of
    ``edla-jax simulate`` on the same problem, so the trajectory test below takes it compiled.
    The batch of 1000 (one padded batch) is that of tests/dispersion/test_dispersion_run.py's
    runs: the same compiled program."""
    folder = tmp_path_factory.mktemp("samples")
    config = folder / "small.toml"
    config.write_text(SMALL.read_text().replace('integrator = "diffrax"', 'integrator = "rk4"\nrk4_dt_s = 4.0'))
    out = folder / "out"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert cli.main(["dispersion", str(config), "--samples", str(SAMPLES), "--batch-size", "1000",
                         "--format", "parquet", "--format", "netcdf", "--out", str(out)]) == 0
    return config, out, json.loads((out / "summary.json").read_text()), printed.getvalue()


def _csv_columns(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], dict(zip(rows[0], (np.asarray(c) for c in zip(*rows[1:])))), len(rows) - 1


def test_cli_writes_samples_summary_and_plots(run):
    config, out, summary, printed = run
    assert f"{SAMPLES} samples" in printed
    names = sorted(p.name for p in out.iterdir())
    assert names == ["convergence.png", "envelope.png", "footprint.geojson", "footprint.kml", "footprint.png", "inputs.png",
                     "load_histograms.png", "samples.csv", "samples.nc", "samples.npz", "samples.parquet", "summary.json"]
    # The footprint for map tools: every successful landing, the ellipse and its centre.
    landings, ellipse, centre = json.loads((out / "footprint.geojson").read_text())["features"]
    assert landings["geometry"]["type"] == "MultiPoint" and landings["properties"]["count"] == summary["successful"]
    ring = np.asarray(ellipse["geometry"]["coordinates"][0])
    assert ellipse["geometry"]["type"] == "Polygon" and np.array_equal(ring[0], ring[-1])
    assert ellipse["properties"]["semi_major_m"] == pytest.approx(summary["footprint"]["semi_major_m"])
    assert centre["geometry"]["coordinates"] == pytest.approx(
        [summary["footprint"]["centre_lon_deg"], summary["footprint"]["centre_lat_deg"]], abs=0.05)
    assert (out / "footprint.kml").read_text().startswith("<?xml")
    # The nominal landing the footprint figure marks (the undispersed adaptive flight,
    # traced once already by the command) lies inside the samples' 3-sigma ellipse's
    # circumscribed circle: the dispersions are centred on the nominal inputs, so a
    # nominal flown with other controls, units or frame would land hundreds of km away.
    lat, lon = nominal_landing_deg(parse_config(read_toml(config), source=str(config)))
    fp = summary["footprint"]
    angle = great_circle_angle_rad(*np.radians([lat, lon, fp["centre_lat_deg"], fp["centre_lon_deg"]]))
    offset_m = float(angle) * float(EARTH.radius_m)
    assert offset_m <= fp["semi_major_m"], (offset_m, fp["semi_major_m"])
    for key in ("statistics", "exceedance", "footprint", "failures", "status_codes", "samples_per_second", "config"):
        assert key in summary
    for name in OUTCOME_NAMES:  # the summary gives the angles in degrees
        name = name[: -len("_rad")] + "_deg" if name.endswith("_rad") else name
        assert set(summary["statistics"][name]["percentiles"]) == {"0.13", "1", "50", "99", "99.87"}
    with np.load(out / "samples.npz") as s:
        for key in ("initial.flight_path_deg", "vehicle.mass_kg", "final_h_m", "final_lon_rad", "final_lat_rad",
                    "final_v_mps", "final_gamma_rad", "final_psi_rad", "peak_heat_rate_W_m2", "heat_load_J_m2",
                    "peak_load_factor_g", "peak_dynamic_pressure_Pa", "t_final_s", "status", "downrange_m", "crossrange_m"):
            assert s[key].shape[0] == SAMPLES, key
        assert s["status"].dtype == np.int32
        assert s["atmosphere.log_density_nodes"].shape[0] == SAMPLES


def test_samples_npz_is_compact_one_row_per_sample(run):
    _, out, summary, _ = run
    with np.load(out / "samples.npz") as s:
        arrays = {k: s[k] for k in s.files}
    assert all(v.shape[0] == SAMPLES for v in arrays.values())  # no axis arrays among the rows
    inputs = set(summary["inputs"])
    assert inputs == {"initial.flight_path_deg", "initial.speed_mps", "vehicle.mass_kg", "vehicle.aero.drag_coefficient",
                      "vehicle.aero.lift_coefficient", "controls.bank_deg.values[1]"}
    for name, values in arrays.items():
        if name in inputs or name in EXACT_OUTCOMES:
            assert values.dtype == np.float64, name
        elif values.dtype.kind == "f":
            assert values.dtype == np.float32, name
    assert arrays["status"].dtype == np.int32 and arrays["success"].dtype == bool
    np.testing.assert_array_equal(arrays["sample_index"], np.arange(SAMPLES))
    assert arrays["atmosphere.log_density_nodes"].ndim == 2 and arrays["envelope_altitude_m"].ndim == 2
    # The profiles' axes are in the summary instead.
    axes = summary["sample_axes"]
    assert len(axes["atmosphere.log_density_altitudes_m"]) == arrays["atmosphere.log_density_nodes"].shape[1]
    assert len(axes["envelope_speed_mps"]) == arrays["envelope_altitude_m"].shape[1]


def test_samples_csv_parquet_and_netcdf_hold_the_npz_values(run):
    _, out, summary, _ = run
    with np.load(out / "samples.npz") as s:
        npz = {k: s[k] for k in s.files}
    scalar = [k for k, v in npz.items() if v.ndim == 1]
    header, text, rows = _csv_columns(out / "samples.csv")
    assert header == scalar and rows == SAMPLES
    columns, attrs, meta = read_parquet(out / "samples.parquet")
    assert list(columns) == scalar and meta["seed"] == "7"
    ds = read_netcdf(out / "samples.nc")
    assert ds.attrs["seed"] == 7 and "fold_in" in ds.attrs["sample_index"]
    for name in scalar:
        want = npz[name]
        got_csv = text[name].astype(int).astype(bool) if want.dtype == bool else text[name].astype(want.dtype)
        np.testing.assert_array_equal(got_csv, want, err_msg=name)
        assert columns[name].dtype == want.dtype, name
        np.testing.assert_array_equal(columns[name], want, err_msg=name)
        assert attrs[name]["unit"] == unit_of(name)
        dims, values = ds.variables[name]
        assert dims == ("sample",) and values.shape == (SAMPLES,)
        np.testing.assert_array_equal(values, want.astype(np.int8) if want.dtype == bool else want, err_msg=name)
        assert ds.variable_attrs[name]["units"] == unit_of(name)
    assert attrs["peak_heat_rate_W_m2"]["unit"] == "W m-2" and attrs["initial.flight_path_deg"]["unit"] == "degree"
    codes = ds.variable_attrs["status"]
    assert dict(zip(codes["flag_meanings"].split(), codes["flag_values"].tolist())) == summary["status_codes"]
    for name, (dim, axis) in PROFILE_AXES.items():
        if name not in npz:
            continue
        assert ds.variables[name][0] == ("sample", dim)
        np.testing.assert_array_equal(ds.variables[name][1], npz[name])
        assert ds.variables[axis][0] == (dim,)
        np.testing.assert_array_equal(ds.variables[axis][1], summary["sample_axes"][axis])
    assert ds.variable_attrs["envelope_altitude_m"]["units"] == "m"


def test_a_sample_from_samples_reflies_to_its_landing_point(run):
    config_path, out, _, _ = run
    config = load_config(config_path)
    with np.load(out / "samples.npz") as s:
        row = {k: s[k][11] for k in s.files}
    again = refly_sample(config, int(row["sample_index"]))
    # The inputs needed to fly it are stored exactly (float64) and drawn again the same.
    for key in ("initial.flight_path_deg", "vehicle.mass_kg", "controls.bank_deg.values[1]"):
        assert again[key][0] == row[key], key
    np.testing.assert_allclose(again["atmosphere.log_density_nodes"][0], row["atmosphere.log_density_nodes"], rtol=1e-7)
    # The landing point is stored in float64; the lone flight differs from the batched one
    # only by the rounding of another compiled program: 1e-10 rad is 0.6 mm on Earth.
    assert again["status"][0] == row["status"] and bool(again["success"][0]) == bool(row["success"])
    for key in ("final_lon_rad", "final_lat_rad"):
        assert abs(again[key][0] - row[key]) < 1e-10, key
    for key in ("landing_lon_deg", "landing_lat_deg"):
        assert abs(again[key][0] - row[key]) < 1e-8, key
    # The float32 outcomes agree to their rounding.
    for key in ("peak_heat_rate_W_m2", "downrange_m", "t_final_s"):
        np.testing.assert_allclose(again[key][0], row[key], rtol=1e-6, err_msg=key)
    problem = sample_problem(config, int(row["sample_index"]))
    assert float(problem.vehicle.mass_kg) == row["vehicle.mass_kg"]


def test_trajectory_tables_in_every_format_match_the_npz(tmp_path):
    out = tmp_path / "sim"
    assert cli.main(["simulate", str(SMALL), "--no-plots", "--format", "parquet,netcdf", "--out", str(out)]) == 0
    with np.load(out / "trajectory.npz") as t:
        header, rows = trajectory_table({k: t[k] for k in t.files})
    csv_header, text, count = _csv_columns(out / "trajectory.csv")
    columns, attrs, meta = read_parquet(out / "trajectory.parquet")
    ds = read_netcdf(out / "trajectory.nc")
    assert csv_header == header == list(columns) and count == rows.shape[0]
    assert meta["status"] == ds.attrs["status"] == json.loads((out / "summary.json").read_text())["status"]
    for k, name in enumerate(header):
        np.testing.assert_array_equal(text[name].astype(float), rows[:, k], err_msg=name)
        np.testing.assert_array_equal(columns[name], rows[:, k], err_msg=name)
        dims, values = ds.variables[name]
        assert dims == ("point",)
        np.testing.assert_array_equal(values, rows[:, k], err_msg=name)
        assert attrs[name]["unit"] == ds.variable_attrs[name]["units"] == unit_of(name)
    assert ds.variable_attrs["longitude_deg"]["units"] == "degree" and ds.variable_attrs["t_s"]["units"] == "s"


def test_asking_for_a_format_whose_extra_is_missing_exits_2_in_one_line(tmp_path, monkeypatch, capsys):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "h5netcdf" else real(name, *a))
    out = tmp_path / "none"
    assert cli.main(["simulate", str(SMALL), "--no-plots", "--format", "netcdf", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "pip install 'edla_jax[netcdf]'" in err
    assert not out.exists()
