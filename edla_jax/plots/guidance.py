"""Guided-flight figures (PNG): the bank command against the bank flown, and for a guided
dispersion the landing points about the target, the bank histories of a few samples and
the miss-distance histogram.

Agg canvases on :class:`matplotlib.figure.Figure` objects (:mod:`edla_jax.plots.style`).
The functions take plain arrays and dicts (SI): a guided flight's per-cycle history
(``guidance_history.csv``'s columns: ``t_s``, ``command_rad``, ``bank_rad``,
``density_ratio``, ``lift_drag_ratio``, ...), a dispersion's ``samples.npz`` arrays (the
guided columns ``miss_m``, ``miss_downrange_m``, ``miss_crossrange_m``) and its
``summary.json``, and the re-flown samples' histories (``guidance_histories.npz``, one
row per sample, NaN after each flight's end).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .dispersion import scatter_landing_points
from .style import LABELS, MARKERS, PathFn, draw_figures, label, new_figure, save_figure

__all__ = [
    "MISS_CIRCLES",
    "plot_bank_command",
    "plot_bank_histories",
    "plot_guided_dispersion",
    "plot_guided_footprint",
    "plot_miss_histogram",
]

#: Percentiles of the miss distance drawn as circles about the target.
MISS_CIRCLES = (50.0, 90.0, 99.0)
_CIRCLE_STYLES = ("-", "--", ":")


def _deg(values) -> np.ndarray:
    return np.degrees(np.asarray(values, dtype=float))


def plot_bank_command(history: Mapping[str, Any], path, summary: Mapping[str, Any] | None = None) -> None:
    """Bank command and bank flown (deg) against time, and the law's density and L/D
    estimates, per guidance cycle."""
    t = np.asarray(history["t_s"], dtype=float)
    fig = new_figure(9.0, 7.0)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(2, 1))
    top.step(t, _deg(history["command_rad"]), where="post", color="tab:orange", linewidth=1.2, label="command")
    top.plot(t, _deg(history["bank_rad"]), color="tab:blue", linewidth=1.5, label="flown (at each cycle)")
    top.axhline(0.0, color="0.5", linewidth=0.8)
    top.set_ylabel(LABELS["bank_angle"])
    top.grid(True, alpha=0.4)
    top.legend(loc="best", fontsize="small")
    for name, label, colour in (("density_ratio", "density ratio", "tab:green"),
                                ("lift_drag_ratio", "L/D ratio", "tab:purple")):
        if name in history:
            bottom.plot(t, np.asarray(history[name], dtype=float), color=colour, linewidth=1.2, label=label)
    bottom.axhline(1.0, color="0.5", linewidth=0.8)
    bottom.set_xlabel(LABELS["time"])
    bottom.set_ylabel("estimate / onboard model")
    bottom.grid(True, alpha=0.4)
    bottom.legend(loc="best", fontsize="small")
    title = "Guided flight: bank command and response"
    g = (summary or {}).get("guidance") or {}
    if g.get("miss_m") is not None:
        title += f" (miss {g['miss_m'] / 1e3:.3g} km, {g.get('reversals', 0)} reversals)"
    fig.suptitle(title)
    save_figure(fig, path)


def plot_guided_footprint(samples: Mapping[str, Any], summary: Mapping[str, Any], path) -> None:
    """Landing points relative to the target (km, downrange along the final heading and
    crossrange to its right), the target marked, and circles at the 50/90/99 % miss."""
    ok = np.asarray(samples["success"], dtype=bool)
    d = np.asarray(samples["miss_downrange_m"], dtype=float) / 1e3
    c = np.asarray(samples["miss_crossrange_m"], dtype=float) / 1e3
    miss = np.asarray(samples["miss_m"], dtype=float)[ok] / 1e3
    fig = new_figure(8.0, 7.0)
    ax = fig.subplots()
    scatter_landing_points(ax, c, d, ok, size=4.0, fig=fig)
    angle = np.linspace(0.0, 2.0 * np.pi, 256)
    if miss.size:
        for p, style in zip(MISS_CIRCLES, _CIRCLE_STYLES):
            r = float(np.percentile(miss, p))
            ax.plot(r * np.sin(angle), r * np.cos(angle), color="k", linestyle=style, linewidth=1.0,
                    label=f"{p:g} % of misses within {r:.3g} km")
    ax.plot(0.0, 0.0, label="target", zorder=5, **MARKERS["target"])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(label("crossrange, right of the final heading", "km"))
    ax.set_ylabel(label("downrange, beyond the target", "km"))
    law = ((summary.get("guidance") or {}).get("law") or "guided").replace("_", " ")
    ax.set_title(f"Guided landing footprint ({law})")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small")
    save_figure(fig, path)


def plot_bank_histories(histories: Mapping[str, Any], path) -> None:
    """Bank command (dashed) and bank flown (solid) against time of the re-flown samples."""
    fig = new_figure(9.0, 6.0)
    ax = fig.subplots()
    index = np.asarray(histories.get("sample_index", []))
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink")
    for k, sample in enumerate(index):
        t = np.asarray(histories["t_s"][k], dtype=float)
        flown = np.isfinite(t)
        colour = colours[k % len(colours)]
        miss = histories["miss_m"][k] if "miss_m" in histories else np.nan
        ax.step(t[flown], _deg(histories["command_rad"][k])[flown], where="post", color=colour, linestyle="--",
                linewidth=0.9, alpha=0.8)
        ax.plot(t[flown], _deg(histories["bank_rad"][k])[flown], color=colour, linewidth=1.4,
                label=f"sample {int(sample)} (miss {miss / 1e3:.3g} km)")
    ax.axhline(0.0, color="0.5", linewidth=0.8)
    ax.set_xlabel(LABELS["time"])
    ax.set_ylabel(LABELS["bank_angle"])
    ax.set_title("Bank histories of dispersed samples (solid: flown, dashed: command)")
    ax.grid(True, alpha=0.4)
    if index.size:
        ax.legend(loc="best", fontsize="small")
    save_figure(fig, path)


def plot_miss_histogram(samples: Mapping[str, Any], summary: Mapping[str, Any], path) -> None:
    """Histogram of the miss distance of the successful samples, its median, 95th and
    99th percentiles marked."""
    ok = np.asarray(samples["success"], dtype=bool)
    miss = np.asarray(samples["miss_m"], dtype=float)[ok]
    scale, unit = (1e-3, "km") if miss.size and np.median(miss) > 2000.0 else (1.0, "m")
    fig = new_figure(8.0, 5.5)
    ax = fig.subplots()
    if miss.size:
        ax.hist(miss * scale, bins=min(60, max(5, miss.size // 5)), color="tab:blue", alpha=0.8)
        for p, style in ((50.0, "-"), (95.0, "--"), (99.0, ":")):
            q = float(np.percentile(miss, p)) * scale
            ax.axvline(q, color="k", linestyle=style, label=f"{p:g} %: {q:.4g} {unit}")
        ax.legend(loc="best", fontsize="small")
    ax.set_xlabel(label("miss distance from the target", unit))
    ax.set_ylabel(LABELS["samples"])
    ax.set_title(f"Miss distance ({int(ok.sum())} successful samples)")
    ax.grid(True, alpha=0.4)
    save_figure(fig, path)


def plot_guided_dispersion(samples: Mapping[str, Any], summary: Mapping[str, Any],
                           histories: Mapping[str, Any] | None, out_path_fn: PathFn,
                           part: tuple[int, int] | None = None) -> list[str]:
    """The guided dispersion's figures (``guided_footprint.png``, ``miss_histogram.png``
    and, with histories, ``bank_histories.png``); returns the names written. ``part``:
    ``(k, n)``, only the figures of that part (:func:`~edla_jax.plots.style.of_part`)."""
    figures = [
        ("guided_footprint.png", lambda p: plot_guided_footprint(samples, summary, p)),
        ("miss_histogram.png", lambda p: plot_miss_histogram(samples, summary, p)),
    ]
    if histories:
        figures.append(("bank_histories.png", lambda p: plot_bank_histories(histories, p)))
    return draw_figures(figures, out_path_fn, part)
