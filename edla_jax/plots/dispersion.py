"""Dispersion figures (PNG) from the ``samples.npz`` arrays and ``summary.json``.

Agg canvas on :class:`matplotlib.figure.Figure` objects (:mod:`edla_jax.plots.style`):
the landing footprint as a map (East/North km about the target, or the nominal landing
point, or the footprint's centre; equal aspect; a graticule), the landings as points or,
for large samples, as a hexagonal density, with the highest-density contours holding
50/90/99 % of them and the 3-sigma ellipse, each legend with the fraction of landings
inside; the altitude–speed envelope (percentile bands), histograms of the peak loads with
their limits, convergence of the key statistics with the sample count, and histograms of
the dispersed inputs. Only successful samples enter the statistics plots; failures are
marked on the footprint where they have a position.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .maps import draw_graticule, east_north_km, map_axes, mark_point, wrap_lon_deg
from .style import (
    LABELS,
    LIMIT_STYLE,
    PERCENTILE_STYLES,
    QUANTITIES,
    PathFn,
    draw_figures,
    limit_label,
    new_figure,
    save_figure,
)

__all__ = [
    "HEXBIN_ABOVE",
    "DENSITY_CONTOURS",
    "density_contour_levels",
    "ellipse_points",
    "footprint_figure",
    "load_histograms_figure",
    "convergence_figure",
    "plot_convergence",
    "plot_dispersion",
    "plot_envelope",
    "scatter_landing_points",
    "plot_footprint",
    "plot_inputs",
    "plot_load_histograms",
    "running_statistics",
]

#: Above this many successful landings the footprint draws their density (hexagonal bins)
#: instead of one dot each: at 10^5 dots the scatter saturates into a blob.
HEXBIN_ABOVE = 2000
#: The fractions of the landings (percent) held by the footprint's highest-density contours.
DENSITY_CONTOURS = (50.0, 90.0, 99.0)
#: Histogram panels: the samples' outcome and its limit key in the summary's ``exceedance``.
_HIST = (
    ("peak_heat_rate_W_m2", "max_heat_rate_W_m2"),
    ("peak_load_factor_g", "max_load_factor_g"),
    ("heat_load_J_m2", "max_heat_load_J_m2"),
    ("peak_dynamic_pressure_Pa", "max_dynamic_pressure_Pa"),
)
#: A limit beyond the data by more than this many data ranges is not drawn as a line
#: (it would squash the histogram into one bar); an arrow at the edge points to it.
_LIMIT_REACH = 0.5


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


def scatter_landing_points(ax, x, y, ok, size: float = 3.0, hexbin_above: int = HEXBIN_ABOVE, fig=None) -> None:
    """The landing points on ``ax``: the successes as dots (as a hexagonal-bin density,
    log colour scale, above ``hexbin_above`` of them), the failures (where finite) as red
    crosses, each labelled with its count."""
    x, y, ok = np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.asarray(ok, dtype=bool)
    n_ok = int(ok.sum())
    if n_ok > hexbin_above:
        cells = ax.hexbin(x[ok], y[ok], gridsize=70, bins="log", mincnt=1, cmap="Blues", linewidths=0.0,
                          label=f"successful ({n_ok}), density", rasterized=True)
        if fig is not None:
            fig.colorbar(cells, ax=ax, label="landings per cell", shrink=0.8)
    else:
        ax.scatter(x[ok], y[ok], s=size, alpha=0.4, color="tab:blue", label=f"successful ({n_ok})", rasterized=True)
    bad = ~ok & np.isfinite(x) & np.isfinite(y)
    if bad.any():
        ax.scatter(x[bad], y[bad], s=4 * size, marker="x", color="tab:red", label=f"failed ({int(bad.sum())})")


def _density_grid(x: np.ndarray, y: np.ndarray, cells: int = 120):
    """A smoothed 2-D histogram of the points: the grid's centres, the density on it
    (Gaussian kernel of Scott's bandwidth along each axis) and the cells' edges."""
    from scipy.ndimage import gaussian_filter

    factor = x.size ** (-1.0 / 6.0)  # Scott's factor in two dimensions
    edges, widths = [], []
    for v in (x, y):
        width = factor * float(np.std(v))  # the kernel's standard deviation on this axis
        # Each axis its own range: a footprint hundreds of km long and tens wide keeps
        # its width resolved; three kernel widths of margin hold the smoothed tails.
        pad = 0.05 * float(np.ptp(v)) + 3.0 * width
        edges.append(np.linspace(v.min() - pad, v.max() + pad, cells + 1))
        widths.append(width)
    ex, ey = edges
    counts, _, _ = np.histogram2d(x, y, bins=(ex, ey))
    sigma = [max(w / (e[1] - e[0]), 0.5) for w, e in zip(widths, edges)]
    density = gaussian_filter(counts, sigma=sigma, mode="constant")
    return 0.5 * (ex[1:] + ex[:-1]), 0.5 * (ey[1:] + ey[:-1]), density, ex, ey


def density_contour_levels(x, y, fractions=DENSITY_CONTOURS, cells: int = 120) -> dict:
    """Highest-density contours of the points ``(x, y)``: for each percentage ``p`` of
    ``fractions`` the density level whose region holds ``p`` % of the points, and the
    fraction (0..1) of the points inside that region as drawn (the density at each point
    read off the same grid the contour is drawn from).

    The density is a smoothed histogram on a grid along the points' principal axes (so
    that a narrow, inclined footprint is not blurred across its width), mapped back to
    ``(x, y)``. Returns ``{"x", "y"`` (the grid's points, 2-D, as ``Axes.contour`` takes
    them) ``, "density"`` (same shape) ``, "levels": {p: (level, inside_fraction)}}``; an
    empty dict for fewer than 10 points or a degenerate spread."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size < 10 or np.ptp(x) <= 0.0 or np.ptp(y) <= 0.0:
        return {}
    centre = np.array([x.mean(), y.mean()])
    _, axes = np.linalg.eigh(np.cov(np.stack([x, y])))
    u, w = ((np.column_stack([x, y]) - centre) @ axes).T  # the points along the principal axes
    if np.ptp(u) <= 0.0 or np.ptp(w) <= 0.0:
        return {}
    cu, cw, density, eu, ew = _density_grid(u, w, cells)
    iu = np.clip(np.searchsorted(eu, u, side="right") - 1, 0, cu.size - 1)
    iw = np.clip(np.searchsorted(ew, w, side="right") - 1, 0, cw.size - 1)
    at_points = density[iu, iw]
    levels = {}
    for p in fractions:
        level = float(np.quantile(at_points, 1.0 - p / 100.0))
        levels[p] = (level, float(np.mean(at_points >= level)))
    gu, gw = np.meshgrid(cu, cw, indexing="ij")
    gx = centre[0] + axes[0, 0] * gu + axes[0, 1] * gw
    gy = centre[1] + axes[1, 0] * gu + axes[1, 1] * gw
    return {"x": gx, "y": gy, "density": density, "levels": levels}


def _fitted_ellipse(x: np.ndarray, y: np.ndarray, n_sigma: float = 3.0, n: int = 200):
    """The ``n_sigma`` ellipse of the points' mean and covariance: outline (n, 2),
    semi-axes (a >= b), the fraction of points inside."""
    pts = np.column_stack([x, y])
    centre = pts.mean(axis=0)
    cov = np.cov(pts.T)
    w, v = np.linalg.eigh(cov)
    t = np.linspace(0.0, 2.0 * np.pi, n)
    outline = (v @ (n_sigma * np.sqrt(np.clip(w, 0.0, None))[:, None] * np.stack([np.cos(t), np.sin(t)]))).T + centre
    d = pts - centre
    m2 = np.einsum("ij,jk,ik->i", d, np.linalg.pinv(cov), d)
    a, b = n_sigma * np.sqrt(np.clip(w[::-1], 0.0, None))
    return outline, float(a), float(b), float(np.mean(m2 <= n_sigma**2)), centre


def _inside_polygon(x: np.ndarray, y: np.ndarray, poly: np.ndarray) -> np.ndarray:
    from matplotlib.path import Path

    return Path(poly).contains_points(np.column_stack([x, y]))


def footprint_figure(samples: Mapping[str, Any], summary: Mapping[str, Any], *,
                     target: tuple[float, float] | None = None, nominal: tuple[float, float] | None = None,
                     ellipse_outline_deg: np.ndarray | None = None, radius_m: float | None = None,
                     hexbin_above: int = HEXBIN_ABOVE) -> Figure:
    """The landing footprint as a map.

    East/North (km) about the ``target`` (``(latitude_deg, longitude_deg)``), else about
    the ``nominal`` landing point, else about the landings' mean; azimuthal equidistant on
    a sphere of ``radius_m`` (default ``summary["config"]["planet"]["radius_m"]``), equal
    aspect, a graticule. The successful landings as dots (a hexagonal-bin density above
    ``hexbin_above``), the failures as crosses; the 50/90/99 % highest-density contours
    (:func:`density_contour_levels`) and the 3-sigma ellipse, each legend with the
    fraction of landings inside it; the ellipse's semi-axes named. The ellipse is the
    summary's (``ellipse_outline_deg``, (points, 2) longitude/latitude deg, as
    :meth:`~edla_jax.jobs.DispersionResult.footprint_outline_deg` gives, with the
    summary's ``footprint`` semi-axes and inside fraction), or without one the ellipse of
    the landings' mean and covariance in the map plane. The target and the nominal
    landing point are marked where given.
    """
    ok = np.asarray(samples["success"], dtype=bool)
    lon = np.radians(np.asarray(samples["landing_lon_deg"], dtype=float))
    lat = np.radians(np.asarray(samples["landing_lat_deg"], dtype=float))
    if radius_m is None:
        radius_m = float((((summary.get("config") or {}).get("planet") or {}).get("radius_m")) or 6371.0e3)
    finite_ok = ok & np.isfinite(lon) & np.isfinite(lat)
    if target is not None:
        lat0, lon0, origin = np.radians(target[0]), np.radians(target[1]), "the target"
    elif nominal is not None:
        lat0, lon0, origin = np.radians(nominal[0]), np.radians(nominal[1]), "the nominal landing"
    elif finite_ok.any():
        # The mean direction of the landings (safe across the antimeridian).
        p = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])[:, finite_ok].mean(axis=1)
        lat0, lon0, origin = float(np.arctan2(p[2], np.hypot(p[0], p[1]))), float(np.arctan2(p[1], p[0])), "the mean landing"
    else:
        lat0, lon0, origin = 0.0, 0.0, "(0°, 0°)"
    x, y = east_north_km(lon, lat, lon0, lat0, radius_m)
    fig = new_figure(8.5, 7.5)
    ax = fig.subplots()
    if finite_ok.any():
        draw_graticule(ax, lon0, lat0, radius_m, np.append(lon[finite_ok], lon0), np.append(lat[finite_ok], lat0))
    scatter_landing_points(ax, x, y, ok, hexbin_above=hexbin_above, fig=fig)
    xo, yo = x[finite_ok], y[finite_ok]
    contours = density_contour_levels(xo, yo)
    for p, (level, inside) in sorted(contours.get("levels", {}).items(), reverse=True):
        style = PERCENTILE_STYLES.get(f"{p:g}", dict(color="k", linestyle="-"))
        ax.contour(contours["x"], contours["y"], contours["density"], levels=[level], colors=[style["color"]],
                   linestyles=[style["linestyle"]], linewidths=1.3)
        ax.plot([], [], linewidth=1.3, label=f"{p:g} % highest-density contour ({100 * inside:.1f} % inside)", **style)
    ell = summary.get("footprint") or {}
    n_sigma = float(ell.get("n_sigma") or 3.0)
    if ellipse_outline_deg is not None and ell.get("semi_major_m") is not None:
        outline = np.radians(np.asarray(ellipse_outline_deg, dtype=float))
        ex, ey = east_north_km(outline[:, 0], outline[:, 1], lon0, lat0, radius_m)
        a_km, b_km = ell["semi_major_m"] / 1e3, ell["semi_minor_m"] / 1e3
        inside = ell.get("inside_fraction")
        if inside is None:
            inside = float(np.mean(_inside_polygon(xo, yo, np.column_stack([ex, ey])))) if xo.size else float("nan")
        centre = np.mean(np.column_stack([ex, ey])[:-1], axis=0)
    elif xo.size >= 3:
        outline, a_km, b_km, inside, centre = _fitted_ellipse(xo, yo, n_sigma)
        ex, ey = outline[:, 0], outline[:, 1]
    else:
        ex = None
    if ex is not None:
        ax.plot(ex, ey, color="k", linewidth=1.5,
                label=f"{n_sigma:g}σ ellipse, semi-axes {a_km:.3g} × {b_km:.3g} km ({100 * inside:.1f} % inside)")
        ax.plot([centre[0]], [centre[1]], "k+", markersize=12, label="ellipse centre (mean landing)")
    if nominal is not None:
        nx, ny = east_north_km(np.radians(nominal[1]), np.radians(nominal[0]), lon0, lat0, radius_m)
        mark_point(ax, "nominal", float(nx), float(ny), nominal[1], nominal[0], "nominal landing")
    if target is not None:
        mark_point(ax, "target", 0.0, 0.0, target[1], target[0])
    map_axes(ax, f"{origin} ({float(wrap_lon_deg(np.degrees(lon0))):.2f}°, {np.degrees(lat0):.2f}°)")
    ax.set_title(f"Landing footprint ({int(ok.sum())} successful of {ok.size} samples)")
    ax.legend(loc="best", fontsize="small")
    return fig


def plot_footprint(samples: Mapping[str, Any], summary: Mapping[str, Any], path, **kwargs) -> None:
    """Write :func:`footprint_figure` (its keyword arguments pass through)."""
    save_figure(footprint_figure(samples, summary, **kwargs), path)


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
    ax.set_xlabel(LABELS["speed"])
    ax.set_ylabel(LABELS["altitude"])
    ax.set_title("Altitude-speed envelope (successful samples)")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small")
    save_figure(fig, path)


def load_histograms_figure(samples: Mapping[str, Any], summary: Mapping[str, Any]) -> Figure:
    """Histograms of the peak loads and heat load, the 99.87 % percentile dotted and the
    limits (``summary["exceedance"]``) dashed with their value, unit and exceedance
    probability. A limit beyond the data by more than half their range is not drawn as a
    line, which would squash the histogram into a bar: an arrow at the axes' edge names it."""
    ok = np.asarray(samples["success"], dtype=bool)
    exceedance = summary.get("exceedance") or {}
    fig = new_figure(10.0, 7.5)
    axes = fig.subplots(2, 2).ravel()
    for ax, (name, limit_key) in zip(axes, _HIST):
        q = QUANTITIES[name] if name in QUANTITIES else QUANTITIES[limit_key]
        x = np.asarray(samples[name], dtype=float)[ok] * q.scale
        x = x[np.isfinite(x)]
        if x.size:
            ax.hist(x, bins=60, color="tab:blue", alpha=0.8)
            ax.axvline(np.percentile(x, 99.87), color="k", linestyle=":", label=f"99.87 %: {np.percentile(x, 99.87):.4g} {q.unit}")
        if limit_key in exceedance:
            ex = exceedance[limit_key]
            text = f"{limit_label(ex['limit'], limit_key)} (P = {ex['probability']:.2g})"
            limit = float(ex["limit"]) * q.scale
            lo, hi = (float(x.min()), float(x.max())) if x.size else (limit, limit)
            reach = _LIMIT_REACH * max(hi - lo, 1e-12 * max(abs(hi), 1.0))
            if x.size == 0 or lo - reach <= limit <= hi + reach:
                ax.axvline(limit, label=text, **LIMIT_STYLE)
            else:
                right = limit > hi
                ax.annotate(text + (" →" if right else ""), xy=(0.99 if right else 0.01, 0.6), xycoords="axes fraction",
                            ha="right" if right else "left", va="center", fontsize="small", color=LIMIT_STYLE["color"],
                            arrowprops=dict(arrowstyle="->", color=LIMIT_STYLE["color"]),
                            xytext=(0.99 if right else 0.01, 0.75), textcoords="axes fraction",
                            gid="limit_beyond_axes")
        ax.set_xlabel(q.label)
        ax.set_ylabel(LABELS["samples"])
        ax.grid(True, alpha=0.4)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize="small")
    fig.suptitle("Peak loads (successful samples)")
    return fig


def plot_load_histograms(samples: Mapping[str, Any], summary: Mapping[str, Any], path) -> None:
    """Write :func:`load_histograms_figure`."""
    save_figure(load_histograms_figure(samples, summary), path)


def convergence_figure(samples: Mapping[str, Any]) -> Figure:
    """Running mean and 1/50/99 % percentiles of the key outcomes against the sample
    count, each percentile in its own colour and dash (:data:`PERCENTILE_STYLES`)."""
    ok = np.asarray(samples["success"], dtype=bool)
    panels = ("peak_heat_rate_W_m2", "peak_load_factor_g", "heat_load_J_m2", "downrange_m")
    fig = new_figure(10.0, 7.5)
    axes = fig.subplots(2, 2).ravel()
    for ax, name in zip(axes, panels):
        q = QUANTITIES[name]
        x = np.asarray(samples[name], dtype=float)[ok] * q.scale
        conv = running_statistics(x)
        if conv["n"]:
            ax.semilogx(conv["n"], conv["mean"], color="k", linewidth=1.5, label="mean")
            for p in ("1", "50", "99"):
                ax.semilogx(conv["n"], conv["percentiles"][p], linewidth=1.2, label=f"{p} %", **PERCENTILE_STYLES[p])
            ax.legend(loc="best", fontsize="small")
        ax.set_xlabel(LABELS["successful_samples"])
        ax.set_ylabel(q.label)
        ax.grid(True, alpha=0.4, which="both")
    fig.suptitle("Convergence of the statistics with the sample count")
    return fig


def plot_convergence(samples: Mapping[str, Any], path) -> None:
    """Write :func:`convergence_figure`."""
    save_figure(convergence_figure(samples), path)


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


def plot_dispersion(samples: Mapping[str, Any], summary: Mapping[str, Any], out_path_fn: PathFn, *,
                    target: tuple[float, float] | None = None, nominal: tuple[float, float] | None = None,
                    ellipse_outline_deg: np.ndarray | None = None, part: tuple[int, int] | None = None) -> list[str]:
    """Every dispersion figure; ``out_path_fn(name)`` gives where to write each
    (e.g. :meth:`edla_jax.io.ResultWriter.path`). ``target`` and ``nominal``
    (``(latitude_deg, longitude_deg)``) and the footprint ellipse's outline go to
    :func:`footprint_figure`. ``part``: ``(k, n)``, only the figures of that part
    (:func:`~edla_jax.plots.style.of_part`). Returns the names written."""
    footprint = dict(target=target, nominal=nominal, ellipse_outline_deg=ellipse_outline_deg)
    figures = (
        ("footprint.png", lambda p: plot_footprint(samples, summary, p, **footprint)),
        ("envelope.png", lambda p: plot_envelope(samples, p)),
        ("load_histograms.png", lambda p: plot_load_histograms(samples, summary, p)),
        ("convergence.png", lambda p: plot_convergence(samples, p)),
        ("inputs.png", lambda p: plot_inputs(samples, summary, p)),
    )
    return draw_figures(figures, out_path_fn, part)
