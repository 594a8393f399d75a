"""The ascent's ``trajectory.csv`` (and Parquet / netCDF) table: every column read back as
written, its unit and long name, one row per point, angles in wrapped degrees."""

import csv
import importlib.util
import math

import numpy as np
import pytest

from edla_jax.io import ResultWriter, read_netcdf, read_parquet
from edla_jax.jobs.ascent import ASCENT_TABLE_COLUMNS, ascent_table

N = 41


def _ascent_arrays(n=N):
    """``trajectory.npz``-shaped arrays of an ascent (the names ``run_ascent`` writes),
    the longitude past the antimeridian and the heading past a full turn."""
    t = np.linspace(0.0, 480.0, n)
    s = t / t[-1]
    return {
        "t_s": t, "h_m": 1.8e5 * s**2, "lon_rad": math.pi - 0.01 + 0.05 * s, "lat_rad": 0.4 + 0.01 * s,
        "v_mps": 7800.0 * s, "gamma_rad": 0.5 * math.pi * (1 - s), "psi_rad": 2 * math.pi - 0.1 + 0.2 * s,
        "m_kg": 5e5 * (1 - 0.8 * s), "alpha_rad": np.zeros(n), "sigma_rad": np.zeros(n),
        "dynamic_pressure_Pa": 3e4 * np.sin(math.pi * s) ** 2, "load_factor_g": 0.1 * s, "mach": 25 * s,
        "thrust_N": np.where(s < 0.5, 3.4e7, 5e6), "thrust_angle_rad": 0.05 * np.sin(3 * s), "drag_N": 1e5 * s,
        "acceleration_g": 1.2 + s, "sensed_acceleration_g": 1.1 + s, "inertial_speed_mps": 7800.0 * s + 400.0,
        "stage": (s >= 0.5).astype(float), "gravity_loss_mps": 1200.0 * s, "drag_loss_mps": 40.0 * s,
        "steering_loss_mps": 10.0 * s, "rotation_mps": 350.0 * s, "thrust_integral_mps": 9400.0 * s,
    }


def test_the_table_has_every_column_in_wrapped_degrees():
    arrays = _ascent_arrays()
    table = ascent_table(arrays)
    assert list(table) == [name for name, _, _ in ASCENT_TABLE_COLUMNS]
    assert all(v.shape == (N,) and v.dtype == np.float64 for v in table.values())
    assert np.all((table["longitude_deg"] >= -180.0) & (table["longitude_deg"] < 180.0))
    assert table["longitude_deg"][0] > 170.0 and table["longitude_deg"][-1] < -170.0  # across the antimeridian
    assert np.all((table["heading_deg"] >= 0.0) & (table["heading_deg"] < 360.0))
    np.testing.assert_allclose(table["thrust_angle_deg"], np.degrees(arrays["thrust_angle_rad"]), rtol=1e-15)
    np.testing.assert_array_equal(table["stage"], arrays["stage"])
    assert "alpha_deg" not in table and "bank_deg" not in table  # an ascent flies neither


@pytest.mark.skipif(not (importlib.util.find_spec("pyarrow") and importlib.util.find_spec("h5netcdf")),
                    reason="needs the parquet and netcdf extras")
def test_csv_parquet_and_netcdf_read_back_the_table(tmp_path):
    table = ascent_table(_ascent_arrays())
    with ResultWriter(tmp_path / "out") as w:
        paths = w.write_table("trajectory", table, ("parquet", "netcdf"), {"title": "edla-jax ascent trajectory"})
    assert sorted(p.name for p in paths) == ["trajectory.csv", "trajectory.nc", "trajectory.parquet"]
    out = tmp_path / "out"
    with open(out / "trajectory.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == list(table) and len(rows) == N + 1
    back = np.asarray(rows[1:], dtype=float)
    for j, name in enumerate(table):
        np.testing.assert_array_equal(back[:, j], table[name])  # the shortest text that reads back the double
    columns, attrs, meta = read_parquet(out / "trajectory.parquet")
    assert meta["title"] == "edla-jax ascent trajectory"
    units = {"t_s": "s", "thrust_N": "N", "thrust_angle_deg": "degree", "stage": "1", "speed_mps": "m s-1",
             "dynamic_pressure_Pa": "Pa", "acceleration_g": "9.80665 m s-2", "gravity_loss_mps": "m s-1"}
    for name, unit in units.items():
        assert attrs[name]["unit"] == unit, name
    assert attrs["stage"]["long_name"].startswith("stage index")
    assert attrs["t_s"]["long_name"].endswith("(entry interface or lift-off)")
    for name, values in table.items():
        np.testing.assert_array_equal(columns[name], values)
    ds = read_netcdf(out / "trajectory.nc")
    assert set(ds.variables) == set(table)
    for name, values in table.items():
        dims, data = ds.variables[name]
        assert dims == ("point",)
        np.testing.assert_array_equal(data, values)
    assert ds.variable_attrs["thrust_N"]["units"] == "N"
    assert ds.variable_attrs["inertial_speed_mps"]["long_name"] == "speed in the inertial frame"
