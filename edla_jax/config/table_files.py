"""Aerodynamic and atmosphere tables read from CSV files named in a config.

An ``aero`` table (``[vehicle.aero]`` of an entry config, and of an ascent config)
with ``model = "table"`` may give ``file = "drag.csv"`` instead of the inline
``alpha_deg``, ``mach``, ``lift`` and ``drag`` lists. The path is relative to the config
file. The CSV is tidy, one row per breakpoint, with a header naming its columns:

* ``mach`` and ``drag`` (required), ``alpha_deg`` and ``lift`` (optional: a single
  α = 0 row, and C_L = 0);
* the rows form the full (alpha_deg, mach) grid, each pair once, in any order;
* every value is a finite number; ``#`` starts a comment line.

``[atmosphere]`` with ``model = "table"`` may give ``file = "mars.csv"`` instead of an
inline ``[atmosphere.table]``: columns ``altitude_m``, ``density_kg_m3`` and
``temperature_K`` (all required), rows in any order.

A file is read before the config is validated, so its table goes through the same
checks as an inline one; every problem is one :class:`ConfigError` naming ``<table>.file``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from .errors import ConfigError

__all__ = ["MAX_TABLE_FILE_BYTES", "MAX_TABLE_FILE_ROWS", "expand_atmosphere_file", "expand_table_files",
           "expand_wind_file", "read_aero_csv", "read_atmosphere_csv", "read_csv_columns", "read_wind_csv"]

#: The largest aero CSV read, bytes, and its most rows: tables are small, a larger
#: file is a mistake (a trajectory named in its place).
MAX_TABLE_FILE_BYTES = 10_000_000
MAX_TABLE_FILE_ROWS = 100_000

# The inline keys of an aero table, which are also its CSV columns.
_AERO_COLUMNS = ("alpha_deg", "mach", "lift", "drag")
_ATMOSPHERE_COLUMNS = ("altitude_m", "density_kg_m3", "temperature_K")


def read_csv_columns(path: Path, source: str, key: str, allowed: tuple[str, ...],
                     required: tuple[str, ...]) -> dict[str, list[float]]:
    """The numeric columns of a tidy CSV file with a header (``allowed`` names, the
    ``required`` ones present); raises :class:`ConfigError` naming ``key``."""

    def fail(expected: str):
        raise ConfigError(source, key, expected)

    try:
        size = path.stat().st_size
    except OSError as err:
        fail(f"a readable CSV file, got {str(path)!r} ({err.strerror or err})")
    if size > MAX_TABLE_FILE_BYTES:
        fail(f"a CSV file of at most {MAX_TABLE_FILE_BYTES} bytes, got {size} bytes in {str(path)!r}")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        fail(f"a UTF-8 CSV file, got {str(path)!r} ({err})")
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        fail(f"a CSV file with a header and rows, got an empty file {str(path)!r}")
    if len(lines) - 1 > MAX_TABLE_FILE_ROWS:
        fail(f"at most {MAX_TABLE_FILE_ROWS} rows, got {len(lines) - 1} in {str(path)!r}")
    rows = list(csv.reader(line for _, line in lines))
    header = [h.strip() for h in rows[0]]
    unknown = [h for h in header if h not in allowed]
    if unknown or len(set(header)) != len(header):
        fail(f"a header of distinct columns among {list(allowed)}, got {header} in {str(path)!r}")
    for name in required:
        if name not in header:
            fail(f"a '{name}' column, got columns {header} in {str(path)!r}")
    columns: dict[str, list[float]] = {h: [] for h in header}
    for (line_no, _), row in zip(lines[1:], rows[1:]):
        if len(row) != len(header):
            fail(f"{len(header)} values on every row, got {len(row)} on line {line_no} of {str(path)!r}")
        for name, cell in zip(header, row):
            try:
                value = float(cell)
            except ValueError:
                fail(f"a number for '{name}' on line {line_no} of {str(path)!r}, got {cell.strip()!r}")
            if not math.isfinite(value):
                fail(f"a finite number for '{name}' on line {line_no} of {str(path)!r}, got {cell.strip()!r}")
            columns[name].append(value)
    if not columns[required[0]]:
        fail(f"at least one row of data, got none in {str(path)!r}")
    return columns


def read_aero_csv(path: Path, source: str, key: str) -> dict[str, list]:
    """The inline table keys (``alpha_deg``, ``mach``, ``drag`` and ``lift`` when the file
    has it) of the aero CSV at ``path``; raises :class:`ConfigError` naming ``key``."""
    columns = read_csv_columns(path, source, key, _AERO_COLUMNS, ("mach", "drag"))

    def fail(expected: str):
        raise ConfigError(source, key, expected)

    alphas = columns.get("alpha_deg", [0.0] * len(columns["mach"]))
    alpha_grid, mach_grid = sorted(set(alphas)), sorted(set(columns["mach"]))
    cells: dict[tuple[float, float], int] = {}
    for index, pair in enumerate(zip(alphas, columns["mach"])):
        if pair in cells:
            fail(f"each (alpha_deg, mach) pair once, got alpha_deg = {pair[0]:g}, mach = {pair[1]:g} twice in {str(path)!r}")
        cells[pair] = index
    if len(cells) != len(alpha_grid) * len(mach_grid):
        missing = next((a, m) for a in alpha_grid for m in mach_grid if (a, m) not in cells)
        fail(f"the full grid of {len(alpha_grid)} alpha_deg by {len(mach_grid)} mach values, got no row for "
             f"alpha_deg = {missing[0]:g}, mach = {missing[1]:g} in {str(path)!r}")
    table: dict[str, list] = {"alpha_deg": alpha_grid, "mach": mach_grid}
    for name in ("drag", "lift"):
        if name in columns:
            table[name] = [[columns[name][cells[(a, m)]] for m in mach_grid] for a in alpha_grid]
    return table


_WIND_COLUMNS = ("altitude_m", "east_mps", "north_mps")


def _by_altitude(columns: dict[str, list]) -> dict[str, list]:
    """Every column reordered by increasing ``altitude_m`` (a file's rows in any order)."""
    order = sorted(range(len(columns["altitude_m"])), key=lambda i: columns["altitude_m"][i])
    return {name: [values[i] for i in order] for name, values in columns.items()}


def _file_name(table: Any, source: str, key: str) -> str | None:
    """The ``file`` a table names (None where it names none); raises
    :class:`ConfigError` naming ``<key>.file`` for one that is not a name."""
    if not isinstance(table, dict) or "file" not in table:
        return None
    name = table["file"]
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(source, f"{key}.file", f"a CSV file name (a string), got {name!r}")
    return name


def read_wind_csv(path: Path, source: str, key: str) -> dict[str, list]:
    """The ``[wind]`` keys (``altitude_m``, ``east_mps``, ``north_mps``) of the wind CSV at
    ``path``, sorted by altitude; raises :class:`ConfigError` naming ``key``."""
    return _by_altitude(read_csv_columns(path, source, key, _WIND_COLUMNS, _WIND_COLUMNS))


def expand_wind_file(data: dict, source: str) -> dict:
    """``data`` with ``[wind] file`` read into the ``[wind]`` columns (a copy where
    anything changes)."""
    table = data.get("wind")
    name = _file_name(table, source, "wind")
    if name is None:
        return data
    inline = [k for k in _WIND_COLUMNS if k in table]
    if inline:
        raise ConfigError(source, f"wind.{inline[0]}", f"either file or the inline {list(_WIND_COLUMNS)}, not both")
    filled = dict(table)
    filled.update(read_wind_csv(_base(source) / name, source, "wind.file"))
    return _replaced(data, ("wind",), filled)


def read_atmosphere_csv(path: Path, source: str, key: str) -> dict[str, list]:
    """The ``[atmosphere.table]`` keys (``altitude_m``, ``density_kg_m3``,
    ``temperature_K``) of the atmosphere CSV at ``path``, sorted by altitude; raises
    :class:`ConfigError` naming ``key``."""
    return _by_altitude(read_csv_columns(path, source, key, _ATMOSPHERE_COLUMNS, _ATMOSPHERE_COLUMNS))


def expand_table_files(data: dict, source: str, tables: tuple[tuple[str, ...], ...]) -> dict:
    """``data`` with every aero table at the key paths ``tables`` that names a ``file``
    filled in from it (a copy where anything changes; ``data`` itself is not modified)."""
    base = _base(source)
    for path in tables:
        table: Any = data
        for part in path:
            table = table.get(part) if isinstance(table, dict) else None
        key = ".".join(path)
        name = _file_name(table, source, key)
        if name is None:
            continue
        if table.get("model", "constant") != "table":
            raise ConfigError(source, f"{key}.file", f"model = \"table\" with a file, got model = {table.get('model', 'constant')!r}")
        inline = [k for k in _AERO_COLUMNS if k in table]
        if inline:
            raise ConfigError(source, f"{key}.{inline[0]}", f"either file or the inline {list(_AERO_COLUMNS)}, not both")
        filled = dict(table)
        filled.update(read_aero_csv(base / name, source, f"{key}.file"))
        data = _replaced(data, path, filled)
    return data


def _replaced(data: dict, path: tuple[str, ...], value: dict) -> dict:
    """A copy of ``data`` with ``value`` at ``path``, the containers along it copied."""
    out = dict(data)
    if len(path) == 1:
        out[path[0]] = value
    else:
        out[path[0]] = _replaced(data[path[0]], path[1:], value)
    return out


def expand_atmosphere_file(data: dict, source: str) -> dict:
    """``data`` with ``[atmosphere] file`` read into ``[atmosphere.table]`` (a copy where
    anything changes)."""
    table = data.get("atmosphere")
    name = _file_name(table, source, "atmosphere")
    if name is None:
        return data
    if table.get("model", "ussa1976") != "table":
        raise ConfigError(source, "atmosphere.file", f"model = \"table\" with a file, got model = {table.get('model', 'ussa1976')!r}")
    if "table" in table:
        raise ConfigError(source, "atmosphere.table", "either file or an inline [atmosphere.table], not both")
    filled = dict(table)
    filled["table"] = read_atmosphere_csv(_base(source) / name, source, "atmosphere.file")
    return _replaced(data, ("atmosphere",), filled)


def _base(source: str) -> Path:
    """The folder file names in the config ``source`` are relative to."""
    return Path(source).parent if source and not source.startswith("<") else Path.cwd()
