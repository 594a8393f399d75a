"""``edla-jax dispersion``: a Monte Carlo over the config's ``[dispersion]`` table.

:func:`run_dispersion` is the pure Python entry point (a loaded config in, the
``samples.npz`` arrays and the ``summary.json`` dict out; checkpoints only where asked
for); :func:`command_dispersion` is the CLI handler that writes them, with the plots,
atomically into ``--out``.
"""

from __future__ import annotations

import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

from . import dispersion_stats as ds
from .config import Config, ConfigError, load_config, resolved
from .dispersion import (
    OUTCOME_LIMITS,
    DispersionModel,
    DispersionSpec,
    limits_of,
    nominal_problem,
    parse_dispersion,
    success_statuses,
)
from .dispersion_run import RunRecord, fingerprint, run_samples
from .dynamics import LAT, LON, PSI, V
from .simulate import STATUS_CODES, STATUS_NAMES

__all__ = ["OUTCOME_NAMES", "DispersionResult", "command_dispersion", "outcome_columns", "run_dispersion"]

FINAL_NAMES = ("final_h_m", "final_lon_rad", "final_lat_rad", "final_v_mps", "final_gamma_rad", "final_psi_rad", "final_m_kg")
SCALAR_OUTCOMES = ("peak_heat_rate_W_m2", "heat_load_J_m2", "peak_load_factor_g", "peak_dynamic_pressure_Pa", "t_final_s")
OUTCOME_NAMES = (*FINAL_NAMES, *SCALAR_OUTCOMES, "downrange_m", "crossrange_m")


@dataclass(frozen=True)
class DispersionResult:
    """What ``edla-jax dispersion`` writes: the ``samples.npz`` arrays, ``summary.json``,
    and the raw run record (for plots and tests)."""

    samples: dict[str, np.ndarray]
    summary: dict
    record: RunRecord


def outcome_columns(outcomes: dict[str, np.ndarray], entry_state: np.ndarray, radius_m: float,
                    success_codes: tuple[int, ...]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Named outcome columns of a run (``final_*``, peaks, heat load, ``t_final_s``,
    ``downrange_m``, ``crossrange_m`` from the nominal entry point and heading) and the
    success mask: a status in ``success_codes`` and every outcome finite."""
    final = np.asarray(outcomes["final_state"], dtype=float)
    cols = {name: final[:, k] for k, name in enumerate(FINAL_NAMES)}
    for name in SCALAR_OUTCOMES:
        cols[name] = np.asarray(outcomes[name], dtype=float)
    down, cross = ds.downrange_crossrange_m(
        float(entry_state[LON]), float(entry_state[LAT]), float(entry_state[PSI]),
        cols["final_lon_rad"], cols["final_lat_rad"], radius_m,
    )
    cols["downrange_m"], cols["crossrange_m"] = down, cross
    status = np.asarray(outcomes["status"])
    finite = np.all(np.stack([np.isfinite(cols[n]) for n in OUTCOME_NAMES]), axis=0)
    ok = np.isin(status, success_codes) & finite
    return cols, ok


def failure_kind(status: np.ndarray, ok: np.ndarray, success_codes: tuple[int, ...]) -> np.ndarray:
    """Per-sample outcome class: ``success`` or the failure's name (the status name;
    ``crash`` for reaching the altitude event when it is not a success; ``non_finite``
    for a success status with a non-finite outcome)."""
    names = np.asarray(STATUS_NAMES + ("crash",), dtype=object)
    code = np.where((status == STATUS_CODES["altitude_reached"]) & ~np.isin(status, success_codes), len(STATUS_NAMES), status)
    kinds = names[code]
    kinds = np.where(ok, "success", kinds)
    bad_finite = np.isin(status, success_codes) & ~ok
    return np.where(bad_finite, "non_finite", kinds)


def _levels(cfg: Config, problem, spec: DispersionSpec) -> np.ndarray:
    """Speed levels of the altitude-speed envelope: from the target speed (or 2 % of the
    entry speed) up to, not including, the entry speed, m/s."""
    top = float(problem.initial_state[V])
    bottom = max(cfg.termination.speed_mps, 0.02 * top)
    return np.linspace(bottom, top, spec.envelope_levels + 1)[:-1]


def run_fingerprint(cfg: Config, spec: DispersionSpec) -> str:
    """What determines sample i's outcome: everything but the sample count, the batch
    size and the stopping rule."""
    out = resolved(cfg)
    disp = dict(out.get("dispersion") or {})
    for key in ("samples", "batch_size", "stop"):
        disp.pop(key, None)
    out["dispersion"] = disp
    return fingerprint(out)


def summarise(cfg: Config, spec: DispersionSpec, model: DispersionModel, record: RunRecord, problem,
              success_codes: tuple[int, ...], samples_requested: int) -> tuple[dict[str, np.ndarray], dict]:
    """``samples.npz`` arrays and the ``summary.json`` dict of a finished run."""
    radius = float(problem.planet.radius_m)
    entry = np.asarray(problem.initial_state)
    cols, ok = outcome_columns(record.outcomes, entry, radius, success_codes)
    status = np.asarray(record.outcomes["status"], dtype=np.int32)
    kinds = failure_kind(status, ok, success_codes)
    n = record.num_samples
    samples: dict[str, np.ndarray] = {"sample_index": np.arange(n, dtype=np.int64)}
    values = record.inputs["values"]
    for j, key in enumerate(model.keys):
        samples[key] = values[:, j]
    if model.density is not None:
        samples["atmosphere.log_density_nodes"] = record.inputs["log_density_nodes"]
        samples["atmosphere.log_density_altitudes_m"] = np.asarray(model.density.start_m) + np.asarray(model.density.spacing_m) * np.arange(model.num_density_nodes)
    samples.update(cols)
    samples["status"] = status
    samples["success"] = ok
    samples["num_steps"] = np.asarray(record.outcomes["num_steps"])
    samples["landing_lon_deg"] = (np.degrees(cols["final_lon_rad"]) + 180.0) % 360.0 - 180.0
    samples["landing_lat_deg"] = np.degrees(cols["final_lat_rad"])
    samples["envelope_altitude_m"] = record.outcomes["envelope_altitude_m"]
    samples["envelope_speed_mps"] = _levels(cfg, problem, spec)

    counts = {name: int(np.sum(status == code)) for code, name in enumerate(STATUS_NAMES)}
    # Every failure kind, zeros included, so a reader (or a program) need not guess the keys.
    failures = {k: int(np.sum(kinds == k)) for k in ("crash", "skip_out", "max_time", "non_finite", "solver_failure",
                                                      *(("speed_reached",) if STATUS_CODES["speed_reached"] not in success_codes else ()))}
    good = {name: cols[name][ok] for name in OUTCOME_NAMES}
    statistics = {}
    for name in OUTCOME_NAMES:
        entry_stats = ds.describe(good[name])
        intervals = {}
        for p in ds.PERCENTILES:
            _, lo, hi = ds.percentile_interval(good[name], p, spec.confidence)
            intervals[f"{p:g}"] = [lo, hi]
        entry_stats["percentile_intervals"] = intervals
        statistics[name] = entry_stats
    limits = limits_of(cfg, spec)

    exceed = {k: {"outcome": OUTCOME_LIMITS[k], **ds.exceedance(good[OUTCOME_LIMITS[k]], v, spec.confidence)} for k, v in limits.items()}
    ellipse = ds.footprint_ellipse(good["downrange_m"], good["crossrange_m"], 3.0)
    if ok.any():
        ellipse["centre_lat_deg"] = float(np.degrees(np.mean(good["final_lat_rad"])))
        ellipse["centre_lon_deg"] = float((np.degrees(np.mean(good["final_lon_rad"])) + 180.0) % 360.0 - 180.0)
    wall = record.wall_time_s
    run_samples_n = n - record.resumed_samples
    steady = run_samples_n - min(run_samples_n, spec.batch_size if record.batches > 1 else 0)
    summary = {
        "samples_requested": samples_requested,
        "samples": n,
        "resumed_samples": record.resumed_samples,
        "stopped_early": record.stopped_early,
        "successful": int(ok.sum()),
        "failed": int(n - ok.sum()),
        "failure_probability": float((n - ok.sum()) / n) if n else None,
        "success_statuses": [STATUS_NAMES[c] for c in success_codes],
        "status_codes": {name: code for code, name in enumerate(STATUS_NAMES)},
        "status_counts": counts,
        "failures": failures,
        "statistics": statistics,
        "exceedance": exceed,
        "footprint": ellipse,
        "inputs": {key: ds.describe(samples[key]) for key in model.keys},
        "wall_time_s": wall,
        "samples_per_second": run_samples_n / wall if wall > 0 else None,
        "first_batch_s": record.first_batch_s,
        "samples_per_second_after_first_batch": (
            steady / (wall - record.first_batch_s) if record.batches > 1 and wall > record.first_batch_s else None
        ),
        "batches": record.batches,
        "batch_size": spec.batch_size,
        "devices": record.devices,
        "device_kind": jax.devices()[0].device_kind,
        "platform": jax.devices()[0].platform,
        "integrator": spec.integrator,
        "rk4_dt_s": spec.rk4_dt_s if spec.integrator == "rk4" else None,
        "adaptive_stop": record.history,
        "config": resolved(cfg),
    }
    return samples, summary


def run_dispersion(
    config: Config,
    *,
    samples: int | None = None,
    batch_size: int | None = None,
    checkpoint_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = False,
    devices=None,
    on_batch=None,
    parsed: tuple[DispersionSpec, DispersionModel] | None = None,
) -> DispersionResult:
    """Run the config's dispersion (``edla-jax dispersion``) and return what it writes.

    Args:
        samples, batch_size: override ``dispersion.samples`` / ``dispersion.batch_size``.
        checkpoint_dir: write a checkpoint per batch there (and resume from it when
            ``resume``).
        devices: the devices to shard over (default: all of ``jax.devices()``).
        on_batch: ``f(done, total)`` after each batch.
        parsed: ``parse_dispersion(config)`` if the caller has it already (building the
            model runs its conversions eagerly: not worth doing twice).
    """
    spec, model = parse_dispersion(config) if parsed is None else parsed
    source = config.source
    if samples is not None:
        if samples <= 0:
            raise ConfigError(source, "dispersion.samples", f"a positive sample count (--samples), got {samples}")
        spec = spec.model_copy(update={"samples": samples})
    if batch_size is not None:
        if batch_size <= 0:
            raise ConfigError(source, "dispersion.batch_size", f"a positive batch size (--batch-size), got {batch_size}")
        spec = spec.model_copy(update={"batch_size": batch_size})
    problem = nominal_problem(config, model)
    success_codes = success_statuses(config, spec)
    radius = float(problem.planet.radius_m)
    entry = np.asarray(problem.initial_state)
    rule = None
    if spec.stop is not None:
        s = spec.stop
        if s.outcome not in OUTCOME_NAMES:
            raise ConfigError(source, "dispersion.stop.outcome", f"one of {list(OUTCOME_NAMES)}, got {s.outcome!r}")
        rule = ds.percentile_stop_rule(
            s.outcome, s.percentile, s.confidence, s.tolerance, s.relative_tolerance, s.min_samples,
            lambda outs: outcome_columns(outs, entry, radius, success_codes),
        )
    start = time.perf_counter()
    record = run_samples(
        model, problem, spec.samples, spec.batch_size,
        integrator=spec.integrator, rk4_dt_s=spec.rk4_dt_s, levels_m=_levels(config, problem, spec),
        devices=devices, checkpoint_dir=checkpoint_dir, run_fingerprint=run_fingerprint(config, spec),
        resume=resume, progress=progress, stop_rule=rule, on_batch=on_batch,
    )
    arrays, summary = summarise(config, spec, model, record, problem, success_codes, spec.samples)
    summary["total_wall_time_s"] = time.perf_counter() - start
    return DispersionResult(samples=arrays, summary=summary, record=record)


def command_dispersion(args) -> int:
    """CLI handler of ``edla-jax dispersion CONFIG [--out DIR] [--samples N]
    [--batch-size B] [--resume] [--no-plots]``."""
    config = load_config(args.config)
    parsed = parse_dispersion(config)  # bad input ends here, before anything is written
    from .io import ResultWriter

    out = Path(args.out)
    checkpoints = out / "checkpoints"
    result = run_dispersion(
        config, samples=args.samples, batch_size=args.batch_size, checkpoint_dir=checkpoints,
        resume=args.resume, progress=True, parsed=parsed,
    )
    with ResultWriter(out) as w:
        w.write_npz("samples.npz", result.samples)
        w.write_json("summary.json", result.summary)
        if not args.no_plots:
            from .dispersion_plots import plot_dispersion  # matplotlib: only when plotting

            plot_dispersion(result.samples, result.summary, w.path)
    shutil.rmtree(checkpoints, ignore_errors=True)
    s = result.summary
    stats = s["statistics"]

    def p(name, q="99.87"):
        v = stats[name]["percentiles"].get(q)
        return math.nan if v is None else v

    fails = ", ".join(f"{k} {v}" for k, v in s["failures"].items() if v) or "none"
    ell = s["footprint"]
    axes = (
        f"{ell['semi_major_m'] / 1e3:.2f} x {ell['semi_minor_m'] / 1e3:.2f} km" if ell.get("semi_major_m") is not None else "n/a"
    )
    print(
        f"{args.config}: {s['samples']} samples in {s['wall_time_s']:.1f} s ({s['samples_per_second']:.0f}/s on "
        f"{s['devices']} {s['platform']} device(s)); failures: {fails}; 99.87 %: peak heat rate "
        f"{p('peak_heat_rate_W_m2') / 1e3:.1f} kW/m^2, peak load {p('peak_load_factor_g'):.2f} g, heat load "
        f"{p('heat_load_J_m2') / 1e6:.2f} MJ/m^2; 3-sigma footprint {axes}"
    )
    print(f"results in {out.resolve()}")
    return 0
