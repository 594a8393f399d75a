"""Dispersion figures (PNG) from the ``samples.npz`` arrays and ``summary.json``.

Agg canvas on :class:`matplotlib.figure.Figure` objects (:mod:`edla_jax.plots.style`):
footprint scatter with its 3-sigma ellipse, altitude–speed envelope (percentile bands),
histograms of the peak loads with their limits, convergence of the key statistics with
the sample count, and histograms of the dispersed inputs. Only successful samples enter
the statistics plots; failures are marked on the footprint where they have a position.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .style import LIMIT_STYLE, PathFn, new_figure, save_figure

__all__ = [
    "plot_convergence",
    "plot_dispersion",
    "plot_envelope",
    "scatter_landing_points",
    "plot_footprint",
    "plot_inputs",
    "plot_load_histograms",
    "running_statistics",
]
_HIST = (
    ("peak_heat_rate_W_m2", 1e-3, "peak heat rate (kW/m$^2$)", "max_heat_rate_W_m2"),
    ("peak_load_factor_g", 1.0, "peak load factor (g)", "max_load_factor_g"),
    ("heat_load_J_m2", 1e-6, "heat load (MJ/m$^2$)", "max_heat_load_J_m2"),
    ("peak_dynamic_pressure_Pa", 1e-3, "peak dynamic pressure (kPa)", "max_dynamic_pressure_Pa"),
)


def ellipse_points(ellipse: dict, n: int = 200) -> np.ndarray:
    """(n, 2) points of the ellipse's boundary in (downrange, crossrange), m."""
    cov = np.asarray(ellipse["covariance_m2"])
    w, v = np.linalg.eigh(cov)
    t = np.linspace(0.0, 2.0 * np.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)])
    pts = v @ (ellipse["n_sigma"] * np.sqrt(np.clip(w, 0.0, None))[:, None] * circle)
    return (pts + np.array([[ellipse["centre_downrange_m"]], [ellipse["centre_crossrange_m"]]])).T


def running_statistics(x: np.ndarray, percentiles=(1.0, 50.0, 99.0), points: int = 30) -> dict:
    """Running mean, std and percentiles of ``x`` over its first n samples, at ``points``
    log-spaced n (for the convergence plot)."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 2:
        return {"n": [], "mean": [], "std": [], "percentiles": {}}
    ns = np.unique(np.geomspace(min(10, n), n, points).astype(int))
    ns = ns[ns >= 2]
    out = {"n": ns.tolist(), "mean": [], "std": [], "percentiles": {f"{p:g}": [] for p in percentiles}}
    for k in ns:
        head = x[:k]
        out["mean"].append(float(head.mean()))
        out["std"].append(float(head.std(ddof=1)))
        for p in percentiles:
            out["percentiles"][f"{p:g}"].append(float(np.percentile(head, p)))
    return out


def scatter_landing_points(ax, x, y, ok, size: float = 3.0) -> None:
    """The landing points on ``ax``: the successes as dots, the failures (where finite) as
    red crosses, each labelled with its count."""
    ax.scatter(x[ok], y[ok], s=size, alpha=0.4, color="tab:blue", label=f"successful ({int(ok.sum())})", rasterized=True)
    bad = ~ok & np.isfinite(x) & np.isfinite(y)
    if bad.any():
        ax.scatter(x[bad], y[bad], s=4 * size, marker="x", color="tab:red", label=f"failed ({int(bad.sum())})")


def plot_footprint(samples: Mapping[str, Any], summary: Mapping[str, Any], path) -> None:
    """Landing points in (downrange, crossrange) km with the 3-sigma ellipse."""
    ok = np.asarray(samples["success"], dtype=bool)
    d = np.asarray(samples["downrange_m"]) / 1e3
    c = np.asarray(samples["crossrange_m"]) / 1e3
    fig = new_figure(8.0, 6.5)
    ax = fig.subplots()
    scatter_landing_points(ax, d, c, ok)
    ell = summary.get("footprint", {})
    if ell.get("semi_major_m") is not None:
        pts = ellipse_points(ell) / 1e3
        ax.plot(pts[:, 0], pts[:, 1], color="k", linewidth=1.5,
                label=f"3$\\sigma$ ellipse {ell['semi_major_m'] / 1e3:.2f} x {ell['semi_minor_m'] / 1e3:.2f} km, "
                      f"{ell['orientation_deg']:.1f}$^\\circ$")
        ax.plot(ell["centre_downrange_m"] / 1e3, ell["centre_crossrange_m"] / 1e3, "k+", markersize=12)
    ax.set_xlabel("downrange from the entry point (km)")
    ax.set_ylabel("crossrange, right of the entry heading (km)")
    ax.set_title("Landing footprint")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small")
    save_figure(fig, path)


def plot_envelope(samples: Mapping[str, Any], path) -> None:
    """Altitude at each speed level: median and 1-99 % / 0.13-99.87 % bands."""
    ok = np.asarray(samples["success"], dtype=bool)
    h = np.asarray(samples["envelope_altitude_m"], dtype=float)[ok]
    v = np.asarray(samples["envelope_speed_mps"], dtype=float) / 1e3
    fig = new_figure(8.0, 6.0)
    ax = fig.subplots()
    if h.shape[0] > 0:
        crossed = np.isfinite(h).any(axis=0)
        hh, vv = h[:, crossed], v[crossed]

        def q(p):
            return np.nanpercentile(hh, p, axis=0) / 1e3

        if vv.size:
            ax.fill_between(vv, q(0.13), q(99.87), color="tab:blue", alpha=0.2, label="0.13-99.87 %")
            ax.fill_between(vv, q(1.0), q(99.0), color="tab:blue", alpha=0.35, label="1-99 %")
            ax.plot(vv, q(50.0), color="tab:blue", linewidth=1.5, label="median")
    ax.set_xlabel("speed (km/s)")
    ax.set_ylabel("altitude (km)")
    ax.set_title("Altitude-speed envelope (successful samples)")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small")
    save_figure(fig, path)


def plot_load_histograms(samples: Mapping[str, Any], summary: Mapping[str, Any], path) -> None:
    """Histograms of the peak loads and heat load, limits dashed, 99.87 % dotted."""
    ok = np.asarray(samples["success"], dtype=bool)
    limits = {k: v["limit"] for k, v in (summary.get("exceedance") or {}).items()}
    fig = new_figure(10.0, 7.5)
    axes = fig.subplots(2, 2).ravel()
    for ax, (name, scale, label, limit_key) in zip(axes, _HIST):
        x = np.asarray(samples[name], dtype=float)[ok] * scale
        if x.size:
            ax.hist(x, bins=60, color="tab:blue", alpha=0.8)
            ax.axvline(np.percentile(x, 99.87), color="k", linestyle=":", label="99.87 %")
        if limit_key in limits:
            ex = summary["exceedance"][limit_key]
            ax.axvline(limits[limit_key] * scale, label=f"limit (P = {ex['probability']:.2g})", **LIMIT_STYLE)
        ax.set_xlabel(label)
        ax.set_ylabel("samples")
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best", fontsize="small")
    fig.suptitle("Peak loads (successful samples)")
    save_figure(fig, path)


def plot_convergence(samples: Mapping[str, Any], path) -> None:
    """Running mean and 1/50/99 % percentiles of the key outcomes against sample count."""
    ok = np.asarray(samples["success"], dtype=bool)
    panels = (*_HIST[:3], ("downrange_m", 1e-3, "downrange (km)", None))
    fig = new_figure(10.0, 7.5)
    axes = fig.subplots(2, 2).ravel()
    for ax, (name, scale, label, _) in zip(axes, panels):
        x = np.asarray(samples[name], dtype=float)[ok] * scale
        conv = running_statistics(x)
        if conv["n"]:
            ax.semilogx(conv["n"], conv["mean"], color="k", label="mean")
            for p, style in (("1", "--"), ("50", "-"), ("99", "--")):
                ax.semilogx(conv["n"], conv["percentiles"][p], linestyle=style, color="tab:blue", label=f"{p} %")
        ax.set_xlabel("successful samples")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.4, which="both")
        ax.legend(loc="best", fontsize="small")
    fig.suptitle("Convergence of the statistics with the sample count")
    save_figure(fig, path)


def plot_inputs(samples: Mapping[str, Any], summary: Mapping[str, Any], path) -> None:
    """Histograms of the dispersed inputs (config units)."""
    keys = list((summary.get("inputs") or {}).keys())
    if not keys:
        return
    cols = min(3, len(keys))
    rows = -(-len(keys) // cols)
    fig = new_figure(3.6 * cols, 2.8 * rows)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax, key in zip(axes, keys):
        ax.hist(np.asarray(samples[key], dtype=float), bins=50, color="tab:green", alpha=0.8)
        ax.set_xlabel(key, fontsize="small")
        ax.grid(True, alpha=0.4)
    for ax in axes[len(keys):]:
        ax.set_visible(False)
    fig.suptitle("Dispersed inputs")
    save_figure(fig, path)


def plot_dispersion(samples: Mapping[str, Any], summary: Mapping[str, Any], out_path_fn: PathFn) -> list[str]:
    """Every dispersion figure; ``out_path_fn(name)`` gives where to write each
    (e.g. :meth:`edla_jax.io.ResultWriter.path`). Returns the names written."""
    figures = (
        ("footprint.png", lambda p: plot_footprint(samples, summary, p)),
        ("envelope.png", lambda p: plot_envelope(samples, p)),
        ("load_histograms.png", lambda p: plot_load_histograms(samples, summary, p)),
        ("convergence.png", lambda p: plot_convergence(samples, p)),
        ("inputs.png", lambda p: plot_inputs(samples, summary, p)),
    )
    for name, fn in figures:
        fn(out_path_fn(name))
    return [name for name, _ in figures]
