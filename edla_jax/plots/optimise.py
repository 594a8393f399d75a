"""Figures of ``edla-jax optimise`` (PNG, Agg canvas, no pyplot).

Besides the trajectory figures of ``simulate`` (:func:`edla_jax.plots.plot_trajectory`):

* ``optimal_controls.png``: alpha and bank against time (a panel for each that varies),
  the nodes marked, the bounds drawn;
* ``altitude_speed_limits.png``: altitude against speed with the constraint boundaries
  (heat rate, load factor, dynamic pressure limits as contours of the vehicle's own models
  at the mean flown angle of attack) and the terminal target;
* ``path_constraints.png``: heat rate and load factor against time with their limits;
* ``convergence.png``: objective, worst scaled violation and gradient norm per iteration.

They draw an :class:`~edla_jax.plots.optimise_data.OptimisationFigureData` (NumPy only:
this module imports no JAX, so that a console run's figure helper draws them); given an
optimisation's result, :func:`plot_optimisation` computes that first.
"""

from __future__ import annotations

import functools

import numpy as np

from .optimise_data import OptimisationFigureData, figure_data
from .style import (LABELS, LIMIT_STYLE, MARKERS, QUANTITIES, draw_figures, limit_label, new_figure,
                    save_figure)
from .trajectory import CONSTANT_TOLERANCE_DEG, trajectory_figures


def plot_optimal_controls(result, path) -> None:
    c = result.controls
    cfg = result.summary["config"]["controls"]
    controls = (("angle of attack", "alpha"), ("bank angle", "bank"))
    # A panel only for a control that varies; a constant one is named in the title.
    varying = [(n, k) for n, k in controls if np.ptp(np.asarray(c[f"{k}_deg"], float)) > CONSTANT_TOLERANCE_DEG]
    constant = [f"{n} constant at {float(np.asarray(c[f'{k}_deg'])[0]):.4g}°" for n, k in controls if (n, k) not in varying]
    varying = varying or [controls[1]]
    fig = new_figure(8.0, 1.5 + 2.25 * len(varying))
    for k, (name, key) in enumerate(varying):
        ax = fig.add_subplot(len(varying), 1, k + 1)
        ax.plot(c["t_s"], c[f"{key}_deg"], label=f"{name} flown")
        if str(c["independent"]) == "time":
            ax.plot(c[f"{key}_node_positions"], c[f"{key}_nodes_deg"], label="nodes", zorder=5, **MARKERS["nodes"])
        table = cfg["alpha_deg" if key == "alpha" else "bank_deg"]
        for bound in (table["lower"], table["upper"]):
            ax.axhline(bound, ls="--", lw=0.8, color="grey")
        lo, hi = np.min(c[f"{key}_deg"]), np.max(c[f"{key}_deg"])
        pad = max(5.0, 0.1 * (hi - lo))
        ax.set_ylim(max(table["lower"], lo) - pad, min(table["upper"], hi) + pad)
        ax.set_ylabel(LABELS["angle_of_attack" if key == "alpha" else "bank_angle"])
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    ax.set_xlabel(LABELS["time"])
    fig.suptitle(f"optimal controls, t_f = {float(c['t_final_s']):.1f} s" + "".join(f"; {x}" for x in constant))
    save_figure(fig, path)


def plot_altitude_speed_limits(result, path) -> None:
    a = result.arrays
    fig = new_figure(8.0, 6.0)
    ax = fig.add_subplot(1, 1, 1)
    v, h = a["v_mps"], a["h_m"]
    ax.plot(v / 1e3, h / 1e3, label="optimal trajectory", lw=1.5)
    limits, mesh = result.limits, result.limit_mesh
    if limits and mesh is not None:
        Hm, Vm = mesh["h_m"], mesh["v_mps"]
        styles = {"max_heat_rate_W_m2": (mesh["heat_rate_W_m2"], "tab:red", "heat-rate limit"),
                  "max_load_factor_g": (mesh["load_factor_g"], "tab:purple", "load-factor limit"),
                  "max_dynamic_pressure_Pa": (mesh["dynamic_pressure_Pa"], "tab:green", "dynamic-pressure limit")}
        for key, limit in limits.items():
            field, colour, label = styles[key]
            if np.nanmin(field) < limit < np.nanmax(field):
                ax.contour(Vm / 1e3, Hm / 1e3, field, levels=[limit], colors=[colour], linestyles="--")
                ax.plot([], [], "--", color=colour, label=f"{label} {limit_label(limit, key, '')[1:]} (at mean alpha)")
    final = result.summary["config"].get("constraints") or {}
    fin = (final.get("final") or {}) if isinstance(final, dict) else {}
    if fin.get("speed_mps") is not None and fin.get("altitude_m") is not None:
        ax.plot(fin["speed_mps"] / 1e3, fin["altitude_m"] / 1e3, "k*", ms=10, label="terminal target")
    ax.set_xlabel(LABELS["speed"])
    ax.set_ylabel(LABELS["altitude"])
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    save_figure(fig, path)


def plot_path_constraints(result, path) -> None:
    a = result.arrays
    fig = new_figure(8.0, 6.0)
    rows = (("heat_rate_W_m2", "max_heat_rate_W_m2"), ("load_factor_g", "max_load_factor_g"),
            ("dynamic_pressure_Pa", "max_dynamic_pressure_Pa"))
    for k, (name, key) in enumerate(rows):
        q = QUANTITIES[name]
        ax = fig.add_subplot(3, 1, k + 1)
        ax.plot(a["t_s"], a[name] * q.scale)
        if key in result.limits:
            ax.axhline(result.limits[key] * q.scale, label=limit_label(result.limits[key], key), **LIMIT_STYLE)
            ax.legend(loc="best", fontsize=8)
        ax.set_ylabel(q.label)
        ax.grid(True, alpha=0.3)
    ax.set_xlabel(LABELS["time"])
    save_figure(fig, path)


def plot_convergence(result, path) -> None:
    header, rows = result.history_header, np.asarray(result.history, dtype=float)
    fig = new_figure(8.0, 7.0)
    if rows.size == 0:
        rows = np.full((1, len(header)), np.nan)
    col = {n: i for i, n in enumerate(header)}
    it = rows[:, col["iteration"]]
    ax = fig.add_subplot(3, 1, 1)
    ax.plot(it, rows[:, col["objective"]])
    ax.set_ylabel("objective")
    ax.grid(True, alpha=0.3)
    ax = fig.add_subplot(3, 1, 2)
    for name in header:
        if name.startswith("violation_"):
            ax.semilogy(it, np.maximum(rows[:, col[name]], 1e-16), label=name[len("violation_"):], lw=1)
    tol = result.summary["optimisation"]["constraint_tolerance"]
    ax.axhline(tol, color="k", ls="--", lw=0.8, label="tolerance")
    ax.set_ylabel("scaled violation")
    ax.legend(loc="best", fontsize=7)
    ax.grid(True, alpha=0.3)
    ax = fig.add_subplot(3, 1, 3)
    ax.semilogy(it, np.maximum(rows[:, col["grad_norm"]], 1e-16))
    ax.set_ylabel("gradient norm")
    ax.set_xlabel(LABELS["iteration"])
    ax.grid(True, alpha=0.3)
    save_figure(fig, path)


def plot_optimisation(result, out_path_fn, part: tuple[int, int] | None = None) -> list[str]:
    """Write every optimise figure (and the trajectory figures) of ``result`` (an
    :class:`~edla_jax.jobs.OptimiseResult`, or its
    :class:`~edla_jax.plots.optimise_data.OptimisationFigureData`); returns the names.
    ``part``: ``(k, n)``, only the figures of that part (:func:`~edla_jax.plots.style.of_part`)."""
    if not isinstance(result, OptimisationFigureData):
        result = figure_data(result)
    c = result.controls
    nodes = {}
    if str(c["independent"]) == "time":
        nodes = {name: (np.asarray(c[f"{key}_node_positions"], float), np.asarray(c[f"{key}_nodes_deg"], float))
                 for name, key in (("alpha_rad", "alpha"), ("sigma_rad", "bank"))
                 if np.size(c[f"{key}_nodes_deg"]) > 1}
    figures = trajectory_figures(result.arrays, limits=result.limits or None, config=result.summary.get("config"),
                                 nodes=nodes)
    figures += [(name, functools.partial(draw, result)) for name, draw in (
        ("optimal_controls.png", plot_optimal_controls),
        ("altitude_speed_limits.png", plot_altitude_speed_limits),
        ("path_constraints.png", plot_path_constraints),
        ("convergence.png", plot_convergence),
    )]
    return draw_figures(figures, out_path_fn, part)
