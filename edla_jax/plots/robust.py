"""Figures of a robust ``edla-jax optimise`` (matplotlib, Agg canvas).

On the fresh validation samples, the nominal-optimal and the robust-optimal schedules
side by side:

* ``robust_miss_distribution.png``: the miss distance's empirical distribution function
  (log scale on the exceedance side) and histogram, the objective's percentile marked;
* ``robust_loads.png``: histograms of the peak load factor and the peak heat rate with
  their thresholds and limits;
* ``robust_footprint.png``: landing points about the target (km north/east);
* ``robust_controls.png``: both bank (and alpha) schedules;
* ``robust_convergence.png``: the robust SQP's objective and worst violation.
"""

from __future__ import annotations

import numpy as np

from .maps import east_north_km, map_axes
from .style import LABELS, MARKERS, QUANTITIES, label_miss_distribution, new_figure, save_figure

_COLOURS = {"nominal": "tab:orange", "robust": "tab:blue"}


def plot_miss(result, path) -> None:
    v, s = result.validation, result.summary
    fig = new_figure(11.0, 4.5)
    ax1, ax2 = fig.subplots(1, 2)
    objective = s["robust"]["objective"]
    for name in ("nominal", "robust"):
        x = np.sort(np.asarray(v[f"{name}_miss_distance_m"], dtype=float)) / 1e3
        n = x.size
        val = s["validation"][name]
        ax1.semilogy(x, 1.0 - np.arange(n) / n, color=_COLOURS[name],
                     label=f"{name} schedule: {objective} = {val['objective'] / 1e3:.2f} km")
        ax2.hist(x, bins=60, alpha=0.5, color=_COLOURS[name], label=f"{name}")
        ax2.axvline(val["objective"] / 1e3, color=_COLOURS[name], ls="--")
    label_miss_distribution(ax1, ax2)
    fig.suptitle(f"Miss distance on {s['validation']['samples']} fresh samples (seed {s['validation']['seed']})")
    save_figure(fig, path)


def plot_loads(result, path) -> None:
    v = result.validation
    fig = new_figure(11.0, 4.5)
    axes = fig.subplots(1, 2)
    items = tuple((key, QUANTITIES[key].scale, QUANTITIES[key].label) for key in ("peak_load_factor_g", "peak_heat_rate_W_m2"))
    cons = result.limits
    for ax, (key, unit, label) in zip(axes, items):
        for name in ("nominal", "robust"):
            x = np.asarray(v[f"{name}_{key}"], dtype=float) * unit
            ax.hist(x[np.isfinite(x)], bins=60, alpha=0.5, color=_COLOURS[name], label=name)
        for cname, c in cons.items():
            if c.outcome != key:
                continue
            q = QUANTITIES[key]
            if c.statistic == "exceedance":
                text = f"{cname}: P(> {c.threshold * q.scale:.6g} {q.unit}) <= {c.limit:g}"
                line = c.threshold
            else:
                text, line = f"{cname} (limit {c.limit * q.scale:.6g} {q.unit})", c.limit
            ax.axvline(line * unit, color="k", ls="--", label=text)
        ax.set_xlabel(label)
        ax.set_ylabel(LABELS["samples"])
        ax.legend(fontsize=7)
        ax.grid(True, alpha=0.3)
    fig.suptitle("Peak loads on the fresh samples")
    save_figure(fig, path)


def plot_footprint(result, path) -> None:
    v, s = result.validation, result.summary
    target = s["robust"].get("target_deg")
    fig = new_figure(7.5, 6.5)
    ax = fig.subplots()
    lat_c = lon_c = None
    radius = float(((s.get("config") or {}).get("planet") or {}).get("radius_m") or 6371.0e3)
    for name in ("nominal", "robust"):
        lat = np.asarray(v[f"{name}_final_latitude_deg"], dtype=float)
        lon = np.asarray(v[f"{name}_final_longitude_deg"], dtype=float)
        if lat_c is None:
            lat_c, lon_c = (target if target else (float(np.nanmedian(lat)), float(np.nanmedian(lon))))
        east, north = east_north_km(np.radians(lon), np.radians(lat), np.radians(lon_c), np.radians(lat_c), radius)
        ax.scatter(east, north, s=2, alpha=0.4, color=_COLOURS[name], label=name, rasterized=True)
    if target:
        ax.plot(0.0, 0.0, label="target", zorder=5, **MARKERS["target"])
    map_axes(ax, f"{'the target' if target else 'the median landing'} ({lon_c:.3f}°, {lat_c:.3f}°)")
    ax.grid(True, alpha=0.3)
    legend = ax.legend()
    for handle in legend.legend_handles:
        if hasattr(handle, "set_sizes"):  # the scatters' tiny points, drawn readable
            handle.set_sizes([25.0])
    ax.set_title("Landing points on the fresh samples")
    save_figure(fig, path)


def plot_controls(result, path) -> None:
    c = result.controls
    fig = new_figure(8.0, 4.5)
    ax = fig.subplots()
    for name in ("nominal", "robust"):
        t = c[f"{name}_bank_node_positions_s"]
        ax.plot(t, c[f"{name}_bank_nodes_deg"], "o-", color=_COLOURS[name], label=f"{name}-optimal bank nodes")
    ax.set_xlabel(LABELS["time"])
    ax.set_ylabel(LABELS["bank_angle"])
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(f"Bank schedules ({str(c['interpolation'])} interpolation between the nodes)")
    save_figure(fig, path)


def plot_convergence(result, path) -> None:
    h = np.asarray(result.history, dtype=float)
    if h.size == 0:
        return
    cols = result.history_header
    fig = new_figure(8.0, 4.5)
    ax = fig.subplots()
    it = h[:, cols.index("iteration")]
    ax.semilogy(it, np.abs(h[:, cols.index("objective")]), label="|objective| (scaled)")
    ax.semilogy(it, np.maximum(h[:, cols.index("worst_violation")], 1e-16), label="worst scaled violation")
    ax.semilogy(it, np.maximum(h[:, cols.index("grad_norm")], 1e-16), label="KKT residual")
    ax.set_xlabel(LABELS["sqp_iteration"])
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title("Robust optimisation")
    save_figure(fig, path)


def plot_robust(result, path_of) -> None:
    """Write every robust figure; ``path_of(name)`` gives each file's path."""
    plot_miss(result, path_of("robust_miss_distribution.png"))
    plot_loads(result, path_of("robust_loads.png"))
    plot_footprint(result, path_of("robust_footprint.png"))
    plot_controls(result, path_of("robust_controls.png"))
    plot_convergence(result, path_of("robust_convergence.png"))
