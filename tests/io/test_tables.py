"""Tidy tables and datasets: CSV, Parquet and netCDF read back what was written (values,
dtypes, units and long names, row counts); a missing extra is one clear line."""

import csv
import importlib.util
import io

import numpy as np
import pytest

from edla_jax.io import (
    Dataset,
    FormatError,
    ResultWriter,
    SampleTable,
    long_name_of,
    read_netcdf,
    read_parquet,
    require_formats,
    table_csv,
    unit_of,
    write_netcdf,
    write_parquet,
)

N = 37


def _table():
    rng = np.random.default_rng(0)
    return {
        "sample_index": np.arange(N, dtype=np.int32),
        "initial.flight_path_deg": -6.5 + 0.1 * rng.standard_normal(N),
        "controls.bank_deg.values[1]": 60.0 + rng.standard_normal(N),
        "final_lon_rad": 3.0 + rng.standard_normal(N),
        "peak_heat_rate_W_m2": (1e6 * rng.random(N)).astype(np.float32),
        "envelope_like_m": np.where(np.arange(N) % 5 == 0, np.nan, rng.random(N)).astype(np.float32),
        "status": rng.integers(0, 4, N).astype(np.int32),
        "success": rng.random(N) > 0.2,
    }


def _same(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    np.testing.assert_array_equal(a, b)  # exact, NaN where NaN


@pytest.mark.parametrize(("name", "unit"), [
    ("heat_rate_W_m2", "W m-2"), ("heat_load_J_m2", "J m-2"), ("altitude_m", "m"), ("t_s", "s"),
    ("speed_mps", "m s-1"), ("load_factor_g", "9.80665 m s-2"), ("dynamic_pressure_Pa", "Pa"),
    ("reference_area_m2", "m2"), ("final_lon_rad", "rad"), ("latitude_deg", "degree"), ("mass_kg", "kg"),
    ("initial.flight_path_deg", "degree"), ("controls.bank_deg.values[2]", "degree"),
    ("controls.alpha_deg.offset", "degree"), ("vehicle.aero.drag_coefficient", "1"),
    ("atmosphere.density_scale", "1"), ("mach", "1"), ("status", "1"), ("num_steps", "1"),
])
def test_units_come_from_the_name_suffix(name, unit):
    assert unit_of(name) == unit


def test_csv_reads_back_every_value_exactly():
    table = _table()
    rows = list(csv.reader(io.StringIO(table_csv(table))))
    assert rows[0] == list(table) and len(rows) == N + 1
    back = dict(zip(rows[0], zip(*rows[1:])))
    for name, values in table.items():
        text = np.asarray(back[name])
        if values.dtype == bool:
            _same(text.astype(int).astype(bool), values)
        else:
            # each float the shortest text of its dtype: exact.
            _same(text.astype(values.dtype), values)


def test_parquet_round_trip_keeps_dtypes_units_and_metadata(tmp_path):
    table = _table()
    write_parquet(tmp_path / "t.parquet", table, {"seed": "7"})
    columns, attrs, meta = read_parquet(tmp_path / "t.parquet")
    assert list(columns) == list(table) and meta == {"seed": "7"}
    for name, values in table.items():
        _same(columns[name], values)
        assert attrs[name] == {"unit": unit_of(name), "long_name": long_name_of(name)}


def test_netcdf_round_trip_keeps_dimensions_units_and_attributes(tmp_path):
    table = _table()
    ds = Dataset.of_table(table, "sample", {"seed": 7, "title": "t"})
    profile = np.arange(N * 3, dtype=np.float32).reshape(N, 3)
    ds.variables["envelope_altitude_m"] = (("sample", "envelope_level"), profile)
    ds.variables["envelope_speed_mps"] = (("envelope_level",), np.asarray([1.0, 2.0, 3.0]))
    ds.variable_attrs["status"] = {"flag_values": np.asarray([0, 1, 2, 3], dtype=np.int32),
                                   "flag_meanings": "a b c d"}
    write_netcdf(tmp_path / "t.nc", ds)
    back = read_netcdf(tmp_path / "t.nc")
    assert back.attrs["seed"] == 7 and back.attrs["title"] == "t"
    for name, values in table.items():
        dims, got = back.variables[name]
        assert dims == ("sample",)
        # netCDF has no boolean: int8 flags that say so.
        _same(got, values.astype(np.int8) if values.dtype == bool else values)
        assert back.variable_attrs[name]["units"] == unit_of(name)
        assert back.variable_attrs[name]["long_name"] == long_name_of(name)
    assert back.variable_attrs["success"]["flag_meanings"] == "false true"
    assert back.variable_attrs["status"]["flag_meanings"] == "a b c d"
    assert back.variables["envelope_altitude_m"][0] == ("sample", "envelope_level")
    _same(back.variables["envelope_altitude_m"][1], profile)
    assert back.variable_attrs["envelope_speed_mps"]["units"] == "m s-1"


def test_dataset_refuses_mismatched_dimensions(tmp_path):
    ds = Dataset({"a_m": (("x",), np.zeros(3)), "b_m": (("x",), np.zeros(4))})
    with pytest.raises(ValueError, match="dimension 'x'"):
        write_netcdf(tmp_path / "t.nc", ds)
    with pytest.raises(ValueError, match="1-D columns of one length"):
        table_csv({"a_m": np.zeros(3), "b_m": np.zeros(4)})


def test_sample_table_layout_keeps_rows_apart_from_axes():
    table = _table()
    profile = np.ones((N, 4), dtype=np.float32)
    st = SampleTable(table, {"atmosphere.log_density_nodes": ("density_node", profile)},
                     {"density_node": ("atmosphere.log_density_altitudes_m", np.arange(4.0))}, {"seed": 1})
    arrays = st.npz_arrays()
    assert st.num_samples == N and all(v.shape[0] == N for v in arrays.values())
    assert "atmosphere.log_density_altitudes_m" not in arrays
    ds = st.dataset()
    assert ds.variables["atmosphere.log_density_nodes"][0] == ("sample", "density_node")
    assert ds.variables["atmosphere.log_density_altitudes_m"][0] == ("density_node",)


def test_writer_writes_the_table_in_each_format_asked_for(tmp_path):
    table = _table()
    with ResultWriter(tmp_path / "out") as w:
        w.write_table("samples", table)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["samples.csv"]  # CSV only by default
    with ResultWriter(tmp_path / "all") as w:
        w.write_table("samples", table, ("parquet", "netcdf"), {"seed": 3}, dim="sample")
    assert sorted(p.name for p in (tmp_path / "all").iterdir()) == ["samples.csv", "samples.nc", "samples.parquet"]
    assert read_netcdf(tmp_path / "all" / "samples.nc").variables["status"][0] == ("sample",)
    assert read_parquet(tmp_path / "all" / "samples.parquet")[2] == {"seed": "3"}


def test_a_missing_extra_is_one_line_naming_the_extra(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "pyarrow" else real(name, *a))
    with pytest.raises(FormatError) as err:
        require_formats(["csv", "parquet"])
    assert "\n" not in str(err.value) and "pip install 'edla_jax[parquet]'" in str(err.value)
    assert require_formats(["csv", "netcdf", "netcdf"]) == ("csv", "netcdf")
    with pytest.raises(FormatError, match="unknown output format 'xlsx'"):
        require_formats(["xlsx"])
