"""Result files: trajectory arrays, run summaries and atomic writes (DESIGN.md, "Interfaces").

Three pieces, all on the host side of the jit boundary (plain NumPy and Python objects):

* :func:`trajectory_arrays` turns a :class:`~edla_jax.simulate.Trajectory` into the
  ``trajectory.npz`` arrays: the flown grid points followed by the exact final state (at
  the event), so the last entry is the end of the flight and not the last grid point.
* :func:`trajectory_summary` gives the ``summary.json`` fields that come from one
  trajectory (the CLI adds ``wall_time_s`` and the resolved config), as plain Python
  numbers that :mod:`json` can write.
* :class:`ResultWriter` writes a run's files into a hidden folder next to the output
  folder and moves them into place only when the whole ``with`` block has succeeded:
  a run that fails or is stopped (Ctrl-C) leaves either all its files or none.
"""

from __future__ import annotations

import csv
import json
import math
import os
import secrets
import shutil
import signal
import threading
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the simulation layer pulls in diffrax; io only needs its field names
    from .simulate import Trajectory

__all__ = [
    "TRAJECTORY_ARRAY_NAMES",
    "STATE_COLUMNS",
    "trajectory_arrays",
    "trajectory_summary",
    "great_circle_angle_rad",
    "to_jsonable",
    "ResultWriter",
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
        traj: a single (not batched) trajectory from :func:`edla_jax.simulate.simulate`.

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


def great_circle_angle_rad(lon1_rad: float, lat1_rad: float, lon2_rad: float, lat2_rad: float) -> float:
    """Central angle between two points of a sphere, rad (haversine form: accurate for
    the short arcs of a landing error as well as for long ranges)."""
    dlat = lat2_rad - lat1_rad
    dlon = lon2_rad - lon1_rad
    a = math.sin(dlat / 2.0) ** 2 + math.cos(lat1_rad) * math.cos(lat2_rad) * math.sin(dlon / 2.0) ** 2
    return 2.0 * math.asin(min(1.0, math.sqrt(max(0.0, a))))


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
    (that angle times the radius). The CLI adds ``wall_time_s`` and the resolved config.

    Args:
        traj: one trajectory.
        status_names: name of each status code; defaults to
            :data:`edla_jax.simulate.STATUS_NAMES`.
        radius_m: planet radius for ``downrange_m``, m.
    """
    if status_names is None:
        from .simulate import STATUS_NAMES

        status_names = STATUS_NAMES
    arrays = trajectory_arrays(traj)
    final = {name: float(values[-1]) for name, values in arrays.items()}
    code = int(np.asarray(traj.status))
    status = status_names[code] if 0 <= code < len(status_names) else f"unknown_{code}"
    angle = great_circle_angle_rad(
        float(arrays["lon_rad"][0]), float(arrays["lat_rad"][0]), final["lon_rad"], final["lat_rad"]
    )
    summary: dict[str, Any] = {
        "status": status,
        "status_code": code,
        "t_final_s": final["t_s"],
        "final": final,
        "peak_heat_rate_W_m2": float(np.asarray(traj.peak_heat_rate_W_m2)),
        "heat_load_J_m2": float(np.asarray(traj.heat_load_J_m2)),
        "peak_load_factor_g": float(np.asarray(traj.peak_load_factor_g)),
        "peak_dynamic_pressure_Pa": float(np.asarray(traj.peak_dynamic_pressure_Pa)),
        "num_steps": int(np.asarray(traj.num_steps)),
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


class _DeferInterrupt:
    """Hold SIGINT while the finished files are moved into place, then deliver it: the
    move is the one moment where an interrupt would leave a half-updated folder."""

    def __enter__(self):
        self._pending = False
        # Python handlers can only be set from the main thread, and one installed from C
        # (getsignal -> None) could not be restored afterwards.
        self._active = (
            threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is not None
        )
        if self._active:
            self._previous = signal.getsignal(signal.SIGINT)
            signal.signal(signal.SIGINT, self._hold)
        return self

    def _hold(self, signum, frame):
        self._pending = True

    def __exit__(self, *exc):
        if self._active:
            signal.signal(signal.SIGINT, self._previous)
            if self._pending:
                raise KeyboardInterrupt
        return False


class ResultWriter:
    """Write a run's result files atomically: all of them or none.

    Every file goes into a hidden temporary folder beside ``out_dir`` (same file
    system, so the final move is a rename). When the ``with`` block ends normally the
    files are moved into ``out_dir`` (created if needed; files of the same name are
    replaced, others left alone). When it ends with an exception — a bad config, a
    ``KeyboardInterrupt`` — the temporary folder is deleted, ``out_dir`` is not touched,
    and the exception goes on. Temporary folders left by a killed process are cleared
    by the next writer of the same ``out_dir``.

    Example::

        with ResultWriter(out) as w:
            w.write_npz("trajectory.npz", trajectory_arrays(traj))
            w.write_json("summary.json", summary)
            plot_trajectory(arrays, w.path)

    Names are paths relative to ``out_dir`` (subfolders allowed, no ``..``).
    """

    def __init__(self, out_dir: str | os.PathLike[str]):
        # resolve(): through a symlinked out_dir to the real folder, so the temporary
        # folder is on the same file system as the files' destination.
        self.out_dir = Path(out_dir).resolve()
        self._tmp: Path | None = None
        self._written: list[str] = []
        self._made_parents: list[Path] = []

    # -- lifecycle -------------------------------------------------------------------
    def __enter__(self) -> ResultWriter:
        if self._tmp is not None:
            raise RuntimeError("ResultWriter is already open")
        if self.out_dir.exists() and not self.out_dir.is_dir():
            raise NotADirectoryError(f"{self.out_dir} exists and is not a folder")
        parent = self.out_dir.parent
        # Remember the folders made here, to take them away again if the run fails.
        self._made_parents = [p for p in (parent, *parent.parents) if not p.exists()]
        parent.mkdir(parents=True, exist_ok=True)
        self._clear_stale(parent)
        self._tmp = self._make_tmp(parent)
        self._written = []
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        tmp, self._tmp = self._tmp, None
        if tmp is None:
            return False
        if exc_type is not None:
            shutil.rmtree(tmp, ignore_errors=True)
            for folder in self._made_parents:  # innermost first; only if still empty
                try:
                    folder.rmdir()
                except OSError:
                    break
            return False
        try:
            with _DeferInterrupt():
                self._commit(tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return False

    @property
    def _prefix(self) -> str:
        return f".{self.out_dir.name}.partial-"

    def _make_tmp(self, parent: Path) -> Path:
        # Not tempfile.mkdtemp: its folder is private (0700), and when out_dir does not
        # exist yet this folder *becomes* out_dir, so it gets the ordinary umask.
        for _ in range(100):
            tmp = parent / f"{self._prefix}{os.getpid()}-{secrets.token_hex(4)}"
            try:
                tmp.mkdir()
            except FileExistsError:
                continue
            return tmp
        raise FileExistsError(f"could not create a temporary folder in {parent}")

    def _clear_stale(self, parent: Path) -> None:
        for entry in parent.glob(f"{self._prefix}*"):
            pid_text = entry.name[len(self._prefix) :].split("-", 1)[0]
            if pid_text.isdigit() and not _pid_alive(int(pid_text)):
                shutil.rmtree(entry, ignore_errors=True)

    def _commit(self, tmp: Path) -> None:
        if not self.out_dir.exists():
            # One rename publishes the whole folder at once.
            os.replace(tmp, self.out_dir)
            return
        for name in self._written:
            if not (tmp / name).exists():  # a path() asked for but never written
                continue
            dest = self.out_dir / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp / name, dest)

    # -- writing ---------------------------------------------------------------------
    @property
    def written(self) -> list[str]:
        """Names written so far, in order."""
        return list(self._written)

    def path(self, name: str) -> Path:
        """Temporary path for ``name`` (for writers such as ``Figure.savefig``); the file
        found there on a successful exit is moved to ``out_dir / name``."""
        if self._tmp is None:
            raise RuntimeError("ResultWriter is not open: use it in a `with` block")
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts or not rel.parts:
            raise ValueError(f"result file name must be a relative path inside the output folder, got {name!r}")
        key = rel.as_posix()
        if key not in self._written:
            self._written.append(key)
        target = self._tmp / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

    def final_path(self, name: str) -> Path:
        """Where ``name`` will be once the writer has closed successfully."""
        return self.out_dir / name

    def write_npz(self, name: str, arrays: Mapping[str, Any], compressed: bool = False) -> Path:
        """Write ``{name: array}`` as a NumPy ``.npz`` archive (JAX arrays converted)."""
        data = {str(k): np.asarray(v) for k, v in arrays.items()}
        save = np.savez_compressed if compressed else np.savez
        # A file object stops NumPy from appending ".npz" to a name that lacks it.
        with open(self.path(name), "wb") as f:
            save(f, **data)
        return self.final_path(name)

    def write_json(self, name: str, obj: Any) -> Path:
        """Write ``obj`` as indented JSON (see :func:`to_jsonable` for the conversions)."""
        text = json.dumps(to_jsonable(obj), indent=2, allow_nan=False)
        return self.write_text(name, text + "\n")

    def write_csv(self, name: str, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
        """Write a CSV file: one header row, then ``rows`` (numbers written with full
        precision, NumPy/JAX scalars converted)."""
        with open(self.path(name), "w", newline="", encoding="utf-8") as f:
            out = csv.writer(f)
            out.writerow(list(header))
            for row in rows:
                out.writerow([_csv_cell(v) for v in row])
        return self.final_path(name)

    def write_text(self, name: str, text: str) -> Path:
        """Write a UTF-8 text file."""
        with open(self.path(name), "w", encoding="utf-8") as f:
            f.write(text)
        return self.final_path(name)


def _csv_cell(value: Any) -> Any:
    if isinstance(value, (str, bool, int)) or value is None:
        return value
    if isinstance(value, float):
        return repr(float(value))  # shortest round-trip form, also for np.float64
    if hasattr(value, "__array__") or isinstance(value, np.generic):
        item = np.asarray(value)
        if item.ndim == 0:
            return _csv_cell(item.item())
    return value


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True
