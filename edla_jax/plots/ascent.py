"""Figures of the ``ascent`` and ``staging`` commands (PNG, Agg canvas, no pyplot).

:func:`plot_ascent` draws from the ``trajectory.npz`` arrays and ``summary.json`` of
``edla-jax ascent``: altitude, speed, flight-path angle, acceleration in g and mass against
time (staging events marked), altitude against downrange, dynamic pressure and Mach number,
and the Δv budget as a bar chart. :func:`plot_staging` draws the stage masses (or w_i) of
the chosen staging design and of the other methods, and the lift-off-to-payload ratio of
the Lagrange optimum against Δv with the chosen design marked.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping
from typing import Any

import numpy as np

from .ascent_data import radius_m, staging_curves
from .style import LABELS, LIMIT_STYLE, PathFn, draw_figures, limit_label, new_figure, save_figure

__all__ = ["plot_ascent", "plot_staging", "staging_figures"]


def _stage_changes(t: np.ndarray, stage: np.ndarray) -> list[float]:
    idx = np.flatnonzero(np.diff(stage) != 0)
    return [float(t[i + 1]) for i in idx]


def plot_ascent(arrays: Mapping[str, Any], summary: Mapping[str, Any], path: PathFn,
                planet_radius_m: float | None = None, part: tuple[int, int] | None = None) -> list[str]:
    """Write the ascent figures; ``path(name)`` gives where each PNG goes. Returns the names.
    ``planet_radius_m``: the radius of the downrange distance (default: the config's, or
    its planet preset's, :func:`~edla_jax.plots.ascent_data.radius_m`). ``part``:
    ``(k, n)``, only the figures of that part (:func:`~edla_jax.plots.style.of_part`)."""
    a = {k: np.asarray(v, float) for k, v in arrays.items()}
    figures = (
        ("ascent_time_histories.png", lambda p: _time_histories(a, summary, p)),
        ("ascent_profile.png", lambda p: _profile(a, summary, planet_radius_m, p)),
        ("ascent_dynamic_pressure.png", lambda p: _dynamic_pressure(a, summary, p)),
        ("ascent_delta_v_budget.png", lambda p: _delta_v_budget(summary, p)),
    )
    return draw_figures(figures, path, part)


def _time_histories(a: Mapping[str, np.ndarray], summary: Mapping[str, Any], path) -> None:
    t = a["t_s"]
    changes = _stage_changes(t, a["stage"])
    fig = new_figure(9.0, 11.0)
    axes = fig.subplots(5, 1, sharex=True)
    panels = [
        (a["h_m"] / 1e3, LABELS["altitude"], None),
        (a["v_mps"] / 1e3, LABELS["speed"], a["inertial_speed_mps"] / 1e3),
        (np.degrees(a["gamma_rad"]), LABELS["flight_path_angle"], None),
        (a["acceleration_g"], LABELS["acceleration"], a["sensed_acceleration_g"]),
        (a["m_kg"] / 1e3, LABELS["mass"], None),
    ]
    for ax, (y, label, extra) in zip(axes, panels):
        ax.plot(t, y, color="tab:blue", label="relative" if label == LABELS["speed"] else ("T/m" if label == LABELS["acceleration"] else None))
        if extra is not None:
            ax.plot(t, extra, color="tab:orange", linestyle="--",
                    label="inertial" if label == LABELS["speed"] else "sensed |T + D|/m")
            ax.legend(loc="best", fontsize=8)
        for tc in changes:
            ax.axvline(tc, color="0.6", linewidth=0.8, linestyle=":")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel(LABELS["time_since_liftoff"])
    fig.suptitle(f"staged ascent: {summary.get('status', '')} (dotted: stage changes)")
    save_figure(fig, path)


def _profile(a: Mapping[str, np.ndarray], summary: Mapping[str, Any], planet_radius_m: float | None, path) -> None:
    radius = float(summary["config"]["planet"].get("radius_m") or 0.0) or None
    fig = new_figure(8.0, 4.5)
    ax = fig.subplots()
    lat0, lon0 = a["lat_rad"][0], a["lon_rad"][0]
    dlat, dlon = a["lat_rad"] - lat0, a["lon_rad"] - lon0
    hav = np.sin(dlat / 2) ** 2 + np.cos(lat0) * np.cos(a["lat_rad"]) * np.sin(dlon / 2) ** 2
    angle = 2 * np.arcsin(np.sqrt(np.clip(hav, 0.0, 1.0)))
    r0 = radius or planet_radius_m or radius_m(summary)
    ax.plot(angle * r0 / 1e3, a["h_m"] / 1e3)
    ax.set_xlabel(LABELS["downrange"])
    ax.set_ylabel(LABELS["altitude"])
    ax.grid(True, alpha=0.3)
    ax.set_title("altitude against downrange")
    save_figure(fig, path)


def _dynamic_pressure(a: Mapping[str, np.ndarray], summary: Mapping[str, Any], path) -> None:
    t = a["t_s"]
    fig = new_figure(8.0, 5.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t, a["dynamic_pressure_Pa"] / 1e3)
    ax1.set_ylabel(LABELS["dynamic_pressure"])
    limit = summary["config"].get("constraints", {}).get("max_dynamic_pressure_Pa")
    if limit:
        ax1.axhline(limit / 1e3, label=limit_label(limit, "max_dynamic_pressure_Pa"), **LIMIT_STYLE)
        ax1.legend()
    ax2.plot(t, a["mach"])
    ax2.set_ylabel(LABELS["mach"])
    ax2.set_xlabel(LABELS["time_since_liftoff"])
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    save_figure(fig, path)


def _delta_v_budget(summary: Mapping[str, Any], path) -> None:
    b = summary["delta_v_budget"]
    fig = new_figure(8.0, 4.5)
    ax = fig.subplots()
    labels = ["characteristic", "gravity loss", "drag loss", "steering loss", "rotation (gain)", "gained"]
    values = [b["characteristic_mps"], b["gravity_loss_mps"], b["drag_loss_mps"], b["steering_loss_mps"],
              b["rotation_mps"], b["gained_mps"]]
    colours = ["tab:blue", "tab:red", "tab:orange", "tab:purple", "tab:green", "tab:cyan"]
    bars = ax.bar(labels, values, color=colours)
    for bar, value in zip(bars, values):
        ax.annotate(f"{value:.0f}", (bar.get_x() + bar.get_width() / 2, bar.get_height()), ha="center", va="bottom", fontsize=8)
    ax.set_ylabel(LABELS["velocity_increment"])
    ax.set_title(f"delta-v budget (closes to {b['closure_error_fraction']:.1e} of the characteristic velocity)")
    ax.tick_params(axis="x", labelrotation=15)
    save_figure(fig, path)


def _drawable(entry: Mapping[str, Any], key: str) -> bool:
    # A stage of negative mass cannot be drawn as a mass: such a solution is named in
    # the figure's note instead of as a bar below zero.
    return key in entry and bool(np.all(np.asarray(entry[key], float) >= 0.0))


def staging_figures(summary: Mapping[str, Any], curves: Mapping[str, np.ndarray] | None = None) -> dict[str, Any]:
    """The staging figures as :class:`matplotlib.figure.Figure` objects, by file name
    (``curves``: :func:`~edla_jax.plots.ascent_data.staging_curves` of ``summary``, computed
    here where not given).

    ``staging_stage_masses.png``: the gross mass of each stage (t; w_i without a payload
    mass) of the chosen design and of every other method whose stages all have
    non-negative mass; the others are named in a note. ``staging_total_vs_delta_v.png``:
    the Lagrange optimum's lift-off-to-payload ratio against Δv, with the chosen design
    (and the unconstrained optimum, when infeasible) marked at the required Δv.
    """
    figures = {}
    design = summary.get("design", summary)
    chosen = design.get("method", "lagrange")
    n = len(summary["mass_ratios"])
    names = summary.get("stage_names") or [f"stage {i + 1}" for i in range(n)]
    with_mass = "stage_masses_kg" in design
    key = "stage_masses_kg" if with_mass else "stage_to_payload"
    scale = 1e-3 if with_mass else 1.0

    def total_label(entry):
        if with_mass:
            return f"lift-off {entry['liftoff_mass_kg'] / 1e3:,.0f} t"
        return f"lift-off/payload {entry['total_to_payload']:.2f}"

    bars = [(f"chosen design ({chosen}), {total_label(design)}", design, "tab:blue", None)]
    left_out = []
    for name, entry in summary["methods"].items():
        if name == chosen or "mass_ratios" not in entry:
            continue
        if not _drawable(entry, key):
            left_out.append(f"{name}: {entry.get('label', 'infeasible')}")
            continue
        tag = "" if entry["feasible"] else " (infeasible)"
        bars.append((f"{name}{tag}, {total_label(entry)}", entry, None, None if entry["feasible"] else "//"))
    fig = new_figure(8.0, 4.8)
    ax = fig.subplots()
    width = 0.8 / len(bars)
    for j, (label, entry, colour, hatch) in enumerate(bars):
        values = np.asarray(entry[key], float) * scale
        drawn = ax.bar(np.arange(n) + j * width, values, width, label=label, color=colour, hatch=hatch,
                       edgecolor="black" if j == 0 else None, linewidth=1.2 if j == 0 else 0.0)
        if j == 0:
            tws = entry.get("thrust_to_weight_at_ignition", [None] * n)
            for bar, tw, mu in zip(drawn, tws, entry["mass_ratios"]):
                # mu = 1 is a stage the optimum dropped: say so rather than leave an empty slot.
                text = "dropped" if mu <= 1.0 + 1e-9 else (f"T/W {tw:.2f}" if tw is not None else None)
                if text:
                    ax.annotate(text, (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                                ha="center", va="bottom", fontsize=7)
    ax.set_xticks(np.arange(n) + 0.4 - width / 2, names)
    ax.set_ylabel(LABELS["stage_mass"] if with_mass else "stage weight / payload weight")
    ax.set_title(f"staging for {summary['required_delta_v_mps']:,.0f} m/s"
                 + (f", {summary['payload_kg'] / 1e3:g} t payload" if summary.get("payload_kg") else ""))
    ax.legend(loc="upper right", fontsize=8, title="gross stage masses" + (" (t)" if with_mass else " / payload"),
              title_fontsize=8)
    top = max(float(np.max(np.asarray(e[key], float) * scale)) for _, e, _, _ in bars)
    ax.set_ylim(0.0, 1.25 * top if top > 0 else 1.0)
    if left_out:
        lines = [textwrap.fill(x, 110) for x in left_out]
        fig.supxlabel("not drawn (a stage of negative mass): " + "\n".join(lines), fontsize=7, ha="center")
    ax.grid(True, axis="y", alpha=0.3)
    figures["staging_stage_masses.png"] = fig

    isp = summary["isp_s"]
    dv_req = summary["required_delta_v_mps"]
    curves = staging_curves(summary) if curves is None else curves
    dvs, totals = curves["delta_v_mps"], curves["lagrange_total_to_payload"]
    feasible, bounded = curves["lagrange_feasible"], curves["bounded_total_to_payload"]
    fig = new_figure(8.0, 4.5)
    ax = fig.subplots()
    ax.semilogy(dvs / 1e3, bounded, color="tab:green", linewidth=3.0, alpha=0.5,
                label="bounded optimum (mu_i >= 1: a stage may be dropped; no limits), w_tot,1")
    ax.semilogy(dvs / 1e3, np.where(feasible, totals, np.nan), label="Lagrange optimum (feasible), w_tot,1")
    ax.semilogy(dvs / 1e3, np.where(~feasible, totals, np.nan), linestyle=":", color="0.5",
                label="unconstrained Lagrange (some mu_i < 1: infeasible), w_tot,1")
    ax.axvline(dv_req / 1e3, color="tab:red", linestyle="--", label=f"required delta-v, {dv_req / 1e3:.2f} km/s")
    ax.semilogy([dv_req / 1e3], [design["total_to_payload"]], marker="*", markersize=14, linestyle="none",
                color="tab:blue", markeredgecolor="black",
                label=f"chosen design ({chosen}): w_tot,1 = {design['total_to_payload']:.2f}"
                      + (f" ({design['liftoff_mass_kg'] / 1e3:,.0f} t)" if with_mass else ""))
    reference = summary.get("lagrange")
    if reference is not None and not reference["feasible"] and chosen != "lagrange" and reference["total_to_payload"] > 0:
        ax.semilogy([dv_req / 1e3], [reference["total_to_payload"]], marker="o", markersize=7, linestyle="none",
                    markerfacecolor="none", color="0.4",
                    label=f"unconstrained Lagrange at the required delta-v (infeasible): w_tot,1 = "
                          f"{reference['total_to_payload']:.2f}")
    ax.set_xlabel(LABELS["delta_v"])
    ax.set_ylabel("lift-off / payload weight w_tot,1")
    ax.set_title(f"{n} stages, Isp {', '.join(f'{x:g}' for x in isp)} s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    figures["staging_total_vs_delta_v.png"] = fig
    return figures


def plot_staging(summary: Mapping[str, Any], path: PathFn, curves: Mapping[str, np.ndarray] | None = None) -> list[str]:
    """Write the staging figures (:func:`staging_figures`); returns their names."""
    figures = staging_figures(summary, curves)
    for name, fig in figures.items():
        save_figure(fig, path(name))
    return list(figures)
