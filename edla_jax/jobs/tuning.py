"""``edla-jax tune CONFIG``: the robust tuning of a guided config's guidance parameters.

:func:`run_guidance_tuning` runs, in order:

1. the **tuning** (:func:`edla_jax.optimise.tune_guidance`): the config's ``[guidance]``
   loop (:func:`edla_jax.config.guidance_of`) with the ``[tuning]`` parameters free, the
   SQP minimising the smoothed ``tuning.percentile`` of the miss of ``train_samples``
   fixed samples (``first_train_sample ...`` of the dispersion's seed: common random
   numbers), the peak load factor's ``load_percentile`` kept below the limit, with a
   progress bar (:func:`edla_jax.jobs.optimise.solver_run_hooks`);
2. the **validation**: the default and the tuned loop flown on the same
   ``validate_samples`` *fresh* samples ``0 ...`` (disjoint from the training ones) by
   :func:`edla_jax.dispersion.monte_carlo`, with the miss and load statistics of each.

The tuned values are written back into the ``[guidance]`` table
(:func:`edla_jax.config.tuned_guidance_table`), so ``tuned_guidance.toml`` reads as a
config again.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import jax
import numpy as np

from ..config import (
    Config,
    build_problem,
    guidance_of,
    parse_dispersion,
    parse_tuning,
    resolved,
    resolved_guidance,
    resolved_values,
    tuned_guidance_table,
)
from ..dispersion import MonteCarloResult, describe, exceedance, monte_carlo
from ..guidance import GuidedSimulation
from ..optimise import OptimisationResult, SolverOptions, build_guidance_tuning, tune_guidance
from .common import progress_bar
from .guided import MISS_PERCENTILES
from .optimise import solver_run_hooks

__all__ = ["TuningResult", "run_guidance_tuning", "validation_statistics"]

#: Validation samples per compiled batch.
VALIDATION_BATCH = 1000


@dataclass
class TuningResult:
    """What ``edla-jax tune`` writes: ``summary.json`` (``summary``), ``history.csv``
    (``history_header``, ``history``: one row per SQP iteration), ``tuned_guidance.toml``
    (``guidance_table``), ``validation_samples.npz`` (``arrays``).

    Attributes:
        tuned: the tuned closed loop; default: the config's.
        names, units: the tuned parameters (TUNABLE_PARAMETERS names) and their units.
        before, after: their values, in those units.
        optimisation: the SQP's result (its ``history``: the solver's per-iteration record).
        objective_before_m, objective_after_m: the training objective (the smoothed
            percentile of the training samples' miss), m.
        validation: ``{"default": ..., "tuned": ...}`` statistics on the fresh samples
            (:func:`validation_statistics`; empty without validation).
        iterates: (iterations, parameters) the point each iteration evaluated, in the
            parameters' units.
    """

    tuned: GuidedSimulation
    default: GuidedSimulation
    names: tuple[str, ...]
    units: tuple[str, ...]
    before: np.ndarray
    after: np.ndarray
    optimisation: OptimisationResult
    objective_before_m: float
    objective_after_m: float
    validation: dict
    summary: dict
    history_header: list[str]
    history: list[list[float]]
    iterates: np.ndarray
    guidance_table: dict
    arrays: dict[str, np.ndarray] = field(default_factory=dict)


def validation_statistics(mc: MonteCarloResult, load_percentile: float, limit_g: float | None,
                          confidence: float = 0.95) -> dict:
    """A guided Monte Carlo's miss and load statistics over its successful samples: the
    miss (m: mean, median, p90, p99, max, :data:`MISS_PERCENTILES`), the peak load
    factor at ``load_percentile`` (g), P(peak load > ``limit_g``) with its interval,
    the failures by kind and the mean reversal count."""
    ok, cols = np.asarray(mc.ok, dtype=bool), mc.columns
    miss = np.asarray(cols["miss_m"], dtype=float)[ok]
    load = np.asarray(cols["peak_load_factor_g"], dtype=float)[ok]
    n_ok = int(ok.sum())

    def pct(x, q):
        return float(np.percentile(x, q)) if x.size else None

    out = {
        "samples": int(ok.size), "successful": n_ok, "failed": int(ok.size - n_ok),
        "failures": {k: int(v) for k, v in mc.failures.items()},
        "miss_median_m": pct(miss, 50.0), "miss_p90_m": pct(miss, 90.0), "miss_p99_m": pct(miss, 99.0),
        "miss_max_m": float(miss.max()) if miss.size else None,
        "miss_m": describe(miss, MISS_PERCENTILES),
        "peak_load_factor_percentile": float(load_percentile),
        "peak_load_factor_at_percentile_g": pct(load, load_percentile),
        "peak_load_factor_max_g": float(load.max()) if load.size else None,
        "mean_reversals": float(np.mean(np.asarray(cols["reversals"], dtype=float)[ok])) if n_ok else None,
        "load_factor_exceedance": None if limit_g is None else exceedance(load, limit_g, confidence),
    }
    return out


def run_guidance_tuning(cfg: Config, *, iterations: int | None = None, train_samples: int | None = None,
                        validate_samples: int | None = None, progress: bool = False) -> TuningResult:
    """Tune the config's guidance (see the module docstring); ``iterations``,
    ``train_samples``, ``validate_samples`` override the ``[tuning]`` keys."""
    start = time.perf_counter()
    setup = parse_tuning(cfg, iterations=iterations, train_samples=train_samples, validate_samples=validate_samples)
    spec = setup.spec
    problem = build_problem(cfg)
    loop = guidance_of(cfg, problem, setup.guidance)
    _, model = parse_dispersion(cfg)
    names = tuple(spec.parameters)
    units = tuple(setup.parameters[n].unit for n in names)
    limit = setup.max_load_factor_g
    tuning = build_guidance_tuning(
        problem, model, loop, names, samples=spec.train_samples, first_sample=spec.first_train_sample,
        bounds=setup.bounds, percentile=spec.percentile, max_load_factor_g=np.inf if limit is None else limit,
        load_percentile=spec.load_percentile, miss_tau_m=spec.miss_tau_m,
    )
    options = SolverOptions(method="sqp", trust_radius=spec.trust_radius)
    solver = options.solver()
    _, _, on_step_bar, close = solver_run_hooks(tuning, solver, None, "", cfg.source, False, 1, progress, "tuning",
                                                spec.iterations)
    scales = np.asarray(tuning.scales, dtype=float)
    iterates: list[np.ndarray] = []

    def on_step(state, report, history):
        iterates.append(np.asarray(report.z, dtype=float) * scales)
        on_step_bar(state, report, history)

    t0 = time.perf_counter()
    result = tune_guidance(tuning, options, iterations=spec.iterations, on_step=on_step)
    close(result.state, result.history)
    tuning_s = time.perf_counter() - t0

    miss_scale = float(tuning.miss_scale_m)
    columns, rows = list(result.history.columns), [list(r) for r in result.history.rows]
    objective_col = columns.index("objective")
    # The first iteration evaluates the starting point: its objective is the default law's.
    objective_before = float(rows[0][objective_col]) * miss_scale if rows else float("nan")
    info = result.evaluation.info
    objective_after = float(info["miss_quantile_m"])
    before = np.asarray(tuning.theta0, dtype=float)
    after = np.asarray(result.z, dtype=float) * scales
    header = [*columns, "objective_m", *(f"{n}" for n in names)]
    history = [[*row, float(row[objective_col]) * miss_scale, *z.tolist()] for row, z in zip(rows, iterates)]

    # Validation: both laws on the same fresh samples.
    validation, arrays = {}, {}
    t_val = time.perf_counter()
    limits = {} if limit is None else {"max_load_factor_g": limit}
    confidence = setup.dispersion.confidence
    if spec.validate_samples > 0:
        bar = progress_bar(2 * spec.validate_samples, "validation", unit="samples") if progress else None

        def on_batch(batch, total):
            if bar is not None:
                bar.update(batch.stop - batch.start)

        try:
            for name, law in (("default", loop), ("tuned", result.problem)):
                mc = monte_carlo(problem, model, spec.validate_samples, batch_size=min(VALIDATION_BATCH, spec.validate_samples),
                                 limits=limits, confidence=confidence, guidance=law, on_batch=on_batch)
                validation[name] = validation_statistics(mc, spec.load_percentile, limit, confidence)
                for col in ("miss_m", "peak_load_factor_g", "reversals", "miss_downrange_m", "miss_crossrange_m"):
                    arrays[f"{name}_{col}"] = np.asarray(mc.columns[col], dtype=float)
                arrays[f"{name}_success"] = np.asarray(mc.ok, dtype=bool)
                arrays[f"{name}_status"] = np.asarray(mc.status)
        finally:
            if bar is not None:
                bar.close()
        arrays["sample_index"] = np.arange(spec.validate_samples, dtype=np.int64)
    validation_s = time.perf_counter() - t_val

    values = dict(zip(names, after.tolist()))
    table = tuned_guidance_table(cfg, setup, values)
    starting = resolved_values(setup.guidance, setup.parameters)
    parameters = {}
    for k, n in enumerate(names):
        p = setup.parameters[n]
        lo, hi = setup.bounds[n]
        parameters[n] = {
            "unit": p.unit, "guidance_key": f"guidance.{p.key}", "before": float(before[k]), "after": float(after[k]),
            "config_before": p.to_key(starting[n]), "config_after": p.to_key(float(after[k])),
            "lower": lo if np.isfinite(lo) else None, "upper": hi if np.isfinite(hi) else None,
            "config_unit": "deg" if p.degrees else p.unit,
        }
    violations = {k: float(v) for k, v in result.violations.items()}
    summary = {
        "tuning": {
            "parameters": list(names), "train_samples": spec.train_samples,
            "first_train_sample": spec.first_train_sample, "percentile": spec.percentile,
            "load_percentile": spec.load_percentile, "max_load_factor_g": limit, "miss_tau_m": spec.miss_tau_m,
            "trust_radius": spec.trust_radius, "iterations": spec.iterations, "seed": setup.dispersion.seed,
        },
        "parameters": parameters,
        "training": {
            "objective_before_m": objective_before, "objective_after_m": objective_after,
            "objective_change_m": objective_after - objective_before,
            "load_quantile_after_g": float(info["load_quantile_g"]), "mean_miss_after_m": float(info["mean_miss_m"]),
        },
        "optimisation": {
            "status": result.status.name, "message": result.message, "method": "sqp", "iterations": result.iterations,
            "worst_violation": result.worst_violation, "violations": violations,
            "first_iteration_s": result.first_step_s, "iterations_s": result.loop_s,
        },
        "validation": None if not validation else {
            "samples": spec.validate_samples, "first_sample": 0, "seed": setup.dispersion.seed, **validation,
        },
        "tuned_guidance": table,
        "timing_s": {"tuning": tuning_s, "validation": validation_s},
        "device_kind": jax.devices()[0].device_kind,
    }
    summary["wall_time_s"] = time.perf_counter() - start
    summary["config"] = resolved(cfg)
    summary["config"]["guidance"] = resolved_guidance(cfg, setup.guidance)
    summary["config"]["tuning"] = spec.model_dump()  # with the command line's overrides
    return TuningResult(
        tuned=result.problem, default=loop, names=names, units=units, before=before, after=after,
        optimisation=result, objective_before_m=objective_before, objective_after_m=objective_after,
        validation=validation, summary=summary, history_header=header, history=history,
        iterates=np.asarray(iterates, dtype=float).reshape(len(iterates), len(names)), guidance_table=table,
        arrays=arrays,
    )
