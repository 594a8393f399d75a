"""The one style of the project's figures: Agg canvases, one DPI, shared line styles.

The figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas,
never through ``pyplot``: no global figure registry, no GUI backend chosen behind the
user's back, nothing to close, and safe to call from a CLI, a notebook or a thread.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["DPI", "LIMIT_STYLE", "PathFn", "label_miss_distribution", "new_figure", "save_figure"]

DPI = 120
LIMIT_STYLE = dict(color="tab:red", linestyle="--", linewidth=1.2)

PathFn = Callable[[str], "str | os.PathLike[str]"]


def new_figure(width_in: float, height_in: float) -> Figure:
    """A figure of ``width_in`` x ``height_in`` inches on its own Agg canvas."""
    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike[str]) -> None:
    """Write ``fig`` as a PNG at the project's DPI."""
    fig.savefig(path, format="png", dpi=DPI)


def label_miss_distribution(ax_exceedance, ax_histogram) -> None:
    """Axis labels, grid and legends of a miss-distance figure: the exceedance curve
    ``P(miss > x)`` (log scale) beside the histogram, both in km."""
    ax_exceedance.set_xlabel("miss distance (km)")
    ax_exceedance.set_ylabel("P(miss > x)")
    ax_exceedance.grid(True, which="both", alpha=0.3)
    ax_exceedance.legend(fontsize=8)
    ax_histogram.set_xlabel("miss distance (km)")
    ax_histogram.set_ylabel("samples")
    ax_histogram.legend(fontsize=8)
