"""``edla-jax dispersion``: a Monte Carlo over the config's ``[dispersion]`` table.

:func:`run_dispersion` reads the table into the library's objects
(:func:`~edla_jax.config.parse_dispersion`), runs :func:`~edla_jax.dispersion.monte_carlo`
(with a checkpoint per batch where asked for, and a resume from them) and returns the
``samples.npz`` arrays and the ``summary.json`` dict. With a ``[guidance]`` table every
sample is flown in closed loop (:func:`edla_jax.config.guidance_of`): the samples gain the
guided columns (``miss_m``, ``reversals``, ...), the summary a ``guidance`` block
(:func:`edla_jax.jobs.guided.guided_dispersion_summary`), and a few samples are flown
again with their per-cycle bank histories.
"""

from __future__ import annotations

import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

from ..config import (
    MAX_BATCH_SIZE,
    MAX_RK4_STEPS,
    MAX_SAMPLES,
    Config,
    ConfigError,
    build_problem,
    guidance_of,
    limits_of,
    parse_dispersion,
    parse_guidance,
    resolved_guidance,
    resolved,
    stop_rule_of,
)
from ..config.dispersion import DispersionSpec, check_dispersion_memory
from ..dispersion import (
    OUTCOME_NAMES,
    Batch,
    MonteCarloResult,
    RunRecord,
    SharedFixedStepBatches,
    StepChoice,
    choose_rk4_step,
    describe,
    ellipse_outline_m,
    envelope_levels_mps,
    lonlat_of_downrange_crossrange,
    monte_carlo,
)
from ..dispersion.distributed import from_first, is_main_process, share_batches, wait_for_all
from ..io import statistics_in_degrees, wrap_deg
from ..lazy_imports import import_in_background
from ..dynamics import LAT, LON, PSI
from ..simulation import STATUS_NAMES, TrajectoryStatus
from .common import fingerprint, load_dispersion_batches, progress_bar, save_dispersion_batch
from .guided import HISTORY_SAMPLES, guided_dispersion_summary, guided_limits, history_sample_indices, sample_histories
from .samples import sample_axes

__all__ = ["OUTCOME_NAMES", "DispersionResult", "footprint_outline_deg", "nominal_landing_deg", "run_dispersion",
           "run_fingerprint", "samples_and_summary"]


@dataclass(frozen=True)
class DispersionResult:
    """What ``edla-jax dispersion`` writes: the samples (every input and outcome in
    float64, with the profiles' axes; :func:`edla_jax.jobs.sample_table` lays them out for
    ``samples.npz`` and the tables), ``summary.json``,
    and the raw run record and the Monte Carlo result (for plots and tests); for a guided
    dispersion, the per-cycle histories of a few samples (``guidance_histories.npz``:
    :func:`edla_jax.jobs.guided.sample_histories`)."""

    samples: dict[str, np.ndarray]
    summary: dict
    record: RunRecord
    result: MonteCarloResult | None = None
    histories: dict[str, np.ndarray] | None = None

    def footprint_outline_deg(self, points: int = 73) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """The footprint ellipse of ``summary["footprint"]`` on the ground: its outline,
        (points, 2) (longitude, latitude) deg, closed, and its centre (2,), or
        ``(None, None)`` for a run of too few successful samples."""
        return footprint_outline_deg(self.result, points)


def footprint_outline_deg(mc: MonteCarloResult | None, points: int = 73) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
    """:meth:`DispersionResult.footprint_outline_deg` of a Monte Carlo result: the ellipse's
    (downrange, crossrange) outline mapped back to the ground from the nominal entry point
    and heading (the frame :func:`~edla_jax.dispersion.downrange_crossrange_m` measures in)."""
    outline = None if mc is None else ellipse_outline_m(mc.footprint, points)
    if outline is None:
        return None, None
    entry, radius = np.asarray(mc.problem.initial_state), float(mc.problem.planet.radius_m)
    down = np.append(outline[0], mc.footprint["centre_downrange_m"])
    cross = np.append(outline[1], mc.footprint["centre_crossrange_m"])
    lon, lat = lonlat_of_downrange_crossrange(entry[LON], entry[LAT], entry[PSI], down, cross, radius)
    lonlat = np.degrees(np.column_stack([lon, lat]))
    return lonlat[:-1], lonlat[-1]


def nominal_landing_deg(config: Config, parsed: tuple | None = None) -> tuple[float, float]:
    """Where the config's undispersed flight lands, (latitude, longitude) deg, which the
    footprint figures mark beside the samples' landings: its ``edla-jax simulate`` flight
    (the adaptive solver, with the config's controls). For a dispersion without guidance,
    it is flown through the program of the automatic step's reference samples
    (:func:`~edla_jax.dispersion.nominal_outcome`: the same solver and physics), which the
    run has compiled or loaded already; ``parsed`` is ``parse_dispersion(config)`` where
    the caller has it."""
    if config.guidance is not None or config.phases or config.dispersion is None:
        from .simulate import run_simulate

        final = run_simulate(config).summary["final"]
        return float(final["latitude_deg"]), float(final["longitude_deg"])
    from ..dispersion import nominal_outcome

    _, model = parse_dispersion(config) if parsed is None else parsed
    final = np.asarray(nominal_outcome(model, build_problem(config), np.zeros(2)).final_state)
    return float(np.degrees(final[LAT])), wrap_deg(float(np.degrees(final[LON])), -180.0)  # as simulate's summary


def run_fingerprint(cfg: Config, spec: DispersionSpec, choice: StepChoice | None = None) -> str:
    """What determines sample i's outcome: everything but the sample count, the batch
    size and the stopping rule (the guidance table, where there is one, with its
    defaults filled in), and for ``integrator = "auto"`` the integrator and step chosen
    (``choice``), so that checkpoints flown at another step are never resumed."""
    out = resolved(cfg)
    disp = dict(out.get("dispersion") or {})
    for key in ("samples", "batch_size", "stop"):
        disp.pop(key, None)
    if choice is not None:
        disp["auto_choice"] = {"integrator": choice.integrator, "rk4_dt_s": choice.rk4_dt_s}
    out["dispersion"] = disp
    if cfg.guidance is not None:
        out["guidance"] = resolved_guidance(cfg)
    return fingerprint(out)


def samples_and_summary(cfg: Config, spec: DispersionSpec, mc: MonteCarloResult,
                        samples_requested: int) -> tuple[dict[str, np.ndarray], dict]:
    """The samples (float64, see :class:`DispersionResult`) and the ``summary.json`` dict
    of a finished Monte Carlo."""
    model, record, cols, ok, status = mc.model, mc.record, mc.columns, mc.ok, mc.status
    n = record.num_samples
    samples: dict[str, np.ndarray] = {"sample_index": np.arange(n, dtype=np.int64)}
    samples.update(mc.inputs)
    if model.density is not None:
        samples["atmosphere.log_density_nodes"] = record.inputs["log_density_nodes"]
        samples["atmosphere.log_density_altitudes_m"] = np.asarray(model.density.start_m) + np.asarray(model.density.spacing_m) * np.arange(model.num_density_nodes)
    if model.wind is not None:
        nodes = np.asarray(record.inputs["wind_nodes_mps"])
        samples["wind.east_nodes_mps"], samples["wind.north_nodes_mps"] = nodes[:, 0, :], nodes[:, 1, :]
        samples["wind.node_altitudes_m"] = (np.asarray(model.wind.start_m)
                                            + np.asarray(model.wind.spacing_m) * np.arange(model.wind.num_nodes))
    samples.update(cols)
    samples["status"] = status
    samples["success"] = ok
    samples["num_steps"] = np.asarray(record.outcomes["num_steps"])
    samples["landing_lon_deg"] = (np.degrees(cols["final_lon_rad"]) + 180.0) % 360.0 - 180.0
    samples["landing_lat_deg"] = np.degrees(cols["final_lat_rad"])
    samples["envelope_altitude_m"] = record.outcomes["envelope_altitude_m"]
    samples["envelope_speed_mps"] = mc.envelope_speeds_mps
    success_codes = mc.success_codes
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
        "success_statuses": [TrajectoryStatus(c).name for c in success_codes],
        "status_codes": {name: code for code, name in enumerate(STATUS_NAMES)},
        "status_counts": mc.status_counts,
        "failures": mc.failures,
        # Per outcome, the samples where it is not finite (such a sample is never a success).
        "nonfinite_counts": {(name[:-4] + "_deg" if name.endswith("_rad") else name):
                             int(np.sum(~np.isfinite(np.asarray(col, dtype=float))))
                             for name, col in cols.items() if not np.all(np.isfinite(np.asarray(col, dtype=float)))},
        "statistics": statistics_in_degrees(mc.statistics),
        "exceedance": mc.exceedance,
        "footprint": mc.footprint,
        "inputs": {key: describe(samples[key]) for key in model.keys},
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
        "sample_axes": sample_axes(samples),
        "config": resolved(cfg),
    }
    if cfg.guidance is not None:
        summary["config"]["guidance"] = resolved_guidance(cfg)
    return samples, summary


def choose_integrator(config: Config, spec: DispersionSpec, model, problem,
                      shared: SharedFixedStepBatches | None = None) -> tuple[str, float, StepChoice]:
    """``integrator = "auto"``: the integrator and step of
    :func:`~edla_jax.dispersion.choose_rk4_step` at the table's tolerances (its
    fixed-step flights through ``shared``, the run's program, where given), with one line
    on stderr saying what was chosen; a fallback to the adaptive solver checks that its
    batches fit in memory."""
    choice = choose_rk4_step(problem, model, landing_tolerance_m=spec.auto_landing_tolerance_m,
                             peak_tolerance=spec.auto_peak_tolerance, max_steps=MAX_RK4_STEPS, shared=shared)
    land, peak = choice.worst_landing_difference_m, choice.worst_peak_relative_difference
    if choice.integrator == "rk4":
        print(f"dispersion: integrator auto: rk4 step {choice.rk4_dt_s:g} s (on {choice.checked_samples} samples "
              f"against the adaptive solver: landing within {land:.3g} m <= {spec.auto_landing_tolerance_m:g} m, "
              f"peaks within {peak:.3g} <= {spec.auto_peak_tolerance:g})", file=sys.stderr)
        return "rk4", float(choice.rk4_dt_s), choice
    print(f"dispersion: integrator auto: no rk4 step down to {choice.steps_tried_s[-1]:g} s meets landing "
          f"{spec.auto_landing_tolerance_m:g} m and peaks {spec.auto_peak_tolerance:g} (at it: {land:.3g} m, "
          f"{peak:.3g}); using the adaptive solver", file=sys.stderr)
    check_dispersion_memory(config, spec.model_copy(update={"integrator": "diffrax"}), model)
    return "diffrax", spec.rk4_dt_s, choice


def integrator_selection(spec: DispersionSpec, choice: StepChoice | None) -> dict:
    """``summary.json``'s ``integrator_selection``: the integrator asked for and used,
    and for ``"auto"`` the chosen step, the checked samples and the achieved accuracy
    against the adaptive solver beside the tolerances."""
    if choice is None:
        return {"requested": spec.integrator, "used": spec.integrator,
                "rk4_dt_s": spec.rk4_dt_s if spec.integrator == "rk4" else None}
    fields = choice.as_dict()
    return {"requested": "auto", "used": fields.pop("integrator"), **fields}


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
    parsed: tuple | None = None,
    history_samples: int = HISTORY_SAMPLES,
) -> DispersionResult:
    """Run the config's dispersion (``edla-jax dispersion``) and return what it writes.

    Args:
        samples, batch_size: override ``dispersion.samples`` / ``dispersion.batch_size``.
        checkpoint_dir: write a checkpoint per batch there (and resume from it when
            ``resume``). Several processes (:mod:`edla_jax.distributed`): every process
            calls this alike; process 0 alone reads and writes the checkpoints, hands the
            batches it resumes to the others, and shows the progress bar.
        devices: the devices to shard over (default: all of ``jax.devices()``).
        on_batch: ``f(done, total)`` after each batch (its checkpoint is written on a
            thread of its own, and on disk when the run returns or raises).
        parsed: ``parse_dispersion(config)`` if the caller has it already (building the
            model runs its conversions eagerly: not worth doing twice).
        history_samples: guided: samples flown again with their bank histories
            (:func:`edla_jax.jobs.guided.history_sample_indices`; 0: none).
    """
    spec, model = parse_dispersion(config) if parsed is None else parsed
    source = config.source
    if samples is not None:
        if not 0 < samples <= MAX_SAMPLES:
            raise ConfigError(source, "dispersion.samples",
                              f"a sample count in 1 ... {MAX_SAMPLES} (--samples), got {samples}")
        spec = spec.model_copy(update={"samples": samples})
    if batch_size is not None:
        if not 0 < batch_size <= MAX_BATCH_SIZE:
            raise ConfigError(source, "dispersion.batch_size",
                              f"a batch size in 1 ... {MAX_BATCH_SIZE} (--batch-size), got {batch_size}")
        spec = spec.model_copy(update={"batch_size": batch_size})
    if samples is not None or batch_size is not None:
        check_dispersion_memory(config, spec, model)
    stop = stop_rule_of(config, spec)
    problem = build_problem(config)
    guided_spec = parse_guidance(config) if config.guidance is not None else None
    guided = guidance_of(config, problem, guided_spec) if guided_spec is not None else None
    limits = limits_of(config, spec)
    if guided_spec is not None:
        limits = guided_limits(guided_spec, limits)
    # Several processes: they meet before any work whose length may differ between them.
    # On CPUs the first collective sets up Gloo's channels, which waits only 30 s for the
    # last process to come; later collectives wait as long as it takes.
    wait_for_all()
    integrator, rk4_dt_s, choice, shared = spec.integrator, spec.rk4_dt_s, None, None
    start = time.perf_counter()
    if guided is None and spec.integrator == "auto":
        # The check flies the run's first batch through the run's program, compiled while
        # the adaptive reference flies (one process; several check on each alone).
        shared = SharedFixedStepBatches(model, problem, spec.samples, spec.batch_size,
                                        envelope_levels_mps(problem, spec.envelope_levels), devices)
        integrator, rk4_dt_s, choice = choose_integrator(config, spec, model, problem, shared)
        if jax.process_count() > 1:  # every process flies process 0's choice
            rk4, dt = from_first((np.int32(integrator == "rk4"), np.float64(np.nan if rk4_dt_s is None else rk4_dt_s)))
            # the fallback to diffrax carries the spec's step, None when it names none
            integrator, rk4_dt_s = ("rk4", float(dt)) if rk4 else ("diffrax", spec.rk4_dt_s)
    selection_s = time.perf_counter() - start
    run_fp = run_fingerprint(config, spec, choice)
    main = is_main_process()  # several processes: only process 0 reads and writes checkpoints
    folder = Path(checkpoint_dir) if checkpoint_dir is not None and main else None
    done: list[Batch] = []
    refused = None
    if folder is not None:
        if resume and folder.exists():
            try:
                done = load_dispersion_batches(folder, run_fp)
            except ConfigError as err:
                refused = {"path": err.path, "key": err.key, "expected": err.expected}
        elif folder.exists():
            for old in folder.glob("samples_*_*.ckpt"):
                old.unlink()
        if refused is None:
            folder.mkdir(parents=True, exist_ok=True)
    if jax.process_count() > 1:  # process 0's finished batches (or its refusal), on every process
        done, refused = share_batches(done, refused)
    if refused is not None:
        raise ConfigError(refused["path"], refused["key"], refused["expected"])
    resumed = sum(min(b.stop, spec.samples) - b.start for b in done if b.start < spec.samples)
    progress = progress and main
    bar = progress_bar(spec.samples, "dispersion", unit="samples", initial=min(resumed, spec.samples)) if progress else None

    # The checkpoints are written on a thread of their own (in order), while the devices
    # fly the next batch: serialising, writing and syncing a batch's file is host work
    # the run need not wait for. Every batch handed over is on disk before the run
    # returns or raises. A failed write fails the run (at the next batch, or at the end)
    # and no later batch is written, so the files on disk are the batches before it.
    writes = ThreadPoolExecutor(1, thread_name_prefix="edla-checkpoint") if folder is not None else None
    write_errors: list[BaseException] = []

    def write(batch: Batch) -> None:
        if not write_errors:
            try:
                save_dispersion_batch(folder, batch, run_fp)
            except BaseException as err:
                write_errors.append(err)

    def after_batch(batch: Batch, total: int) -> None:
        if writes is not None:
            if write_errors:
                raise write_errors[0]
            writes.submit(write, batch)
        if bar is not None:
            bar.update(batch.stop - batch.start)
        if on_batch is not None:
            on_batch(batch.stop, total)

    # The statistics import scipy.special, which takes a fraction of a second: imported
    # while the batches fly, when this thread is mostly waiting for the devices.
    import_in_background("scipy.special")
    try:
        mc = monte_carlo(
            problem, model, spec.samples, batch_size=spec.batch_size, integrator=integrator, rk4_dt_s=rk4_dt_s,
            envelope_levels=spec.envelope_levels, success=None if spec.success is None else tuple(spec.success),
            limits=limits, confidence=spec.confidence, stop=stop, devices=devices, done=done,
            on_batch=after_batch, guidance=guided, shared=shared,
        )
    finally:
        if writes is not None:
            writes.shutdown(wait=True)
        if bar is not None:
            bar.close()
    if write_errors:
        raise write_errors[0]
    arrays, summary = samples_and_summary(config, spec, mc, spec.samples)
    summary["integrator"] = integrator
    summary["rk4_dt_s"] = rk4_dt_s if integrator == "rk4" else None
    summary["integrator_selection"] = integrator_selection(spec, choice)
    if choice is not None:
        summary["integrator_selection"]["wall_time_s"] = selection_s
    histories = None
    if guided is not None:
        summary["integrator"], summary["rk4_dt_s"] = "guided", None
        summary["integrator_selection"] = {"requested": spec.integrator, "used": "guided"}
        summary["guidance"] = guided_dispersion_summary(config, guided_spec, mc)
        # Flown again for guidance_histories.npz, which process 0 alone writes.
        histories = sample_histories(mc, guided, history_sample_indices(mc, history_samples if main else 0))
        summary["guidance"]["history_samples"] = [int(i) for i in histories.get("sample_index", [])]
    summary["total_wall_time_s"] = time.perf_counter() - start
    return DispersionResult(samples=arrays, summary=summary, record=mc.record, result=mc, histories=histories)
