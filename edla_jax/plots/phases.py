"""Figures of a flight to the ground through its phases (PNG).

From the ``trajectory.npz`` arrays of a phased flight (with their ``phase`` column) and
the ``phases``, ``parachutes`` and ``landing`` entries of its ``summary.json``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from .style import LABELS, label, new_figure, save_figure

__all__ = ["plot_descent"]

_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
            "tab:olive", "tab:cyan", "tab:gray")


def plot_descent(arrays: Mapping[str, Any], summary: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Altitude, speed (log scale), Mach number and load factor against time, each phase
    in its own colour with its start marked; and the sink speed against altitude, where
    the parachutes' terminal descent shows."""
    t = np.asarray(arrays["t_s"], dtype=float)
    phase = np.asarray(arrays["phase"], dtype=float).astype(int)
    h_km = np.asarray(arrays["h_m"], dtype=float) / 1e3
    v = np.asarray(arrays["v_mps"], dtype=float)
    sink = -v * np.sin(np.asarray(arrays["gamma_rad"], dtype=float))
    names = [p["name"] for p in summary["phases"]]
    fig = new_figure(13.0, 9.0)
    grid = fig.add_gridspec(4, 2, width_ratios=(1.6, 1.0))
    axes = [fig.add_subplot(grid[k, 0]) for k in range(4)]
    for ax in axes[1:]:
        ax.sharex(axes[0])
    side = fig.add_subplot(grid[:, 1])
    panels = ((h_km, LABELS["altitude"], False), (v, label("speed", "m/s"), True),
              (np.asarray(arrays["mach"], dtype=float), LABELS["mach"], False),
              (np.asarray(arrays["load_factor_g"], dtype=float), LABELS["load_factor"], False))
    for k, name in enumerate(names):
        # Each phase's points, joined to the first point of the next so the line is unbroken.
        idx = np.flatnonzero(phase == k)
        if idx.size == 0:
            continue
        idx = np.append(idx, idx[-1] + 1) if idx[-1] + 1 < t.size else idx
        colour = _COLOURS[k % len(_COLOURS)]
        for ax, (values, _, _) in zip(axes, panels):
            ax.plot(t[idx], values[idx], color=colour, linewidth=1.6, label=name)
        side.plot(sink[idx], h_km[idx], color=colour, linewidth=1.6, label=name)
    for p in summary["phases"][1:]:
        if p["start_s"] is not None:
            for ax in axes:
                ax.axvline(p["start_s"], color="0.5", linewidth=0.8, linestyle=":")
    for ax, (_, axis_label, log) in zip(axes, panels):
        ax.set_ylabel(axis_label)
        if log:
            ax.set_yscale("log")
        ax.grid(True, alpha=0.4)
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel(LABELS["time"])
    landing = summary["landing"]
    side.plot([landing["vertical_speed_mps"] * -1.0], [landing["altitude_m"] / 1e3], "s", color="k",
              label=f"touchdown {-landing['vertical_speed_mps']:.2f} m/s")
    side.set_xscale("log")
    side.set_xlabel(label("sink speed", "m/s"))
    side.set_ylabel(LABELS["altitude"])
    side.grid(True, which="both", alpha=0.3)
    side.legend(loc="best", fontsize="small")
    opened = [c for c in summary["parachutes"] if c["open_s"] is not None]
    notes = ", ".join(
        f"{c['name']} at M {c['open_mach']:.2f}, q {c['open_dynamic_pressure_Pa']:.0f} Pa"
        + (" (outside its window)" if c["window_violated"] else "") for c in opened)
    side.set_title("Sink speed" + (f"\n{notes}" if notes else ""), fontsize="small")
    fig.suptitle(f"Descent through {len(names)} phases: touchdown at t = {landing['time_s']:.1f} s, "
                 f"{landing['speed_mps']:.2f} m/s, {landing['downrange_m'] / 1e3:.1f} km downrange"
                 + ("" if math.isfinite(landing["speed_mps"]) else " (not finite)"))
    save_figure(fig, path)
