"""``edla-jax optimise CONFIG`` for a config with a ``[robust]`` table: robust optimisation.

:func:`run_robust` runs, in order:

1. the **nominal** optimisation (``robust.nominal_first``, default true): the config's
   ``[objective]``/``[constraints]``/``[optimiser]`` on the undispersed trajectory, by
   :func:`edla_jax.jobs.run_optimise`: the nominal-optimal schedule, which is also the
   robust problem's starting point (its span fixed at the nominal optimum's ``[0, t_f]``);
2. the **robust** optimisation (:func:`edla_jax.optimise.optimise_robust`): the SQP on
   statistics of ``robust.samples`` dispersed samples drawn once with ``robust.seed``
   (common random numbers), with a progress bar and a checkpoint every
   ``optimiser.checkpoint_every`` iterations (``--resume`` continues);
3. the **validation**: both schedules flown on ``robust.validation_samples`` fresh
   samples (``robust.validation_seed``) by the throughput path of a Monte Carlo; the
   objective's and constraints' statistics (the same smoothed statistics, with the same
   kernel scales) and the empirical percentiles and exceedance fractions with their
   confidence intervals, side by side.

``summary.json["validation"]["nominal"|"robust"]["objective"]`` is the objective's
statistic on the fresh samples, in the outcome's unit (lower is better).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .. import dispersion as ds
from ..config import (
    Config,
    build_problem,
    build_robust_problem,
    model_with_seed,
    read_optimise_tables,
    read_robust_spec,
    resolved,
    robust_options,
    robust_statistics,
    target_deg,
)
from ..config.robust import RobustSpec
from ..optimise import OUTCOMES, optimise_robust, validation_outcomes
from ..optimise.robust_stats import statistic
from ..simulation import TrajectoryStatus
from .common import check_iterations_override
from .optimise import CHECKPOINT, config_fingerprint, run_optimise, solver_run_hooks

__all__ = ["ROBUST_CHECKPOINT", "RobustResult", "run_robust"]

#: The robust stage's checkpoint file in an output folder.
ROBUST_CHECKPOINT = "robust_checkpoint.ckpt"
VALIDATION_BATCH = 20_000


@dataclass
class RobustResult:
    """What the robust ``edla-jax optimise`` writes: ``summary.json``, ``controls.npz``
    (both schedules), ``history.csv`` (the robust SQP), ``validation_samples.npz``
    (per-sample outcomes of both schedules on the fresh samples)."""

    summary: dict
    controls: dict[str, np.ndarray]
    history_header: list[str]
    history: list[list[float]]
    validation: dict[str, np.ndarray]
    message: str = ""
    nominal: object = None  # the nominal stage's OptimiseResult (None without it)
    limits: dict = field(default_factory=dict)


def _statistics_report(prob, spec: RobustSpec, outcomes: dict, confidence: float = 0.95) -> dict:
    """The configured statistics of one schedule on a set of samples: the smoothed ones
    the optimiser uses (same kernel scales) and the empirical ones (with intervals)."""
    stats_cfg = [spec.objective, *spec.constraints]
    objective, constraints = robust_statistics(spec)
    names = [objective.name, *(c.name for c in constraints)]
    taus = np.asarray(prob.taus)
    rep = {}
    for k, s in enumerate(stats_cfg):
        x = np.asarray(outcomes[s.outcome], dtype=float)
        smooth = float(statistic(s.statistic, jnp.asarray(x), percentile=s.percentile, threshold=s.threshold,
                                 tau=float(taus[k])))
        entry = {"outcome": s.outcome, "statistic": s.statistic, "value": smooth, "kernel_scale": float(taus[k])}
        if s.statistic == "quantile":
            est, lo, hi = ds.percentile_interval(x, s.percentile, confidence)
            entry.update(empirical=est, empirical_interval=[lo, hi], percentile=s.percentile)
        elif s.statistic == "exceedance":
            e = ds.exceedance(x, s.threshold, confidence)
            entry.update(empirical=e["probability"], empirical_interval=[e["lower"], e["upper"]], threshold=s.threshold)
        elif s.statistic == "cvar":
            entry.update(percentile=s.percentile)
        if k > 0:
            entry["limit"] = s.limit
            entry["met"] = bool(smooth <= s.limit)
            if "empirical" in entry:
                entry["empirical_met"] = bool(entry["empirical"] <= s.limit)
        rep[names[k]] = entry
    objective_name = names[0]
    out = {"objective": rep[objective_name]["value"], "objective_name": objective_name,
           "objective_empirical": rep[objective_name].get("empirical"), "statistics": rep,
           "constraints_met": all(v.get("met", True) for v in rep.values()),
           "samples": int(np.asarray(outcomes[spec.objective.outcome]).shape[0])}
    for key in ("miss_distance_m", "peak_load_factor_g", "peak_heat_rate_W_m2"):
        if key in outcomes:
            out[f"{key}_percentiles"] = ds.describe(np.asarray(outcomes[key], dtype=float))
    return out


def run_robust(config: Config, iterations: int | None = None, out_dir: str | Path | None = None,
               resume: bool = False, progress: bool = False, validation_samples: int | None = None) -> RobustResult:
    """The robust optimisation of a config with ``[robust]`` and ``[dispersion]`` (see
    the module docstring). ``out_dir`` holds the checkpoints (none if ``None``)."""
    spec = read_robust_spec(config)
    options, opt_cfg = robust_options(config, spec)
    if spec.nominal_first:
        read_optimise_tables(config)
    check_iterations_override(config, iterations)
    max_iterations = iterations or spec.iterations or opt_cfg.iterations
    start = time.perf_counter()
    out_dir = Path(out_dir) if out_dir is not None else None

    # 1. The nominal optimum (or the config's schedules).
    nominal = None
    if spec.nominal_first:
        nominal = run_optimise(config, checkpoint=None if out_dir is None else out_dir / CHECKPOINT,
                               resume=resume, progress=progress)
        controls0 = nominal.problem.controls
    else:
        controls0 = build_problem(config).controls
    nominal_s = time.perf_counter() - start

    # 2. The robust optimisation from it.
    t0 = time.perf_counter()
    prob = build_robust_problem(config, spec, controls=controls0)
    solver = options.solver()
    ckpt = None if out_dir is None else out_dir / ROBUST_CHECKPOINT
    setup_s = time.perf_counter() - t0
    state, history, on_step, close = solver_run_hooks(
        prob, solver, ckpt, config_fingerprint(config) + "-robust", config.source, resume, opt_cfg.checkpoint_every,
        progress, "robust", max_iterations,
    )
    result = optimise_robust(prob, options, max_iterations, state=state, history=history, on_step=on_step)
    close(result.state, result.history)
    status, message, best_z = result.status.name, result.message, result.z
    first_step_s, loop_s = result.first_step_s, result.loop_s
    robust_problem = result.problem

    # In-sample statistics of both schedules (the optimisation samples).
    outcomes_jit = eqx.filter_jit(prob.outcomes)
    in_sample = {}
    for name, p in (("nominal", prob.base), ("robust", robust_problem)):
        out, st = outcomes_jit(p)
        o = {k: np.asarray(getattr(out, k)) for k in OUTCOMES}
        in_sample[name] = _statistics_report(prob, spec, o)
        in_sample[name]["failed_fraction"] = float(np.mean(~np.isin(np.asarray(st), prob.success_codes)))

    # 3. Validation on fresh samples.
    t_val = time.perf_counter()
    config_problem = build_problem(config)
    validation_model = model_with_seed(config, spec.validation_seed)
    target = target_deg(config, spec) or (0.0, 0.0)
    target_rad = (math.radians(target[0]), math.radians(target[1]))
    validation = {}
    val_arrays = {}
    for name, p in (("nominal", prob.base), ("robust", robust_problem)):
        o = validation_outcomes(config_problem, validation_model, p.controls,
                                samples=int(spec.validation_samples if validation_samples is None else validation_samples),
                                rk4_dt_s=prob.dt_s, target_rad=target_rad, state_form=spec.state_form,
                                batch=VALIDATION_BATCH)
        # A sample drawn outside the inputs' physical range enters no statistic (it is a
        # failure, counted in failed_fraction).
        valid = o["status"] != TrajectoryStatus.invalid_input
        rep = _statistics_report(prob, spec, {k: np.asarray(v)[valid] for k, v in o.items() if k in OUTCOMES})
        rep["failed_fraction"] = float(np.mean(~np.isin(o["status"], prob.success_codes)))
        rep["invalid_input_count"] = int(np.sum(~valid))
        validation[name] = rep
        for k, v in o.items():
            if k != "input_values":
                val_arrays[f"{name}_{k}"] = v
        val_arrays["input_values"] = o["input_values"]
    val_arrays["input_keys"] = np.asarray(prob.model.keys)
    validation_s = time.perf_counter() - t_val
    validation["seed"] = spec.validation_seed
    validation["samples"] = int(val_arrays["input_values"].shape[0])
    vn, vr = validation["nominal"]["objective"], validation["robust"]["objective"]
    validation["objective_ratio_robust_to_nominal"] = vr / vn if vn else None
    validation["robust_better"] = bool(vr < vn)

    ev = result.evaluation
    names = prob.constraint_names()
    viol = np.maximum(np.asarray(ev.inequalities), 0.0)

    def schedule_nodes(s):
        n = s.values_rad.shape[0]
        return (np.degrees(np.asarray(s.nodes_rad)), np.asarray(s.start + (s.end - s.start) * jnp.linspace(0.0, 1.0, n)))

    controls = {}
    for name, p in (("nominal", prob.base), ("robust", robust_problem)):
        for key, s in (("alpha", p.controls.alpha), ("bank", p.controls.bank)):
            nodes, pos = schedule_nodes(s)
            controls[f"{name}_{key}_nodes_deg"] = nodes
            controls[f"{name}_{key}_node_positions_s"] = pos
    controls["interpolation"] = np.asarray(prob.base.controls.bank.interpolation)
    controls["decision_vector"] = np.asarray(best_z)

    objective_stat, constraint_stats = robust_statistics(spec)
    stat_names = [objective_stat.name, *(c.name for c in constraint_stats)]
    summary = {
        "robust": {
            "target_deg": list(target_deg(config, spec)) if target_deg(config, spec) else None,
            "samples": spec.samples, "seed": spec.seed, "validation_samples": validation["samples"],
            "validation_seed": spec.validation_seed, "rk4_dt_s": prob.dt_s,
            "invalid_input_count": prob.invalid_input_samples, "samples_used": prob.num_samples,
            "objective": stat_names[0],
            "objective_scale": float(prob.objective_scale),
            "constraints": {n: c.limit for n, c in zip(stat_names[1:], spec.constraints)},
            "kernel_scales": {n: float(t) for n, t in zip(stat_names, np.asarray(prob.taus))},
        },
        "optimisation": {
            "status": status, "message": message, "method": "sqp", "iterations": result.iterations,
            "objective": float(ev.objective), "objective_statistic": float(np.asarray(ev.info.statistics)[0]),
            "worst_violation": float(viol.max()) if viol.size else 0.0,
            "violations": {n: float(v) for n, v in zip(names, viol)},
            "constraint_tolerance": options.constraint_tolerance,
            "setup_s": setup_s, "first_iteration_s": first_step_s, "iterations_s": loop_s,
        },
        "optimisation_samples": in_sample,
        "validation": validation,
        "nominal_stage": None if nominal is None else {
            k: nominal.summary["optimisation"][k] for k in ("status", "iterations", "objective", "t_final_s", "worst_violation")
        },
        "timing_s": {"nominal_stage": nominal_s, "robust_stage": setup_s + loop_s, "validation": validation_s},
    }
    summary["wall_time_s"] = time.perf_counter() - start
    summary["config"] = resolved(config)
    limits = {n: c for n, c in zip(stat_names[1:], spec.constraints)}
    return RobustResult(summary, controls, result.history.columns, result.history.rows, val_arrays, message, nominal,
                        limits)


