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

Each name is imported from its module on first use, so that a command loads the job it
runs and not the imports of the others (the optimisers', for one).
"""

from ..lazy_imports import lazy_attributes

_MODULES = {
    "AscentResult": "ascent",
    "StagingResult": "ascent",
    "run_ascent": "ascent",
    "run_staging": "ascent",
    "BatchResult": "batch",
    "run_optimise_batch": "batch",
    "fingerprint": "common",
    "DispersionResult": "dispersion",
    "nominal_landing_deg": "dispersion",
    "run_dispersion": "dispersion",
    "GuidedRun": "guided",
    "run_guided_flight": "guided",
    "CHECKPOINT": "optimise",
    "OptimiseResult": "optimise",
    "run_optimise": "optimise",
    "ROBUST_CHECKPOINT": "robust",
    "RobustResult": "robust",
    "run_robust": "robust",
    "refly_sample": "samples",
    "sample_problem": "samples",
    "sample_table": "samples",
    "TuningResult": "tuning",
    "run_guidance_tuning": "tuning",
    "SimulationResult": "simulate",
    "run_simulate": "simulate",
}

__all__ = sorted(_MODULES)


__getattr__, __dir__ = lazy_attributes(__name__, _MODULES)
