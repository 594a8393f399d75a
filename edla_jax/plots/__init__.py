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
"""

from .ascent import plot_ascent as plot_ascent
from .ascent import plot_staging as plot_staging
from .ascent import staging_figures as staging_figures
from .batch import plot_batch as plot_batch
from .dispersion import plot_dispersion as plot_dispersion
from .guidance import plot_bank_command as plot_bank_command
from .guidance import plot_bank_histories as plot_bank_histories
from .guidance import plot_guided_dispersion as plot_guided_dispersion
from .guidance import plot_guided_footprint as plot_guided_footprint
from .guidance import plot_miss_histogram as plot_miss_histogram
from .lecture_figures import FIGURE_NAMES as FIGURE_NAMES
from .lecture_figures import compute_overlays as compute_overlays
from .lecture_figures import run_figures as run_figures
from .lecture_figures import write_figures as write_figures
from .optimise import plot_optimisation as plot_optimisation
from .phases import plot_descent as plot_descent
from .robust import plot_robust as plot_robust
from .tuning import plot_tuning as plot_tuning
from .maps import east_north_km as east_north_km
from .style import DPI as DPI
from .style import LABELS as LABELS
from .style import LIMIT_STYLE as LIMIT_STYLE
from .style import new_figure as new_figure
from .style import save_figure as save_figure
from .trajectory import plot_altitude_speed as plot_altitude_speed
from .trajectory import plot_controls as plot_controls
from .trajectory import plot_ground_track as plot_ground_track
from .trajectory import plot_time_histories as plot_time_histories
from .trajectory import plot_trajectory as plot_trajectory
