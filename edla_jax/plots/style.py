"""The one style of the project's figures: Agg canvases, one DPI, shared line styles, and
one vocabulary of axis labels and units.

The figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas,
never through ``pyplot``: no global figure registry, no GUI backend chosen behind the
user's back, nothing to close, and safe to call from a CLI, a notebook or a thread.

Every axis label of every figure is ``"quantity (unit)"``, taken from :data:`LABELS` (or
built by :func:`label` for a quantity named at the call); every limit line's legend says
its value and unit (:func:`limit_label`). The quantities plotted from SI arrays carry
their plotting scale and unit in :data:`QUANTITIES`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.image import imsave

__all__ = [
    "DPI",
    "LABELS",
    "LIMIT_STYLE",
    "MARKERS",
    "PERCENTILE_STYLES",
    "QUANTITIES",
    "PathFn",
    "Quantity",
    "label",
    "label_miss_distribution",
    "draw_figures",
    "limit_label",
    "new_figure",
    "of_part",
    "save_figure",
]

T = TypeVar("T")

DPI = 120
LIMIT_STYLE = dict(color="tab:red", linestyle="--", linewidth=1.2)

#: Marker styles of the points every map-like figure marks: the start of a track, its
#: end, the target, the nominal landing point (keyword arguments of ``Axes.plot``).
MARKERS = {
    "start": dict(marker="o", color="tab:green", markersize=8, linestyle="none"),
    "end": dict(marker="s", color="tab:red", markersize=8, linestyle="none"),
    "target": dict(marker="*", color="k", markerfacecolor="gold", markersize=16, linestyle="none"),
    "nominal": dict(marker="D", color="k", markerfacecolor="tab:orange", markersize=8, linestyle="none"),
    "nodes": dict(marker="o", color="k", markerfacecolor="white", markersize=5, linestyle="none"),
}

#: Distinct line styles (colour and dash) of the 1, 50 and 99 % curves and contours, so
#: that a low and a high percentile never share a style.
PERCENTILE_STYLES = {
    "1": dict(color="tab:green", linestyle="--"),
    "50": dict(color="tab:blue", linestyle="-"),
    "90": dict(color="tab:purple", linestyle="-."),
    "99": dict(color="tab:red", linestyle=":"),
}

PathFn = Callable[[str], "str | os.PathLike[str]"]


def label(quantity: str, unit: str | None = None) -> str:
    """The axis label of ``quantity`` in ``unit``: ``"altitude (km)"``; a dimensionless
    quantity (``unit`` None or empty) is its name alone."""
    return f"{quantity} ({unit})" if unit else quantity


@dataclass(frozen=True)
class Quantity:
    """A quantity of the SI arrays as it is plotted: its name, the factor from SI to the
    plotted unit, and that unit."""

    name: str
    scale: float
    unit: str

    @property
    def label(self) -> str:
        return label(self.name, self.unit)


#: The arrays' quantities (``trajectory.npz`` / ``samples.npz`` names and the summaries'
#: limit keys) in their plotted units.
QUANTITIES = {
    "t_s": Quantity("time", 1.0, "s"),
    "h_m": Quantity("altitude", 1e-3, "km"),
    "v_mps": Quantity("speed", 1e-3, "km/s"),
    "heat_rate_W_m2": Quantity("heat rate", 1e-3, "kW/m²"),
    "heat_load_J_m2": Quantity("heat load", 1e-6, "MJ/m²"),
    "load_factor_g": Quantity("load factor", 1.0, "g"),
    "dynamic_pressure_Pa": Quantity("dynamic pressure", 1e-3, "kPa"),
    "peak_heat_rate_W_m2": Quantity("peak heat rate", 1e-3, "kW/m²"),
    "peak_load_factor_g": Quantity("peak load factor", 1.0, "g"),
    "peak_dynamic_pressure_Pa": Quantity("peak dynamic pressure", 1e-3, "kPa"),
    "max_heat_rate_W_m2": Quantity("heat rate", 1e-3, "kW/m²"),
    "max_heat_load_J_m2": Quantity("heat load", 1e-6, "MJ/m²"),
    "max_load_factor_g": Quantity("load factor", 1.0, "g"),
    "max_dynamic_pressure_Pa": Quantity("dynamic pressure", 1e-3, "kPa"),
    "downrange_m": Quantity("downrange", 1e-3, "km"),
    "crossrange_m": Quantity("crossrange", 1e-3, "km"),
    "miss_m": Quantity("miss distance", 1e-3, "km"),
    "m_kg": Quantity("mass", 1e-3, "t"),
}

#: The axis labels of the figures, one spelling each.
LABELS = {
    "time": label("time", "s"),
    "time_since_liftoff": label("time since lift-off", "s"),
    "altitude": label("altitude", "km"),
    "speed": label("speed", "km/s"),
    "flight_path_angle": label("flight-path angle", "deg"),
    "angle_of_attack": label("angle of attack", "deg"),
    "bank_angle": label("bank angle", "deg"),
    "heat_rate": label("heat rate", "kW/m²"),
    "heat_load": label("heat load", "MJ/m²"),
    "load_factor": label("load factor", "g"),
    "acceleration": label("acceleration", "g"),
    "dynamic_pressure": label("dynamic pressure", "kPa"),
    "mass": label("mass", "t"),
    "mach": "Mach number",
    "downrange": label("downrange", "km"),
    "crossrange": label("crossrange", "km"),
    "east": label("east", "km"),
    "north": label("north", "km"),
    "longitude": label("longitude", "deg"),
    "latitude": label("latitude", "deg"),
    "miss_distance": label("miss distance", "km"),
    "delta_v": label("delta-v", "km/s"),
    "velocity_increment": label("velocity increment", "m/s"),
    "stage_mass": label("stage gross mass", "t"),
    "samples": "samples",
    "successful_samples": "successful samples",
    "iteration": "iteration",
    "sqp_iteration": "SQP iteration",
}


def limit_label(value_si: float, key: str, what: str = "limit") -> str:
    """The legend of a limit line: ``"limit 6000 kW/m²"`` for ``max_heat_rate_W_m2 = 6e6``
    (the value in the plotted unit of :data:`QUANTITIES`\\ ``[key]``)."""
    q = QUANTITIES[key]
    return f"{what} {float(value_si) * q.scale:.6g} {q.unit}"


def new_figure(width_in: float, height_in: float) -> Figure:
    """A figure of ``width_in`` x ``height_in`` inches on its own Agg canvas."""
    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


#: zlib level of the PNGs: level 3 encodes in about a third of the default level 6's time,
#: for files some 15 % larger.
PNG_COMPRESS_LEVEL = 3


#: What :func:`save_figure` hands a figure to before drawing it; it returns True when it
#: took the figure (:mod:`edla_jax.plots.workers` sets it while a block is open).
_figure_sink: Callable[[Figure, str | os.PathLike[str]], bool] | None = None


def set_figure_sink(sink: Callable[[Figure, str | os.PathLike[str]], bool] | None) -> None:
    """Route :func:`save_figure`'s figures through ``sink`` (None: draw them here)."""
    global _figure_sink
    _figure_sink = sink


def save_figure(fig: Figure, path: str | os.PathLike[str]) -> None:
    """Write ``fig`` as a PNG at the project's DPI.

    The figure is drawn once, its constrained layout with it, and the canvas's pixels are
    written. ``Figure.savefig`` would draw it twice: a first pass (rendering disabled) to
    settle a layout engine's positions, then the drawing itself, which runs the layout
    again; with the figure's own DPI the second layout lands where the first did, so the
    pixels are the same and the first pass is wasted time. A figure of another DPI, or on
    a canvas without an RGBA buffer (not Agg), goes through ``savefig``."""
    if fig.dpi != DPI or not hasattr(fig.canvas, "buffer_rgba"):
        fig.savefig(path, format="png", dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
        return
    if _figure_sink is not None and _figure_sink(fig, path):  # taken to be drawn elsewhere
        return
    fig.canvas.draw()
    imsave(path, fig.canvas.buffer_rgba(), format="png", origin="upper", dpi=DPI,
           pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})


def of_part(figures: Sequence[T], part: tuple[int, int] | None) -> list[T]:
    """The figures of ``part`` ``(k, n)`` of a list: ``figures[k::n]`` (every one where
    ``part`` is None), so that ``n`` processes drawing the parts ``k = 0 ... n - 1`` of one
    call between them draw each of its figures once (:mod:`edla_jax.plots.helper`)."""
    if part is None:
        return list(figures)
    k, n = (int(x) for x in part)
    if not 0 <= k < n:
        raise ValueError(f"part (k, n) needs 0 <= k < n, got {part!r}")
    return list(figures[k::n])


def draw_figures(figures: Sequence[tuple[str, Callable[[str | os.PathLike[str]], None]]], path: PathFn,
                 part: tuple[int, int] | None = None) -> list[str]:
    """Draw the ``(file name, draw)`` pairs of ``part`` (:func:`of_part`; every one where
    ``part`` is None), each by ``draw(path(name))``, in order; returns the names drawn."""
    chosen = of_part(figures, part)
    for name, draw in chosen:
        draw(path(name))
    return [name for name, _ in chosen]


def label_miss_distribution(ax_exceedance, ax_histogram) -> None:
    """Axis labels, grid and legends of a miss-distance figure: the exceedance curve
    ``P(miss > x)`` (log scale) beside the histogram, both in km."""
    ax_exceedance.set_xlabel(LABELS["miss_distance"])
    ax_exceedance.set_ylabel("P(miss > x)")
    ax_exceedance.grid(True, which="both", alpha=0.3)
    ax_exceedance.legend(fontsize=8)
    ax_histogram.set_xlabel(LABELS["miss_distance"])
    ax_histogram.set_ylabel(LABELS["samples"])
    ax_histogram.legend(fontsize=8)
