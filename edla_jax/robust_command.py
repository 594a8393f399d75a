"""``edla-jax optimise CONFIG`` for a config with a ``[robust]`` table: robust optimisation.

:func:`run_robust` runs, in order:

1. the **nominal** optimisation (``robust.nominal_first``, default true): the config's
   ``[objective]``/``[constraints]``/``[optimiser]`` on the undispersed trajectory, by
   :func:`edla_jax.optimise_command.run_optimise`: the nominal-optimal schedule, which
   is also the robust problem's starting point (its span fixed at the nominal
   optimum's ``[0, t_f]``);
2. the **robust** optimisation (:mod:`edla_jax.robust`): the SQP of
   :mod:`edla_jax.optimise` on statistics of ``robust.samples`` dispersed samples
   drawn once with ``robust.seed`` (common random numbers), with a progress bar and a
   checkpoint every ``optimiser.checkpoint_every`` iterations (``--resume`` continues);
3. the **validation**: both schedules flown on ``robust.validation_samples`` fresh
   samples (``robust.validation_seed``) by the throughput path of ``edla-jax
   dispersion``; the objective's and constraints' statistics (the same smoothed
   statistics, with the same kernel scales) and the empirical percentiles and
   exceedance fractions with their confidence intervals, side by side.

``summary.json["validation"]["nominal"|"robust"]["objective"]`` is the objective's
statistic on the fresh samples, in the outcome's unit (lower is better).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import dispersion_stats as ds
from .config import Config, ConfigError, build_problem, load_config, resolved, validate_model
from .dispersion_run import make_batch_function
from .dynamics import LAT, LON
from .optimise import (
    STATUS,
    OptimiserConfig,
    SolverOptions,
    history_columns,
    read_optimise_tables,
    sqp_init_state,
)
from .optimise_command import CHECKPOINT, _fingerprint, drive_steps, run_optimise
from .robust import (
    RobustSpec,
    _target_deg,
    build_robust,
    outcome_arrays,
    read_robust_spec,
    robust_dt_s,
    statistic_config_name,
    validation_model,
)
from .robust_stats import statistic

ROBUST_CHECKPOINT = "robust_checkpoint.npz"
VALIDATION_BATCH = 20_000


@dataclass
class RobustResult:
    """What the robust ``edla-jax optimise`` writes (see :func:`command_optimise_robust`)."""

    summary: dict
    controls: dict[str, np.ndarray]
    history_header: list[str]
    history: list[list[float]]
    validation: dict[str, np.ndarray]
    message: str = ""
    nominal: object = None  # the nominal stage's OptimiseResult (None without it)
    limits: dict = field(default_factory=dict)


def _options(cfg: Config, spec: RobustSpec) -> tuple[SolverOptions, OptimiserConfig]:
    opt = validate_model(OptimiserConfig, cfg.optimiser or {}, cfg.source, prefix="optimiser")
    if opt.method != "sqp":
        raise ConfigError(cfg.source, "optimiser.method",
                          "\"sqp\" for a robust optimisation (its Jacobian is forward mode through the samples' flights)")
    # The SQP's step box: robust.trust_radius_deg on every node. The full QP step of the
    # nominal problems (a 1 rad box) jumped, from the infeasible nominal optimum, into a
    # region where many samples skip out, whose statistics are not smooth (a sample's
    # miss jumps when it changes event), and the line search stalled there.
    return SolverOptions(method="sqp", constraint_tolerance=opt.constraint_tolerance,
                         gradient_tolerance=opt.gradient_tolerance, objective_tolerance=spec.objective_tolerance,
                         trust_radius=math.radians(spec.trust_radius_deg)), opt


def validation_outcomes(cfg: Config, spec: RobustSpec, controls, samples: int | None = None,
                        batch: int = VALIDATION_BATCH) -> dict[str, np.ndarray]:
    """Fly ``controls`` on the fresh validation samples (``robust.validation_seed``,
    ``samples`` default ``robust.validation_samples``) with the dispersion's
    lane-streamed RK4 (the same integrator, state form and step as the optimisation
    samples; the same results as the vmapped path, bit for bit); returns per-sample outcomes and
    status (NumPy)."""
    from .dispersion import nominal_problem

    n = int(spec.validation_samples if samples is None else samples)
    model = validation_model(cfg, spec)
    problem = eqx.tree_at(lambda p: p.controls, nominal_problem(cfg, model), controls)
    run, n_dev = make_batch_function(model, problem, "rk4", robust_dt_s(cfg, spec), np.zeros(0), state_form=spec.state_form)
    batch = max(n_dev, min(batch, n) // n_dev * n_dev)
    parts = []
    for start in range(0, n, batch):
        idx = np.arange(start, min(start + batch, n))
        pad = np.concatenate([idx, np.full(batch - idx.size, idx[-1])]) if idx.size < batch else idx
        inputs, out = run(pad)
        parts.append((jax.tree.map(lambda a: np.asarray(a)[:idx.size], inputs), jax.tree.map(lambda a: np.asarray(a)[:idx.size], out)))
    inputs = jax.tree.map(lambda *a: np.concatenate(a), *[p[0] for p in parts])
    out = jax.tree.map(lambda *a: np.concatenate(a), *[p[1] for p in parts])
    tgt = _target_deg(cfg, spec) or (0.0, 0.0)
    target = np.radians(np.asarray(tgt, dtype=float))
    radius = float(problem.planet.radius_m)
    peaks = {k: np.asarray(getattr(out, k)) for k in ("peak_heat_rate_W_m2", "peak_load_factor_g", "peak_dynamic_pressure_Pa")}
    # The entry point of each sample (for the downrange): its dispersed initial state.
    x0 = np.asarray(jax.jit(jax.vmap(lambda x: model.apply(problem, x).initial_state))(jax.tree.map(jnp.asarray, inputs)))
    lat0, lon0 = x0[:, LAT], x0[:, LON]
    res = outcome_arrays(jnp.asarray(out.final_state), jnp.asarray(out.t_final_s), peaks, jnp.asarray(out.heat_load_J_m2),
                         radius, (lat0, lon0), jnp.asarray(target))
    res = {k: np.asarray(v) for k, v in res.items()}
    res["status"] = np.asarray(out.status)
    res["final_latitude_deg"] = np.degrees(np.asarray(out.final_state[:, LAT]))
    res["final_longitude_deg"] = np.degrees(np.asarray(out.final_state[:, LON]))
    res["input_values"] = np.asarray(inputs.values)
    return res


def _statistics_report(prob, spec: RobustSpec, outcomes: dict, confidence: float = 0.95) -> dict:
    """The configured statistics of one schedule on a set of samples: the smoothed ones
    the optimiser uses (same kernel scales) and the empirical ones (with intervals)."""
    stats_cfg = [spec.objective, *spec.constraints]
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
        rep[statistic_config_name(s)] = entry
    objective_name = statistic_config_name(spec.objective)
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
    options, opt_cfg = _options(config, spec)
    if spec.nominal_first:
        read_optimise_tables(config)
    if iterations is not None and iterations <= 0:
        raise ConfigError(config.source, "optimiser.iterations", "an integer > 0 (from --iterations)")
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
    prob = build_robust(config, spec, controls=controls0)
    state = sqp_init_state(prob, options)
    ckpt = None if out_dir is None else out_dir / ROBUST_CHECKPOINT
    setup_s = time.perf_counter() - t0
    state, history, first_step_s, loop_s = drive_steps(
        prob, options, state, max_iterations, ckpt, _fingerprint(config) + "-robust", config.source, resume,
        opt_cfg.checkpoint_every, progress, "robust",
    )
    status = STATUS[int(state.status)]
    never_finite = not np.isfinite(float(state.best_objective))
    best_z = prob.initial_z() if never_finite else state.best_z
    message = ""
    if status == "non_finite":
        message = (f"robust optimisation stopped at iteration {int(state.iteration)}: a non-finite statistic or "
                   f"gradient (a failed flight among the samples); returning the best iterate so far")
    elif status == "max_iterations":
        message = f"robust optimisation stopped after {max_iterations} iterations without meeting the convergence tests"
    robust_problem = prob.unpack(best_z)

    # In-sample statistics of both schedules (the optimisation samples).
    outcomes_jit = eqx.filter_jit(prob.outcomes)
    in_sample = {}
    for name, p in (("nominal", prob.base), ("robust", robust_problem)):
        out, st = outcomes_jit(p)
        o = {k: np.asarray(v) for k, v in out.items()}
        in_sample[name] = _statistics_report(prob, spec, o)
        in_sample[name]["failed_fraction"] = float(np.mean(~np.isin(np.asarray(st), prob.success_codes)))

    # 3. Validation on fresh samples.
    t_val = time.perf_counter()
    validation = {}
    val_arrays = {}
    for name, p in (("nominal", prob.base), ("robust", robust_problem)):
        o = validation_outcomes(config, spec, p.controls, samples=validation_samples)
        rep = _statistics_report(prob, spec, o)
        rep["failed_fraction"] = float(np.mean(~np.isin(o["status"], prob.success_codes)))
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

    f, _, g, info = eqx.filter_jit(prob.evaluate)(best_z)
    names = prob.constraint_names()
    viol = np.maximum(np.asarray(g), 0.0)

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

    summary = {
        "robust": {
            "target_deg": list(_target_deg(config, spec)) if _target_deg(config, spec) else None,
            "samples": spec.samples, "seed": spec.seed, "validation_samples": validation["samples"],
            "validation_seed": spec.validation_seed, "rk4_dt_s": prob.dt_s,
            "objective": statistic_config_name(spec.objective),
            "objective_scale": float(prob.objective_scale),
            "constraints": {statistic_config_name(c): c.limit for c in spec.constraints},
            "kernel_scales": {statistic_config_name(s): float(t) for s, t in zip([spec.objective, *spec.constraints], np.asarray(prob.taus))},
        },
        "optimisation": {
            "status": status, "message": message, "method": "sqp", "iterations": int(state.iteration),
            "objective": float(f), "objective_statistic": float(np.asarray(info["statistics"])[0]),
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
    header = [*history_columns(prob, "sqp"), "wall_time_s"]
    limits = {statistic_config_name(c): c for c in spec.constraints}
    return RobustResult(summary, controls, header, history, val_arrays, message, nominal, limits)


def command_optimise_robust(args, config: Config | None = None) -> int:
    """CLI handler of ``edla-jax optimise`` for a config with ``[robust]``: writes
    ``summary.json``, ``controls.npz`` (both schedules), ``history.csv`` (the robust
    SQP), ``validation_samples.npz`` (per-sample outcomes of both schedules on the
    fresh samples) and the figures of :mod:`edla_jax.robust_plots`."""
    config = load_config(args.config) if config is None else config
    spec = read_robust_spec(config)  # bad input: ConfigError (exit 2) before anything runs
    _options(config, spec)
    if spec.nominal_first:
        read_optimise_tables(config)
    from .io import ResultWriter

    out = Path(args.out)
    result = run_robust(config, iterations=args.iterations, out_dir=out, resume=args.resume, progress=True)
    with ResultWriter(out) as w:
        w.write_json("summary.json", result.summary)
        w.write_npz("controls.npz", result.controls)
        w.write_csv("history.csv", result.history_header, result.history)
        w.write_npz("validation_samples.npz", result.validation, compressed=True)
        if not args.no_plots:
            from .robust_plots import plot_robust

            plot_robust(result, w.path)
    o, v = result.summary["optimisation"], result.summary["validation"]
    if result.message:
        print(f"{args.config}: {result.message}", file=sys.stderr)
    name = result.summary["robust"]["objective"]
    print(f"{args.config}: robust {o['status']} after {o['iterations']} iterations; {name} on {v['samples']} fresh "
          f"samples: nominal schedule {v['nominal']['objective']:.6g}, robust schedule {v['robust']['objective']:.6g}; "
          f"worst scaled violation {o['worst_violation']:.2e}")
    print(f"results in {out.resolve()}")
    return 0 if o["status"] in ("converged", "max_iterations") else 1
