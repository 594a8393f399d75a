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

import math
import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the simulation layer pulls in diffrax; io only needs its field names
    from ..simulation import Trajectory

__all__ = [
    "STATE_COLUMNS",
    "TRAJECTORY_ARRAY_NAMES",
    "outcome_summary",
    "to_jsonable",
    "trajectory_arrays",
    "trajectory_summary",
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


def _wrap_deg(angle_deg: float, low_deg: float) -> float:
    """``angle_deg`` moved into ``[low_deg, low_deg + 360)``."""
    return (angle_deg - low_deg) % 360.0 + low_deg


def trajectory_summary(
    traj: Trajectory,
    status_names: Sequence[str] | None = None,
    radius_m: float | None = None,
) -> dict[str, Any]:
    """The ``summary.json`` fields that come from one trajectory, as plain Python values.

    Keys: ``final`` (the end state under the ``trajectory.npz`` names, SI),
    ``peak_heat_rate_W_m2``, ``heat_load_J_m2``, ``peak_load_factor_g``,
    ``peak_dynamic_pressure_Pa``, ``t_final_s``, ``status`` (its name), ``status_code``,
    ``num_steps`` (solver steps), ``num_points`` (entries of ``trajectory.npz``), and
    for reading by eye ``final_altitude_km``, ``final_speed_mps``, ``final_lat_deg``,
    ``final_lon_deg`` (in [-180, 180)), ``final_flight_path_deg``,
    ``final_heading_deg`` (in [0, 360)), ``downrange_deg`` (great-circle angle from
    the first point to the last) and, where ``radius_m`` is given, ``downrange_m``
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
    final = {name: float(np.asarray(values)[-1]) for name, values in arrays.items()}
    code = int(np.asarray(outcome.status))
    status = status_names[code] if 0 <= code < len(status_names) else f"unknown_{code}"
    from ..models import great_circle_angle_rad

    angle = float(great_circle_angle_rad(
        float(arrays["lat_rad"][0]), float(arrays["lon_rad"][0]), final["lat_rad"], final["lon_rad"]
    ))
    summary: dict[str, Any] = {
        "status": status,
        "status_code": code,
        "t_final_s": final["t_s"],
        "final": final,
        "peak_heat_rate_W_m2": float(np.asarray(outcome.peak_heat_rate_W_m2)),
        "heat_load_J_m2": float(np.asarray(outcome.heat_load_J_m2)),
        "peak_load_factor_g": float(np.asarray(outcome.peak_load_factor_g)),
        "peak_dynamic_pressure_Pa": float(np.asarray(outcome.peak_dynamic_pressure_Pa)),
        "num_steps": int(np.asarray(outcome.num_steps)),
        "num_points": int(arrays["t_s"].shape[0]),
        "final_altitude_km": final["h_m"] / 1000.0,
        "final_speed_mps": final["v_mps"],
        "final_lat_deg": math.degrees(final["lat_rad"]),
        # The state's angles accumulate (a track can pass the antimeridian, a heading can
        # turn past North); the degrees are wrapped to the ranges a reader expects.
        "final_lon_deg": _wrap_deg(math.degrees(final["lon_rad"]), -180.0),
        "final_flight_path_deg": math.degrees(final["gamma_rad"]),
        "final_heading_deg": _wrap_deg(math.degrees(final["psi_rad"]), 0.0),
        "downrange_deg": math.degrees(angle),
    }
    if radius_m is not None:
        summary["downrange_m"] = angle * float(np.asarray(radius_m))
    return summary


def to_jsonable(obj: Any) -> Any:
    """``obj`` with NumPy/JAX scalars and arrays turned into Python numbers and lists,
    tuples into lists, paths into strings, and NaN/inf into ``None``: strict JSON has no
    non-finite numbers, and other programs read these files."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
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


