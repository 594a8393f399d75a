"""Tidy tables and self-describing datasets: CSV, Parquet and netCDF.

A *table* is a mapping ``{column name: 1-D array}``, every column the same length (one
row per trajectory point or per dispersion sample); the unit of each column is the suffix
of its name (:func:`unit_of`). It is written as

* CSV (always): a header row, then one row per entry; every float as the shortest text
  that reads back the same value in its own dtype (float32 or float64), booleans as 0/1,
  NaN as ``nan``, infinities as ``inf``/``-inf``. The rows are formatted by pyarrow's CSV
  writer (C++), which a dispersion's millions of cells need: Python's own float
  formatting takes seconds for 10^5 samples;
* Parquet (the ``parquet`` extra, pyarrow): the columns in their own dtypes, zstd
  compressed, each field's ``unit`` and ``long_name`` in its metadata;
* netCDF-4 (the ``netcdf`` extra, h5netcdf): a :class:`Dataset`, whose variables carry
  ``units`` and ``long_name`` attributes (CF conventions), gzip compressed with the byte
  shuffle, so ``xarray.open_dataset`` reads it labelled.

The optional formats import their package only when asked for;
:func:`require_formats` checks before a run starts, so that a missing extra ends the
command in one line instead of after the run.
"""

from __future__ import annotations

import csv
import importlib.util
import io
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "FORMATS",
    "Dataset",
    "FormatError",
    "SampleTable",
    "long_name_of",
    "read_netcdf",
    "read_parquet",
    "require_formats",
    "table_csv",
    "unit_of",
    "write_netcdf",
    "write_parquet",
]

#: The output formats a user can ask for besides the always-written npz/CSV.
FORMATS = ("csv", "parquet", "netcdf")
# format -> (module that must import, extra that installs it)
_EXTRAS = {"parquet": ("pyarrow", "parquet"), "netcdf": ("h5netcdf", "netcdf")}

# Name suffix -> UDUNITS unit, longest suffixes first so that `_W_m2` wins over `_m2`
# and `_m2` over `_m`.
_UNITS = (
    ("_W_m2", "W m-2"),
    ("_J_m2", "J m-2"),
    ("_kg_m3", "kg m-3"),
    ("_m3_s2", "m3 s-2"),
    ("_rad_s", "rad s-1"),
    ("_mps2", "m s-2"),
    ("_mps", "m s-1"),
    ("_m2", "m2"),
    ("_Pa", "Pa"),
    ("_kg", "kg"),
    ("_deg", "degree"),
    ("_rad", "rad"),
    ("_km", "km"),
    ("_K", "K"),
    ("_N", "N"),
    # The load factor is an acceleration in multiples of standard gravity.
    ("_g", "9.80665 m s-2"),
    ("_m", "m"),
    ("_s", "s"),
)

_LONG_NAMES = {
    "t_s": "time since the start of the flight (entry interface or lift-off)",
    "altitude_m": "altitude above the reference sphere",
    "longitude_deg": "longitude",
    "latitude_deg": "latitude",
    "speed_mps": "speed relative to the rotating planet",
    "flight_path_deg": "flight-path angle (positive up)",
    "heading_deg": "heading (0 North, positive towards East)",
    "mass_kg": "mass",
    "alpha_deg": "angle of attack",
    "bank_deg": "bank angle",
    "heat_rate_W_m2": "stagnation-point heat rate",
    "heat_load_J_m2": "stagnation-point heat load",
    "dynamic_pressure_Pa": "dynamic pressure",
    "load_factor_g": "aerodynamic load factor",
    "mach": "Mach number",
    "geodetic_altitude_m": "geodetic altitude",
    "geodetic_latitude_deg": "geodetic latitude",
    "phase": "phase index",
    "sample_index": "sample index: its random numbers come from fold_in(key(seed), sample_index)",
    "final_h_m": "final altitude",
    "final_lon_rad": "final longitude (accumulated)",
    "final_lat_rad": "final latitude",
    "final_v_mps": "final speed relative to the rotating planet",
    "final_gamma_rad": "final flight-path angle",
    "final_psi_rad": "final heading (accumulated)",
    "final_m_kg": "final mass",
    "peak_heat_rate_W_m2": "peak stagnation-point heat rate",
    "peak_load_factor_g": "peak aerodynamic load factor",
    "peak_dynamic_pressure_Pa": "peak dynamic pressure",
    "t_final_s": "flight time to the terminal event",
    "downrange_m": "downrange from the nominal entry point",
    "crossrange_m": "crossrange from the nominal entry plane (positive to the right)",
    "landing_lon_deg": "final longitude in [-180, 180)",
    "landing_lat_deg": "final latitude",
    "status": "trajectory status code",
    "success": "sample counted a success",
    "num_steps": "integrator steps",
    "envelope_altitude_m": "altitude at the first downward crossing of the speed level",
    "envelope_speed_mps": "speed level of the altitude-speed envelope",
    "miss_m": "miss distance from the target",
    "miss_downrange_m": "downrange miss from the target",
    "miss_crossrange_m": "crossrange miss from the target",
    "reversals": "bank reversals",
    "stage": "stage index flown (0: the first stage)",
    "thrust_N": "thrust",
    "thrust_angle_deg": "thrust angle from the relative velocity (positive up)",
    "drag_N": "drag",
    "acceleration_g": "thrust acceleration T/m",
    "sensed_acceleration_g": "sensed (non-gravitational) acceleration |T + D|/m",
    "inertial_speed_mps": "speed in the inertial frame",
    "gravity_loss_mps": "accumulated gravity loss",
    "drag_loss_mps": "accumulated drag loss",
    "steering_loss_mps": "accumulated steering loss",
    "rotation_mps": "accumulated gain from the planet's rotation",
    "thrust_integral_mps": "accumulated thrust acceleration (characteristic velocity)",
}


class FormatError(ValueError):
    """An output format that cannot be written here; ``str(err)`` is one line."""


def require_formats(formats: Iterable[str]) -> tuple[str, ...]:
    """``formats`` checked: known names, and the package of each optional one installed.

    Raises:
        FormatError: one line naming the format and the extra that installs it.
    """
    out = []
    for name in formats:
        if name not in FORMATS:
            raise FormatError(f"unknown output format {name!r} (expected one of {', '.join(FORMATS)})")
        if name in _EXTRAS:
            module, extra = _EXTRAS[name]
            if importlib.util.find_spec(module) is None:
                raise FormatError(f"the {name} format needs {module}, which is not installed: "
                                  f"pip install 'edla_jax[{extra}]'")
        if name not in out:
            out.append(name)
    return tuple(out)


def _import(name: str):
    module, _ = _EXTRAS[name]
    require_formats([name])
    return importlib.import_module(module)


_INDEX = re.compile(r"\[\d+\]$")


def unit_of(name: str) -> str:
    """The UDUNITS unit of a column named with its unit suffix (``heat_rate_W_m2`` ->
    ``W m-2``); a config key's unit is that of its last part with a suffix
    (``controls.bank_deg.values[1]`` -> ``degree``); ``"1"`` for a number without one."""
    for part in reversed(_INDEX.sub("", name).split(".")):
        for suffix, unit in _UNITS:
            if part.endswith(suffix) and len(part) > len(suffix):
                return unit
    return "1"


def long_name_of(name: str) -> str:
    """A readable description of a column (a dispersed input: its config key)."""
    if name in _LONG_NAMES:
        return _LONG_NAMES[name]
    if "." in name:
        return f"dispersed input {name} (config key)"
    return name.replace("_", " ")


def _check_table(columns: Mapping[str, Any]) -> dict[str, np.ndarray]:
    data = {str(k): np.asarray(v) for k, v in columns.items()}
    lengths = {v.shape[0] if v.ndim == 1 else -1 for v in data.values()}
    if len(lengths) > 1 or -1 in lengths:
        shapes = {k: v.shape for k, v in data.items()}
        raise ValueError(f"a table takes 1-D columns of one length, got {shapes}")
    return data


def _csv_column(values: np.ndarray) -> np.ndarray:
    """A column in the dtype its CSV text is written from: booleans as 0/1, integers and
    float32 as they are, any other number as float64."""
    if values.dtype == bool:
        return values.astype(np.int8)
    if np.issubdtype(values.dtype, np.integer) or values.dtype == np.float32:
        return values
    return values.astype(float)


def table_csv(columns: Mapping[str, Any]) -> str:
    """The CSV text of a table: a header row of the column names, then one row per entry
    (booleans as 0/1, NaN as ``nan``, each float the shortest text that reads back the same
    value in its dtype)."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    data = _check_table(columns)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(list(data))  # names quoted where they need it
    if not data or next(iter(data.values())).shape[0] == 0:
        return buf.getvalue()
    # Column names of the body are positional: the header above quotes them as csv does.
    body = pa.table([pa.array(_csv_column(v)) for v in data.values()], names=[str(i) for i in range(len(data))])
    out = pa.BufferOutputStream()
    # Numbers never need quoting ("none" refuses a cell that would).
    pa_csv.write_csv(body, out, pa_csv.WriteOptions(include_header=False, quoting_style="none", batch_size=1 << 14))
    return buf.getvalue() + out.getvalue().to_pybytes().decode("ascii")


def write_parquet(path: str | Path, columns: Mapping[str, Any], metadata: Mapping[str, str] | None = None) -> None:
    """Write a table as Parquet (zstd): each column in its own dtype, with ``unit`` and
    ``long_name`` in its field metadata and ``metadata`` in the file's."""
    pa = _import("parquet")
    import pyarrow.parquet as pq

    data = _check_table(columns)
    fields = [pa.field(name, pa.from_numpy_dtype(v.dtype), metadata={"unit": unit_of(name), "long_name": long_name_of(name)})
              for name, v in data.items()]
    schema = pa.schema(fields, metadata={str(k): str(v) for k, v in (metadata or {}).items()})
    table = pa.Table.from_arrays([pa.array(v) for v in data.values()], schema=schema)
    pq.write_table(table, str(path), compression="zstd")


def read_parquet(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, dict[str, str]], dict[str, str]]:
    """A Parquet table written by :func:`write_parquet`: the columns, each column's
    metadata (``unit``, ``long_name``) and the file's metadata."""
    _import("parquet")
    import pyarrow.parquet as pq

    table = pq.read_table(str(path))
    columns = {name: table.column(name).to_numpy() for name in table.column_names}
    attrs = {f.name: {k.decode(): v.decode() for k, v in (f.metadata or {}).items()} for f in table.schema}
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items() if not k.startswith(b"ARROW")}
    return columns, attrs, meta


@dataclass
class Dataset:
    """Named arrays over named dimensions, with attributes: what a netCDF file holds.

    Attributes:
        variables: ``{name: (dims, array)}``; ``dims`` a tuple of dimension names, one
            per axis of the array.
        attrs: the file's global attributes (strings and numbers).
        variable_attrs: extra attributes per variable (``units`` and ``long_name`` are
            added from the name unless given here).
    """

    variables: dict[str, tuple[tuple[str, ...], np.ndarray]]
    attrs: dict[str, Any] = field(default_factory=dict)
    variable_attrs: dict[str, dict[str, Any]] = field(default_factory=dict)

    @classmethod
    def of_table(cls, columns: Mapping[str, Any], dim: str, attrs: Mapping[str, Any] | None = None) -> Dataset:
        """A table as a dataset of one dimension ``dim``."""
        data = _check_table(columns)
        return cls({name: ((dim,), v) for name, v in data.items()}, dict(attrs or {}))


def write_netcdf(path: str | Path, dataset: Dataset) -> None:
    """Write ``dataset`` as netCDF-4 (HDF5, gzip level 4 with the byte shuffle): every
    variable with ``units`` and ``long_name``; booleans as int8 with
    ``flag_values``/``flag_meanings``, since netCDF has no boolean type."""
    h5netcdf = _import("netcdf")
    sizes: dict[str, int] = {}
    for name, (dims, values) in dataset.variables.items():
        values = np.asarray(values)
        if len(dims) != values.ndim:
            raise ValueError(f"{name}: {values.ndim} axes but dimensions {dims}")
        for dim, size in zip(dims, values.shape):
            if sizes.setdefault(dim, size) != size:
                raise ValueError(f"dimension {dim!r}: length {size} for {name}, {sizes[dim]} before")
    with h5netcdf.File(str(path), "w") as f:
        f.dimensions = sizes
        for key, value in dataset.attrs.items():
            f.attrs[key] = value
        for name, (dims, values) in dataset.variables.items():
            values = np.asarray(values)
            attrs = {"units": unit_of(name), "long_name": long_name_of(name)}
            if values.dtype == bool:
                values = values.astype(np.int8)
                attrs.update(units="1", flag_values=np.asarray([0, 1], dtype=np.int8), flag_meanings="false true")
            attrs.update(dataset.variable_attrs.get(name, {}))
            compress = {"compression": "gzip", "compression_opts": 4, "shuffle": True} if values.size > 1 else {}
            var = f.create_variable(name, dims, values.dtype, data=values, **compress)
            for key, value in attrs.items():
                var.attrs[key] = value


def read_netcdf(path: str | Path) -> Dataset:
    """A netCDF file as a :class:`Dataset` (every attribute in ``variable_attrs``)."""
    h5netcdf = _import("netcdf")

    def plain(value):
        return value.decode() if isinstance(value, bytes) else value

    with h5netcdf.File(str(path), "r") as f:
        variables = {name: (tuple(v.dimensions), np.asarray(v[...])) for name, v in f.variables.items()}
        attrs = {k: plain(v) for k, v in f.attrs.items()}
        variable_attrs = {name: {k: plain(a) for k, a in v.attrs.items()} for name, v in f.variables.items()}
    return Dataset(variables, attrs, variable_attrs)


@dataclass
class SampleTable:
    """A dispersion's samples laid out for the files: one row per sample.

    Attributes:
        columns: ``{name: (n,) array}``, the scalar inputs and outcomes (the tidy table).
        profiles: ``{name: (dim, (n, k) array)}``, per-sample profiles (perturbation
            nodes, envelope altitudes), ``dim`` naming their second axis.
        axes: ``{dim: (name, (k,) array)}``, the coordinate of each profile dimension
            (node altitudes, speed levels).
        attrs: the run's attributes (seed, integrator, ...), written as file metadata.
        variable_attrs: extra attributes per column (the status codes' meanings).
    """

    columns: dict[str, np.ndarray]
    profiles: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)
    axes: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)
    variable_attrs: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self):
        _check_table(self.columns)

    @property
    def num_samples(self) -> int:
        return next(iter(self.columns.values())).shape[0] if self.columns else 0

    def npz_arrays(self) -> dict[str, np.ndarray]:
        """The ``samples.npz`` arrays: every one with a row per sample (the columns, then
        the profiles); the profiles' axes are not rows and are left to the summary."""
        return {**self.columns, **{name: values for name, (_, values) in self.profiles.items()}}

    def dataset(self, dim: str = "sample") -> Dataset:
        """The samples as a netCDF :class:`Dataset`: the columns over ``dim``, the profiles
        over (``dim``, their own dimension), and each profile dimension's coordinate."""
        variables = {name: ((dim,), values) for name, values in self.columns.items()}
        variables.update({name: ((dim, pdim), values) for name, (pdim, values) in self.profiles.items()})
        variables.update({name: ((pdim,), values) for pdim, (name, values) in self.axes.items()})
        attrs = {k: dict(v) for k, v in self.variable_attrs.items()}
        for name, (pdim, _) in self.profiles.items():
            if pdim in self.axes:
                # CF auxiliary coordinate: xarray then labels the profile with its axis.
                attrs.setdefault(name, {})["coordinates"] = self.axes[pdim][0]
        return Dataset(variables, dict(self.attrs), attrs)
