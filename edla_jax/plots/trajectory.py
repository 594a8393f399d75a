"""Trajectory figures (PNG) from the ``trajectory.npz`` arrays.

The figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas,
never through ``pyplot``: no global figure registry, no GUI backend chosen behind the
user's back, nothing to close, and safe to call from a CLI, a notebook or a thread.

Every function takes the arrays of :func:`edla_jax.io.trajectory_arrays` (SI units)
and plots in engineering units (km, km/s, kW/m^2, g, kPa, degrees).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from .style import LIMIT_STYLE, PathFn, new_figure, save_figure

__all__ = [
    "plot_trajectory",
    "plot_altitude_speed",
    "plot_time_histories",
    "plot_ground_track",
    "plot_controls",
]

def _get(arrays: Mapping[str, Any], name: str) -> np.ndarray:
    return np.asarray(arrays[name], dtype=float)


def _coloured_line(ax, x: np.ndarray, y: np.ndarray, c: np.ndarray, cmap: str, label: str, fig: Figure) -> None:
    """A line through (x, y) coloured by c: one segment per interval, with the mean of
    its end values (one LineCollection: fast for thousands of points)."""
    points = np.column_stack([x, y])
    if len(points) >= 2:
        segments = np.stack([points[:-1], points[1:]], axis=1)
        colours = 0.5 * (c[:-1] + c[1:])
        lc = LineCollection(segments, cmap=cmap, linewidths=2.0)
        lc.set_array(np.ma.masked_invalid(colours))
        finite = colours[np.isfinite(colours)]
        if finite.size:
            lo, hi = float(finite.min()), float(finite.max())
            # A constant colour value (e.g. zero heat rate) still needs a non-empty range.
            lc.set_clim(lo, hi if hi > lo else lo + 1.0)
        ax.add_collection(lc)
        ax.autoscale_view()
        fig.colorbar(lc, ax=ax, label=label)
    else:
        ax.plot(x, y, "o")
    ax.plot(x[:1], y[:1], "o", color="tab:green", label="start")
    ax.plot(x[-1:], y[-1:], "s", color="tab:red", label="end")
    ax.legend(loc="best", fontsize="small")


def plot_altitude_speed(arrays: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Altitude (km) against speed (km/s), coloured by load factor and by heat rate."""
    h_km = _get(arrays, "h_m") / 1e3
    v_kms = _get(arrays, "v_mps") / 1e3
    fig = new_figure(12.0, 5.0)
    axes = fig.subplots(1, 2, sharey=True)
    for ax, (name, scale, label, cmap) in zip(
        axes,
        (
            ("load_factor_g", 1.0, "load factor (g)", "viridis"),
            ("heat_rate_W_m2", 1e-3, "heat rate (kW/m$^2$)", "plasma"),
        ),
    ):
        _coloured_line(ax, v_kms, h_km, _get(arrays, name) * scale, cmap, label, fig)
        ax.set_xlabel("speed (km/s)")
        ax.set_title(f"altitude vs speed, coloured by {label.split(' (')[0]}")
        ax.grid(True, alpha=0.4)
    axes[0].set_ylabel("altitude (km)")
    fig.suptitle("Altitude–speed profile")
    save_figure(fig, path)


def plot_time_histories(
    arrays: Mapping[str, Any], path: str | os.PathLike[str], limits: Mapping[str, float] | None = None
) -> None:
    """Altitude, speed, heat rate, load factor and dynamic pressure against time, with
    dashed lines at the limits given (``max_heat_rate_W_m2``, ``max_load_factor_g``,
    ``max_dynamic_pressure_Pa``, SI)."""
    limits = dict(limits or {})
    t = _get(arrays, "t_s")
    panels = (
        ("h_m", 1e-3, "altitude (km)", None),
        ("v_mps", 1e-3, "speed (km/s)", None),
        ("heat_rate_W_m2", 1e-3, "heat rate (kW/m$^2$)", "max_heat_rate_W_m2"),
        ("load_factor_g", 1.0, "load factor (g)", "max_load_factor_g"),
        ("dynamic_pressure_Pa", 1e-3, "dynamic pressure (kPa)", "max_dynamic_pressure_Pa"),
    )
    fig = new_figure(8.0, 11.0)
    axes = fig.subplots(len(panels), 1, sharex=True)
    for ax, (name, scale, label, limit_key) in zip(axes, panels):
        ax.plot(t, _get(arrays, name) * scale, color="tab:blue", linewidth=1.5)
        limit = limits.get(limit_key) if limit_key else None
        if limit is not None and np.isfinite(limit):
            ax.axhline(float(limit) * scale, label=f"limit {float(limit) * scale:.4g}", **LIMIT_STYLE)
            ax.legend(loc="best", fontsize="small")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Time histories")
    save_figure(fig, path)


def plot_ground_track(arrays: Mapping[str, Any], path: str | os.PathLike[str],
                      target: tuple[float, float] | None = None) -> None:
    """Latitude against longitude (degrees), start and end marked, and the
    ``target = (latitude_deg, longitude_deg)`` where one is given. Longitude is unwrapped
    so a track crossing the antimeridian stays one line."""
    lon = np.degrees(np.unwrap(_get(arrays, "lon_rad")))
    lat = np.degrees(_get(arrays, "lat_rad"))
    fig = new_figure(8.0, 6.0)
    ax = fig.subplots()
    ax.plot(lon, lat, color="tab:blue", linewidth=1.5)
    for k, marker, colour, what in ((0, "o", "tab:green", "start"), (-1, "s", "tab:red", "end")):
        lon_label = (lon[k] + 180.0) % 360.0 - 180.0  # the label in [-180, 180)
        label = f"{what} (lon {lon_label:.2f}°, lat {lat[k]:.2f}°)"
        ax.plot(lon[k], lat[k], marker, color=colour, markersize=8, label=label)
    if target is not None and lon.size:
        t_lat, t_lon = (float(x) for x in target)
        t_lon = lon[-1] + (t_lon - lon[-1] + 180.0) % 360.0 - 180.0  # on the track's unwrapped branch
        label = f"target (lon {(t_lon + 180.0) % 360.0 - 180.0:.2f}°, lat {t_lat:.2f}°)"
        ax.plot(t_lon, t_lat, "*", color="k", markersize=14, markerfacecolor="gold", label=label)
    ax.set_xlabel("longitude (deg)")
    ax.set_ylabel("latitude (deg)")
    ax.set_title("Ground track")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small")
    save_figure(fig, path)


def plot_controls(arrays: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Angle of attack and bank angle (degrees) against time."""
    t = _get(arrays, "t_s")
    fig = new_figure(8.0, 5.5)
    axes = fig.subplots(2, 1, sharex=True)
    panels = (("alpha_rad", "angle of attack (deg)"), ("sigma_rad", "bank angle (deg)"))
    for ax, (name, label) in zip(axes, panels):
        ax.plot(t, np.degrees(_get(arrays, name)), color="tab:blue", linewidth=1.5)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Controls")
    save_figure(fig, path)


def plot_trajectory(
    arrays: Mapping[str, Any], out_path_fn: PathFn, limits: Mapping[str, float] | None = None,
    target: tuple[float, float] | None = None,
) -> list[str]:
    """Write the trajectory figures and return their file names.

    Files: ``altitude_speed.png``, ``time_histories.png``, ``ground_track.png``,
    ``controls.png``.

    Args:
        arrays: the ``trajectory.npz`` arrays (SI).
        out_path_fn: maps a file name to the path to save it at (e.g.
            :meth:`edla_jax.io.ResultWriter.path`, or ``lambda n: out_dir / n``).
        limits: optional ``max_heat_rate_W_m2``, ``max_load_factor_g``,
            ``max_dynamic_pressure_Pa`` (SI), drawn as dashed lines on the time histories.
        target: optional ``(latitude_deg, longitude_deg)`` marked on the ground track.
    """
    figures = (
        ("altitude_speed.png", plot_altitude_speed, {}),
        ("time_histories.png", plot_time_histories, {"limits": limits}),
        ("ground_track.png", plot_ground_track, {"target": target}),
        ("controls.png", plot_controls, {}),
    )
    written = []
    for name, draw, kwargs in figures:
        draw(arrays, out_path_fn(name), **kwargs)
        written.append(name)
    return written
