"""Trajectory figures (PNG) from the ``trajectory.npz`` arrays.

The figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas,
never through ``pyplot``: no global figure registry, no GUI backend chosen behind the
user's back, nothing to close, and safe to call from a CLI, a notebook or a thread.

Every function takes the arrays of :func:`edla_jax.io.trajectory_arrays` (SI units)
and plots in engineering units (km, km/s, kW/m², g, kPa, degrees), labelled from the one
vocabulary of :mod:`edla_jax.plots.style`. The ground track is a map (East/North km about
the target, or the start without one, equal aspect, a graticule); the controls figure has
a panel only for the controls that vary, the schedule's nodes marked.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from .maps import draw_graticule, east_north_km, map_axes, mark_point, wrap_lon_deg
from .style import (LABELS, LIMIT_STYLE, MARKERS, QUANTITIES, PathFn, draw_figures, limit_label, new_figure,
                    save_figure)

__all__ = [
    "plot_trajectory",
    "plot_altitude_speed",
    "plot_time_histories",
    "plot_ground_track",
    "plot_controls",
    "schedule_nodes",
    "trajectory_figures",
]

#: The sphere radius (m) of a ground track drawn without the planet's: the Earth's mean.
DEFAULT_RADIUS_M = 6371.0e3
#: A control whose flown range (deg) is below this is constant: it gets no panel.
CONSTANT_TOLERANCE_DEG = 1e-6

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
    ax.plot(x[:1], y[:1], label="start", **MARKERS["start"])
    ax.plot(x[-1:], y[-1:], label="end", **MARKERS["end"])
    ax.legend(loc="best", fontsize="small")


def plot_altitude_speed(arrays: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Altitude (km) against speed (km/s), coloured by load factor and by heat rate."""
    h_km = _get(arrays, "h_m") / 1e3
    v_kms = _get(arrays, "v_mps") / 1e3
    fig = new_figure(12.0, 5.0)
    axes = fig.subplots(1, 2, sharey=True)
    for ax, (name, cmap) in zip(axes, (("load_factor_g", "viridis"), ("heat_rate_W_m2", "plasma"))):
        q = QUANTITIES[name]
        _coloured_line(ax, v_kms, h_km, _get(arrays, name) * q.scale, cmap, q.label, fig)
        ax.set_xlabel(LABELS["speed"])
        ax.set_title(f"altitude vs speed, coloured by {q.name}")
        ax.grid(True, alpha=0.4)
    axes[0].set_ylabel(LABELS["altitude"])
    fig.suptitle("Altitude–speed profile")
    save_figure(fig, path)


def plot_time_histories(
    arrays: Mapping[str, Any], path: str | os.PathLike[str], limits: Mapping[str, float] | None = None
) -> None:
    """Altitude, speed, heat rate, load factor and dynamic pressure against time, with
    dashed lines at the limits given (``max_heat_rate_W_m2``, ``max_load_factor_g``,
    ``max_dynamic_pressure_Pa``, SI), each legend with its value and unit."""
    limits = dict(limits or {})
    t = _get(arrays, "t_s")
    panels = (
        ("h_m", None),
        ("v_mps", None),
        ("heat_rate_W_m2", "max_heat_rate_W_m2"),
        ("load_factor_g", "max_load_factor_g"),
        ("dynamic_pressure_Pa", "max_dynamic_pressure_Pa"),
    )
    fig = new_figure(8.0, 11.0)
    axes = fig.subplots(len(panels), 1, sharex=True)
    for ax, (name, limit_key) in zip(axes, panels):
        q = QUANTITIES[name]
        ax.plot(t, _get(arrays, name) * q.scale, color="tab:blue", linewidth=1.5)
        limit = limits.get(limit_key) if limit_key else None
        if limit is not None and np.isfinite(limit):
            ax.axhline(float(limit) * q.scale, label=limit_label(limit, limit_key), **LIMIT_STYLE)
            ax.legend(loc="best", fontsize="small")
        ax.set_ylabel(q.label)
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel(LABELS["time"])
    fig.suptitle("Time histories")
    save_figure(fig, path)


def ground_track_figure(arrays: Mapping[str, Any], target: tuple[float, float] | None = None,
                        radius_m: float | None = None) -> Figure:
    """The ground track as a map: East/North (km) about the ``target = (latitude_deg,
    longitude_deg)`` (about the start without one), azimuthal equidistant on a sphere of
    ``radius_m`` (:data:`DEFAULT_RADIUS_M` if None), equal aspect, a graticule of
    meridians and parallels, the start, end and target marked with their longitude
    wrapped to [-180, 180)."""
    lon = _get(arrays, "lon_rad")
    lat = _get(arrays, "lat_rad")
    radius = float(radius_m) if radius_m else DEFAULT_RADIUS_M
    fig = new_figure(8.0, 7.0)
    ax = fig.subplots()
    if lon.size == 0:
        return fig
    if target is not None:
        lat0, lon0 = np.radians(float(target[0])), np.radians(float(target[1]))
        origin = "the target"
    else:
        lat0, lon0 = float(lat[0]), float(lon[0])
        origin = "the start"
    x, y = east_north_km(lon, lat, lon0, lat0, radius)
    lons, lats = lon, lat
    if target is not None:
        lons, lats = np.append(lon, lon0), np.append(lat, lat0)
    draw_graticule(ax, lon0, lat0, radius, lons, lats)
    ax.plot(x, y, color="tab:blue", linewidth=1.5, label="track")
    for k, kind in ((0, "start"), (-1, "end")):
        mark_point(ax, kind, x[k], y[k], np.degrees(lon[k]), np.degrees(lat[k]))
    if target is not None:
        mark_point(ax, "target", 0.0, 0.0, np.degrees(lon0), np.degrees(lat0))
    map_axes(ax, f"{origin} ({float(wrap_lon_deg(np.degrees(lon0))):.2f}°, {np.degrees(lat0):.2f}°)")
    ax.set_title("Ground track" + ("" if radius_m else f" (on a sphere of {radius / 1e3:.0f} km)"))
    ax.legend(loc="best", fontsize="small")
    return fig


def plot_ground_track(arrays: Mapping[str, Any], path: str | os.PathLike[str],
                      target: tuple[float, float] | None = None, radius_m: float | None = None) -> None:
    """Write :func:`ground_track_figure`."""
    save_figure(ground_track_figure(arrays, target, radius_m), path)


def _first_crossing(t: np.ndarray, x: np.ndarray, level: float) -> float | None:
    """The first time at which ``x(t)`` reaches ``level`` (linear between samples)."""
    d = x - level
    if d.size == 0 or not np.isfinite(d).any():
        return None
    if d[0] == 0.0:
        return float(t[0])
    sign = np.sign(d)
    idx = np.flatnonzero(sign[:-1] * sign[1:] <= 0)
    if idx.size == 0:
        return None
    i = int(idx[0])
    if d[i + 1] == d[i]:
        return float(t[i])
    return float(t[i] + (t[i + 1] - t[i]) * d[i] / (d[i] - d[i + 1]))


def schedule_nodes(arrays: Mapping[str, Any], controls: Mapping[str, Any] | None,
                   planet: Mapping[str, Any] | None = None, skip: tuple[str, ...] = ()) -> dict:
    """Where the flight passed the nodes of its schedules: ``{"alpha_rad" | "sigma_rad":
    (t_s, values_deg)}``, from the config's resolved ``[controls]`` table (``independent``,
    ``span``, ``alpha_deg`` / ``bank_deg`` with ``values``, ``lower``, ``upper``). The
    nodes are evenly spaced over the span in the independent variable; in ``speed`` or
    ``energy`` (``planet`` gives ``mu_m3_s2`` and ``radius_m``) a node is placed at the
    first time the flight reaches it. Nodes the flight never reaches are left out, as is
    every control named in ``skip`` (e.g. ``"sigma_rad"`` when guidance commands the
    bank)."""
    if not controls:
        return {}
    t = _get(arrays, "t_s")
    independent = controls.get("independent", "time")
    span = controls.get("span") or (0.0, float(t[-1]) if t.size else 0.0)
    if independent == "speed":
        x = _get(arrays, "v_mps")
    elif independent == "energy":
        if not planet or planet.get("mu_m3_s2") is None or planet.get("radius_m") is None:
            return {}
        x = 0.5 * _get(arrays, "v_mps") ** 2 - float(planet["mu_m3_s2"]) / (float(planet["radius_m"]) + _get(arrays, "h_m"))
    else:
        x = t
    out = {}
    for key, name in (("alpha_deg", "alpha_rad"), ("bank_deg", "sigma_rad")):
        table = controls.get(key)
        if name in skip or not table or len(table.get("values", ())) < 2:
            continue
        values = np.clip(np.asarray(table["values"], dtype=float), table.get("lower", -np.inf), table.get("upper", np.inf))
        positions = np.linspace(float(span[0]), float(span[1]), values.size)
        times, kept = [], []
        for pos, value in zip(positions, values):
            when = _first_crossing(t, x, float(pos))
            if when is not None and t.size and t[0] - 1e-9 <= when <= t[-1] + 1e-9:
                times.append(when)
                kept.append(value)
        if times:
            out[name] = (np.asarray(times), np.asarray(kept))
    return out


def controls_figure(arrays: Mapping[str, Any], nodes: Mapping[str, Any] | None = None) -> Figure:
    """Angle of attack and bank angle (degrees) against time: a panel for each control
    that varies over the flight (a constant one is named in the title instead; with
    neither varying, the bank panel alone), with the schedule's ``nodes``
    (:func:`schedule_nodes`) marked."""
    t = _get(arrays, "t_s")
    nodes = dict(nodes or {})
    controls = (("alpha_rad", LABELS["angle_of_attack"], "angle of attack"),
                ("sigma_rad", LABELS["bank_angle"], "bank angle"))
    varying, constant = [], []
    for name, axis_label, what in controls:
        deg = np.degrees(_get(arrays, name))
        finite = deg[np.isfinite(deg)]
        if finite.size > 1 and float(np.ptp(finite)) > CONSTANT_TOLERANCE_DEG:
            varying.append((name, axis_label, deg))
        else:
            constant.append(f"{what} constant at {float(finite[0]) if finite.size else float('nan'):.4g}°")
    if not varying:
        name, axis_label, _ = controls[1]
        varying.append((name, axis_label, np.degrees(_get(arrays, name))))
    fig = new_figure(8.0, 2.0 + 2.6 * len(varying))
    axes = np.atleast_1d(fig.subplots(len(varying), 1, sharex=True))
    for ax, (name, axis_label, deg) in zip(axes, varying):
        ax.plot(t, deg, color="tab:blue", linewidth=1.5, label="flown")
        if name in nodes:
            t_nodes, v_nodes = nodes[name]
            ax.plot(t_nodes, v_nodes, label=f"schedule nodes ({len(t_nodes)})", zorder=5, **MARKERS["nodes"])
            ax.legend(loc="best", fontsize="small")
        ax.set_ylabel(axis_label)
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel(LABELS["time"])
    fig.suptitle("Controls" + (f" ({'; '.join(constant)})" if constant else ""))
    return fig


def plot_controls(arrays: Mapping[str, Any], path: str | os.PathLike[str], nodes: Mapping[str, Any] | None = None) -> None:
    """Write :func:`controls_figure`."""
    save_figure(controls_figure(arrays, nodes), path)


def plot_trajectory(
    arrays: Mapping[str, Any], out_path_fn: PathFn, limits: Mapping[str, float] | None = None,
    target: tuple[float, float] | None = None, config: Mapping[str, Any] | None = None,
    guided: bool = False, nodes: Mapping[str, Any] | None = None, part: tuple[int, int] | None = None,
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
        target: optional ``(latitude_deg, longitude_deg)``: the ground track's origin, marked.
        config: optional resolved config (``summary.json["config"]``): the planet's radius
            of the ground track and the schedule nodes marked on the controls.
        guided: the bank was commanded by guidance: its schedule's nodes are not marked.
        nodes: the nodes to mark on the controls (:func:`schedule_nodes`' form), in
            place of the config's (e.g. an optimisation's optimal nodes).
        part: ``(k, n)``: only the figures of that part (:func:`~edla_jax.plots.style.of_part`).
    """
    return draw_figures(trajectory_figures(arrays, limits, target, config, guided, nodes), out_path_fn, part)


def trajectory_figures(
    arrays: Mapping[str, Any], limits: Mapping[str, float] | None = None,
    target: tuple[float, float] | None = None, config: Mapping[str, Any] | None = None,
    guided: bool = False, nodes: Mapping[str, Any] | None = None,
) -> list[tuple[str, Callable[[str | os.PathLike[str]], None]]]:
    """:func:`plot_trajectory`'s figures, in its order: ``(file name, draw)`` pairs, where
    ``draw(path)`` writes that figure (for a caller that draws them among its own)."""
    config = config or {}
    planet = config.get("planet") or {}
    if nodes is None:
        nodes = schedule_nodes(arrays, config.get("controls"), planet, skip=("sigma_rad",) if guided else ())
    figures = (
        ("altitude_speed.png", plot_altitude_speed, {}),
        ("time_histories.png", plot_time_histories, {"limits": limits}),
        ("ground_track.png", plot_ground_track, {"target": target, "radius_m": planet.get("radius_m")}),
        ("controls.png", plot_controls, {"nodes": nodes}),
    )
    return [(name, functools.partial(draw, arrays, **kwargs)) for name, draw, kwargs in figures]
