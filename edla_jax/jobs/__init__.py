"""One function per command: a loaded config in, what the command writes out.

``run_simulate``, ``run_optimise`` (and ``run_robust``, ``run_optimise_batch`` for configs
with ``[robust]`` or ``[batch]``), ``run_dispersion``, ``run_guidance_tuning`` (``tune``),
``run_ascent``, ``run_staging`` (and
``run_guided_flight``, what ``run_simulate`` runs for a config with ``[guidance]``) read
a config's tables into the library's objects (:mod:`edla_jax.config`), call the library,
and return the arrays and summary dicts of the command's files, writing nothing but the
checkpoints they are asked for. The command line (:mod:`edla_jax.cli`) writes the files
and draws the figures.

This layer may import :mod:`edla_jax.config`, :mod:`edla_jax.io` and the numeric layers;
never :mod:`edla_jax.plots` or :mod:`edla_jax.cli`.
"""

from .ascent import AscentResult as AscentResult
from .ascent import StagingResult as StagingResult
from .ascent import run_ascent as run_ascent
from .ascent import run_staging as run_staging
from .batch import BatchResult as BatchResult
from .batch import run_optimise_batch as run_optimise_batch
from .common import fingerprint as fingerprint
from .dispersion import DispersionResult as DispersionResult
from .dispersion import run_dispersion as run_dispersion
from .guided import GuidedRun as GuidedRun
from .guided import run_guided_flight as run_guided_flight
from .optimise import CHECKPOINT as CHECKPOINT
from .optimise import OptimiseResult as OptimiseResult
from .optimise import run_optimise as run_optimise
from .robust import ROBUST_CHECKPOINT as ROBUST_CHECKPOINT
from .robust import RobustResult as RobustResult
from .robust import run_robust as run_robust
from .samples import refly_sample as refly_sample
from .samples import sample_problem as sample_problem
from .samples import sample_table as sample_table
from .tuning import TuningResult as TuningResult
from .tuning import run_guidance_tuning as run_guidance_tuning
from .simulate import SimulationResult as SimulationResult
from .simulate import run_simulate as run_simulate
