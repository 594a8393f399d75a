"""Figures (PNG, matplotlib's Agg canvas, never pyplot) of every command: trajectories,
optimisations (nominal, robust, batched), dispersions, guided flights and dispersions and
the tuning of their guidance,
ascents and staging, and the
lecture notes' figures regenerated from the theory. One style module sets the canvas, the
DPI, the shared line and marker styles and the one vocabulary of axis labels
(:data:`~edla_jax.plots.style.LABELS`); :mod:`edla_jax.plots.maps` draws ground tracks and
footprints as East/North km maps with a graticule.

This layer may import the numeric layers (:mod:`edla_jax.models` ... :mod:`edla_jax.theory`);
never the config, the optimiser, the dispersion or the command line (the results it draws
are passed in; their types are named for type checkers only).

Each name is imported from its module on first use, so that a command's figures do not
load the others' (the staging figures' theory, for one).
"""

from ..lazy_imports import lazy_attributes

_MODULES = {
    "plot_ascent": "ascent",
    "plot_staging": "ascent",
    "staging_figures": "ascent",
    "plot_batch": "batch",
    "plot_dispersion": "dispersion",
    "plot_bank_command": "guidance",
    "plot_bank_histories": "guidance",
    "plot_guided_dispersion": "guidance",
    "plot_guided_footprint": "guidance",
    "plot_miss_histogram": "guidance",
    "FIGURE_NAMES": "lecture_figures",
    "compute_overlays": "lecture_figures",
    "run_figures": "lecture_figures",
    "write_figures": "lecture_figures",
    "plot_optimisation": "optimise",
    "plot_descent": "phases",
    "plot_robust": "robust",
    "plot_tuning": "tuning",
    "east_north_km": "maps",
    "DPI": "style",
    "LABELS": "style",
    "LIMIT_STYLE": "style",
    "new_figure": "style",
    "save_figure": "style",
    "plot_altitude_speed": "trajectory",
    "plot_controls": "trajectory",
    "plot_ground_track": "trajectory",
    "plot_time_histories": "trajectory",
    "plot_trajectory": "trajectory",
}

__all__ = sorted(_MODULES)

__getattr__, __dir__ = lazy_attributes(__name__, _MODULES)
