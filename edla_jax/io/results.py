"""What the result files hold: trajectory arrays and run summaries as plain host values.

On the host side of the jit boundary (plain NumPy and Python objects):

* :func:`trajectory_arrays` turns a :class:`~edla_jax.simulation.Trajectory` into the
  ``trajectory.npz`` arrays: the flown grid points followed by the exact final state (at
  the event), so the last entry is the end of the flight and not the last grid point.
* :func:`trajectory_summary` gives the ``summary.json`` fields that come from one
  trajectory (the caller adds ``wall_time_s`` and the resolved config), as plain Python
  numbers that :mod:`json` can write.
* :func:`to_jsonable` turns NumPy/JAX values into what strict JSON can hold.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the simulation layer pulls in diffrax; io only needs its field names
    from ..simulation import Trajectory

__all__ = [
    "STATE_COLUMNS",
    "FLIGHT_STATE_COLUMNS",
    "TABLE_COLUMNS",
    "TRAJECTORY_ARRAY_NAMES",
    "UNIT_SUFFIXES",
    "end_state",
    "final_fields",
    "first_nonfinite",
    "outcome_summary",
    "peak_entry",
    "statistics_in_degrees",
    "table_of",
    "to_jsonable",
    "trajectory_arrays",
    "trajectory_summary",
    "unit_stem",
    "wrap_deg",
]

# Column names of ``Trajectory.state``: the 7 states of edla_jax.dynamics, then the heat load.
STATE_COLUMNS = ("h_m", "lon_rad", "lat_rad", "v_mps", "gamma_rad", "psi_rad", "m_kg", "heat_load_J_m2")
# FlightCondition fields saved, under the same names.
_CONDITION_FIELDS = ("alpha_rad", "sigma_rad", "heat_rate_W_m2", "dynamic_pressure_Pa", "load_factor_g", "mach")
# The order DESIGN.md lists them in.
TRAJECTORY_ARRAY_NAMES = (
    "t_s",
    "h_m",
    "lon_rad",
    "lat_rad",
    "v_mps",
    "gamma_rad",
    "psi_rad",
    "m_kg",
    "alpha_rad",
    "sigma_rad",
    "heat_rate_W_m2",
    "heat_load_J_m2",
    "dynamic_pressure_Pa",
    "load_factor_g",
    "mach",
)
# A grid point closer than this to the end time is the end itself: keep only the exact one.
_SAME_TIME_S = 1e-9


def _point_arrays(t_s: np.ndarray, state: np.ndarray, condition: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Named arrays from times (n,), states (n, 8) and the condition fields (n,)."""
    out = {"t_s": t_s, **condition}
    for k, name in enumerate(STATE_COLUMNS):
        out[name] = state[:, k]
    return {name: out[name] for name in TRAJECTORY_ARRAY_NAMES}


def _condition_fields(condition: Any, mask: np.ndarray | None) -> dict[str, np.ndarray]:
    """The saved FlightCondition fields as NumPy arrays, masked along the grid (or as
    one point where ``mask`` is None)."""
    fields = {}
    for name in _CONDITION_FIELDS:
        value = np.asarray(getattr(condition, name), dtype=float)
        fields[name] = value[mask] if mask is not None else value.reshape(1)
    return fields


def trajectory_arrays(traj: Trajectory) -> dict[str, np.ndarray]:
    """The ``trajectory.npz`` arrays of one trajectory (SI; the suffix is the unit).

    The flown grid points (``traj.valid``) in time order, then the exact final state
    (``traj.final_state`` and ``traj.final_condition`` at ``traj.t_final_s``) as the last
    entry. A grid point within 1e-9 s of the end is dropped in favour of the exact final
    state, so no time appears twice.

    Args:
        traj: a single (not batched) trajectory from :func:`edla_jax.simulation.simulate`.

    Returns:
        ``{name: float64 array (n,)}`` for every name of :data:`TRAJECTORY_ARRAY_NAMES`,
        in that order; all arrays have the same length n >= 1.
    """
    state = np.asarray(traj.state, dtype=float)
    if state.ndim != 2 or state.shape[1] != len(STATE_COLUMNS):
        raise ValueError(
            f"trajectory_arrays takes one trajectory with state of shape (N, {len(STATE_COLUMNS)}); "
            f"got {state.shape} (index a batched Trajectory first)"
        )
    t = np.asarray(traj.t_s, dtype=float)
    t_final = float(np.asarray(traj.t_final_s))
    keep = np.asarray(traj.valid, dtype=bool) & (t < t_final - _SAME_TIME_S)
    grid = _point_arrays(t[keep], state[keep], _condition_fields(traj.condition, keep))
    final = _point_arrays(
        np.asarray([t_final]),
        np.asarray(traj.final_state, dtype=float)[None, :],
        _condition_fields(traj.final_condition, None),
    )
    return {name: np.concatenate([grid[name], final[name]]) for name in TRAJECTORY_ARRAY_NAMES}


def wrap_deg(angle_deg: float, low_deg: float) -> float:
    """``angle_deg`` moved into ``[low_deg, low_deg + 360)``."""
    return (angle_deg - low_deg) % 360.0 + low_deg


#: The columns of the time and state, first in every flight's table (entry and ascent):
#: (name in the table, array name, conversion: a factor, ``"deg"``, ``"lon"`` (degrees in
#: [-180, 180)) or ``"heading"`` (degrees in [0, 360))).
FLIGHT_STATE_COLUMNS = (
    ("t_s", "t_s", 1.0),
    ("altitude_m", "h_m", 1.0),
    ("longitude_deg", "lon_rad", "lon"),
    ("latitude_deg", "lat_rad", "deg"),
    ("speed_mps", "v_mps", 1.0),
    ("flight_path_deg", "gamma_rad", "deg"),
    ("heading_deg", "psi_rad", "heading"),
    ("mass_kg", "m_kg", 1.0),
)
#: The CSV columns of an entry: (name in the table, array name, conversion).
TABLE_COLUMNS = (
    *FLIGHT_STATE_COLUMNS,
    ("alpha_deg", "alpha_rad", "deg"),
    ("bank_deg", "sigma_rad", "deg"),
    ("heat_rate_W_m2", "heat_rate_W_m2", 1.0),
    ("heat_load_J_m2", "heat_load_J_m2", 1.0),
    ("dynamic_pressure_Pa", "dynamic_pressure_Pa", 1.0),
    ("load_factor_g", "load_factor_g", 1.0),
    ("mach", "mach", 1.0),
)
# Optional arrays, written when the flight has them.
_OPTIONAL_COLUMNS = (
    ("geodetic_altitude_m", "geodetic_h_m", 1.0),
    ("geodetic_latitude_deg", "geodetic_lat_rad", "deg"),
    ("phase", "phase", 1.0),
)


def _convert(values: np.ndarray, how) -> np.ndarray:
    if how == "deg":
        return np.degrees(values)
    if how == "lon":
        return wrap_deg(np.degrees(values), -180.0)
    if how == "heading":
        return wrap_deg(np.degrees(values), 0.0)
    return values * how


def table_of(arrays: Mapping[str, Any], columns) -> dict[str, np.ndarray]:
    """The tidy table of ``arrays`` (``trajectory.npz`` names, SI, radians): for each
    ``(name, array name, conversion)`` of ``columns``, the converted column (float64)."""
    return {name: _convert(np.asarray(arrays[key], dtype=float), how) for name, key, how in columns}


#: The unit suffixes of ``summary.json`` keys (the longest that fits names the unit):
#: s, m, m/s, degrees, Pa, W/m², J/m², kg, multiples of g0, N, m², kg/m³, K, J/kg, s/m.
UNIT_SUFFIXES = ("_s", "_m", "_mps", "_deg", "_Pa", "_W_m2", "_J_m2", "_kg", "_g", "_N", "_m2", "_kg_m3", "_K", "_J_kg", "_s_m")


def unit_stem(key: str) -> str:
    """``key`` without its unit suffix (``peak_heat_rate_W_m2`` -> ``peak_heat_rate``)."""
    suffix = max((s for s in UNIT_SUFFIXES if key.endswith(s)), key=len, default="")
    return key[: len(key) - len(suffix)]


def end_state(arrays: Mapping[str, Any]) -> dict[str, float]:
    """The last point of ``arrays`` (``trajectory.npz`` names, SI, radians) as a
    ``summary.json`` ``final`` block: the ``trajectory.csv`` names and conversions
    (degrees, longitude in [-180, 180), heading in [0, 360)), for the columns the
    flight has."""
    return {name: float(_convert(np.asarray(arrays[key], dtype=float)[-1], how))
            for name, key, how in (*TABLE_COLUMNS, *_OPTIONAL_COLUMNS) if key in arrays}


def final_fields(arrays: Mapping[str, Any]) -> dict[str, Any]:
    """``final`` (:func:`end_state`) and the end values a reader looks for first:
    ``final_altitude_m``, ``final_speed_mps``, ``final_lat_deg``, ``final_lon_deg``,
    ``final_flight_path_deg``, ``final_heading_deg``."""
    end = end_state(arrays)
    return {
        "final": end,
        "final_altitude_m": end["altitude_m"],
        "final_speed_mps": end["speed_mps"],
        "final_lat_deg": end["latitude_deg"],
        "final_lon_deg": end["longitude_deg"],
        "final_flight_path_deg": end["flight_path_deg"],
        "final_heading_deg": end["heading_deg"],
    }


def peak_entry(arrays: Mapping[str, Any], key: str, value: Any = None, time_s: Any = None,
               column: str | None = None) -> dict[str, float | None]:
    """A peak with where it happened: ``{key: value, <stem>_time_s, <stem>_altitude_m}``
    (``<stem>`` is ``key`` without its unit). Without ``value`` and ``time_s`` the peak is
    the largest entry of ``arrays[column]``, at its saved time; with a ``time_s`` (an
    outcome's exact peak time, between saved points) the altitude is interpolated in
    ``arrays["t_s"], arrays["h_m"]``."""
    t = np.asarray(arrays["t_s"], dtype=float)
    h = np.asarray(arrays["h_m"], dtype=float)
    if value is None:
        x = np.asarray(arrays[column], dtype=float)
        k = int(np.argmax(x))
        value, time_s = float(x[k]), float(t[k])
    value = float(np.asarray(value))
    time_s = None if time_s is None else float(np.asarray(time_s))
    finite = time_s is not None and math.isfinite(time_s)
    stem = unit_stem(key)
    return {
        key: value,
        f"{stem}_time_s": time_s if finite else None,
        f"{stem}_altitude_m": float(np.interp(time_s, t, h)) if finite else None,
    }


#: Statuses that already say a flight failed: a non-finite value found in its saved arrays
#: leaves them as they are, and turns any other status into ``non_finite``.
_FAILED_STATUSES = ("non_finite", "solver_failure", "invalid_input")


def first_nonfinite(arrays: Mapping[str, Any]) -> dict[str, Any] | None:
    """The first saved point of a flight where a quantity is not finite, or None.

    Every array of ``arrays`` (``trajectory.npz`` names: the state, the controls, the loads,
    the Mach number, ...) is searched along the flight. The answer names the quantities
    under their ``trajectory.csv`` names (``altitude_m``, ``bank_deg``, ...; an array the
    table does not have under its own name): ``quantity`` the first of them in the
    table's column order (state, controls, loads), ``quantities`` all that are
    non-finite at that point, ``time_s`` its time (None where the time itself is not
    finite) and ``point_index`` its index in ``trajectory.npz``. Saved points are the
    resolution: quantities that go non-finite between two of them are reported together
    at the later one.
    """
    names = {key: name for name, key, _ in (*TABLE_COLUMNS, *_OPTIONAL_COLUMNS)}
    columns = [(names.get(key, key), np.asarray(value)) for key, value in arrays.items()]
    columns = [(name, v.astype(float)) for name, v in columns
               if v.ndim == 1 and (np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.complexfloating))]
    if not columns:
        return None
    n = min(v.shape[0] for _, v in columns)
    bad = np.stack([~np.isfinite(v[:n]) for _, v in columns])  # (columns, points)
    at = np.flatnonzero(bad.any(axis=0))
    if at.size == 0:
        return None
    k = int(at[0])
    quantities = [columns[i][0] for i in np.flatnonzero(bad[:, k])]
    t = float(np.asarray(arrays["t_s"], dtype=float)[k]) if "t_s" in arrays else math.nan
    return {"quantity": quantities[0], "quantities": quantities, "time_s": t if math.isfinite(t) else None,
            "point_index": k}


def statistics_in_degrees(statistics: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """``statistics`` (per column, :func:`~edla_jax.dispersion.describe` entries with
    ``percentile_intervals``) with every ``*_rad`` column in degrees under its ``*_deg``
    name. A longitude's (heading's) location values (mean, min, max, percentiles and
    their intervals) move by the one multiple of 360 that brings the mean into
    [-180, 180) ([0, 360)): wrapping each value alone would tear a footprint that
    straddles the antimeridian apart; the spread does not change."""
    out: dict[str, Any] = {}
    for name, entry in statistics.items():
        if not name.endswith("_rad"):
            out[name] = entry
            continue
        low = -180.0 if "lon" in name else 0.0 if "psi" in name else None
        mean = entry.get("mean")
        shift = 0.0
        if low is not None and mean is not None:
            mean_deg = math.degrees(mean)
            shift = wrap_deg(mean_deg, low) - mean_deg

        def convert(value, location):
            if isinstance(value, Mapping):
                return {k: convert(v, location) for k, v in value.items()}
            if isinstance(value, (list, tuple)):
                return [convert(v, location) for v in value]
            if value is None or isinstance(value, (bool, int)):
                return value
            return math.degrees(float(value)) + (shift if location else 0.0)

        out[name[: -len("_rad")] + "_deg"] = {
            k: (v if k == "count" else convert(v, k != "std")) for k, v in entry.items()
        }
    return out


def trajectory_summary(
    traj: Trajectory,
    status_names: Sequence[str] | None = None,
    radius_m: float | None = None,
) -> dict[str, Any]:
    """The ``summary.json`` fields that come from one trajectory, as plain Python values.

    Keys: ``final`` (:func:`end_state`: the end under the ``trajectory.csv`` names, in
    degrees, longitude in [-180, 180), heading in [0, 360)) and its
    :func:`final_fields`; ``peak_heat_rate_W_m2``, ``peak_load_factor_g``,
    ``peak_dynamic_pressure_Pa``, each with its ``<peak>_time_s`` and
    ``<peak>_altitude_m`` (:func:`peak_entry`); ``heat_load_J_m2``, ``t_final_s``,
    ``status`` (its name), ``status_code``, ``num_steps`` (solver steps),
    ``num_points`` (entries of ``trajectory.npz``), ``downrange_deg`` (great-circle angle from
    the first point to the last), ``nonfinite`` (:func:`first_nonfinite`: the first
    quantity that went non-finite and when, or None; with one, a status that is not
    already a failure becomes ``non_finite``, the event's status kept as
    ``nonfinite["status_of_flight"]``) and, where ``radius_m`` is given, ``downrange_m``
    (that angle times the radius). The caller adds ``wall_time_s`` and the resolved config.

    Args:
        traj: one trajectory.
        status_names: name of each status code; defaults to the trajectory statuses
            (:data:`edla_jax.simulation.STATUS_NAMES`).
        radius_m: planet radius for ``downrange_m``, m.
    """
    return outcome_summary(trajectory_arrays(traj), traj, status_names, radius_m)


def outcome_summary(
    arrays: Mapping[str, np.ndarray],
    outcome: Any,
    status_names: Sequence[str] | None = None,
    radius_m: float | None = None,
) -> dict[str, Any]:
    """:func:`trajectory_summary` of any flight: its ``trajectory.npz`` ``arrays`` (the
    last entry the end of the flight) and its outcome (an
    :class:`~edla_jax.simulation.AbstractOutcome`: status, peaks, heat load, steps)."""
    if status_names is None:
        from ..simulation import STATUS_NAMES

        status_names = STATUS_NAMES
    from ..models import great_circle_angle_rad
    from ..simulation import PEAK_QUANTITIES
    from ..simulation.jit_entry import jitted

    code = int(np.asarray(outcome.status))
    status = status_names[code] if 0 <= code < len(status_names) else f"unknown_{code}"
    nonfinite = first_nonfinite(arrays)
    if nonfinite is not None and status not in _FAILED_STATUSES and "non_finite" in status_names:
        # A value the in-flight check does not see (a control, a load, the Mach number)
        # went non-finite: the flight is not a success whatever event ended it.
        nonfinite["status_of_flight"] = status
        status = "non_finite"
        code = list(status_names).index(status)
    lat, lon = np.asarray(arrays["lat_rad"], dtype=float), np.asarray(arrays["lon_rad"], dtype=float)
    angle = float(jitted(great_circle_angle_rad)(float(lat[0]), float(lon[0]), float(lat[-1]), float(lon[-1])))
    summary: dict[str, Any] = {
        "status": status,
        "status_code": code,
        "t_final_s": float(np.asarray(arrays["t_s"])[-1]),
        **final_fields(arrays),
    }
    for quantity in PEAK_QUANTITIES:
        key = f"peak_{quantity}"
        summary.update(peak_entry(arrays, key, getattr(outcome, key), getattr(outcome, f"{unit_stem(key)}_time_s")))
    summary.update({
        "heat_load_J_m2": float(np.asarray(outcome.heat_load_J_m2)),
        "num_steps": int(np.asarray(outcome.num_steps)),
        "num_points": int(arrays["t_s"].shape[0]),
        "downrange_deg": math.degrees(angle),
        "nonfinite": nonfinite,
    })
    if radius_m is not None:
        summary["downrange_m"] = angle * float(np.asarray(radius_m))
    return summary


def _json_key(key: Any) -> str:
    """A mapping key as JSON's encoder writes it (``True`` -> ``"true"``, ``None`` ->
    ``"null"``, numbers by their repr), so that a file is the same whether or not its
    values needed converting; other keys by ``str``."""
    if key is None or isinstance(key, (bool, int)) or (isinstance(key, float) and math.isfinite(key)):
        return json.dumps(key)
    return str(key)


def to_jsonable(obj: Any) -> Any:
    """``obj`` with NumPy/JAX scalars and arrays turned into Python numbers and lists,
    tuples into lists, paths into strings, and NaN/inf into ``None``: strict JSON has no
    non-finite numbers, and other programs read these files."""
    if isinstance(obj, Mapping):
        return {_json_key(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (str, bool)) or obj is None:
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):  # np.float64 too (a float subclass): make it a plain float
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "__array__") or isinstance(obj, np.generic):
        value = np.asarray(obj)
        if value.dtype == bool:
            return value.tolist()
        if np.issubdtype(value.dtype, np.integer):
            return value.tolist()
        if np.issubdtype(value.dtype, np.floating):
            return to_jsonable(value.astype(float).tolist())
        if value.dtype.kind in "US":
            return value.tolist()
    raise TypeError(f"cannot write an object of type {type(obj).__name__} to JSON")


