"""Aerodynamic tables read from CSV files named in a config.

An ``aero`` table (``[vehicle.aero]`` of an entry config, ``[aero]`` of an ascent config)
with ``model = "table"`` may give ``file = "drag.csv"`` instead of the inline
``alpha_deg``, ``mach``, ``lift`` and ``drag`` lists. The path is relative to the config
file. The CSV is tidy, one row per breakpoint, with a header naming its columns:

* ``mach`` and ``drag`` (required), ``alpha_deg`` and ``lift`` (optional: a single
  α = 0 row, and C_L = 0);
* the rows form the full (alpha_deg, mach) grid, each pair once, in any order;
* every value is a finite number; ``#`` starts a comment line.

The file is read before the config is validated, so its table goes through the same
checks as an inline one; every problem is one :class:`ConfigError` naming ``<table>.file``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from .errors import ConfigError

__all__ = ["MAX_TABLE_FILE_BYTES", "MAX_TABLE_FILE_ROWS", "expand_table_files", "read_aero_csv"]

#: The largest aero CSV read, bytes, and its most rows: tables are small, a larger
#: file is a mistake (a trajectory named in its place).
MAX_TABLE_FILE_BYTES = 10_000_000
MAX_TABLE_FILE_ROWS = 100_000

_INLINE_KEYS = ("alpha_deg", "mach", "lift", "drag")
_COLUMNS = ("alpha_deg", "mach", "lift", "drag")


def read_aero_csv(path: Path, source: str, key: str) -> dict[str, list]:
    """The inline table keys (``alpha_deg``, ``mach``, ``drag`` and ``lift`` when the file
    has it) of the aero CSV at ``path``; raises :class:`ConfigError` naming ``key``."""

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
    unknown = [h for h in header if h not in _COLUMNS]
    if unknown or len(set(header)) != len(header):
        fail(f"a header of distinct columns among {list(_COLUMNS)}, got {header} in {str(path)!r}")
    for required in ("mach", "drag"):
        if required not in header:
            fail(f"a '{required}' column, got columns {header} in {str(path)!r}")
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
    if not columns["mach"]:
        fail(f"at least one row of data, got none in {str(path)!r}")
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


def expand_table_files(data: dict, source: str, tables: tuple[tuple[str, ...], ...]) -> dict:
    """``data`` with every aero table at the key paths ``tables`` that names a ``file``
    filled in from it (a copy where anything changes; ``data`` itself is not modified)."""
    base = Path(source).parent if source and not source.startswith("<") else Path.cwd()
    for path in tables:
        table: Any = data
        for part in path:
            table = table.get(part) if isinstance(table, dict) else None
        if not isinstance(table, dict) or "file" not in table:
            continue
        key = ".".join(path)
        name = table["file"]
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(source, f"{key}.file", f"a CSV file name (a string), got {name!r}")
        if table.get("model", "constant") != "table":
            raise ConfigError(source, f"{key}.file", f"model = \"table\" with a file, got model = {table.get('model', 'constant')!r}")
        inline = [k for k in _INLINE_KEYS if k in table]
        if inline:
            raise ConfigError(source, f"{key}.{inline[0]}", f"either file or the inline {list(_INLINE_KEYS)}, not both")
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
