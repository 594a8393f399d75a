"""A Monte Carlo of an entry problem: samples, outcomes, failures and statistics.

:func:`monte_carlo` flies ``samples`` dispersed copies of a problem (the batch runner of
:mod:`edla_jax.dispersion.runner`: sharded over every device, in batches of bounded
memory) and returns a :class:`MonteCarloResult`: each sample's inputs and named outcome
columns, its status and outcome class, and the statistics of the successful samples
(moments, percentiles with distribution-free intervals, exceedance probabilities of the
limits, the landing footprint). Failures are counted, never averaged in.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..dynamics import LAT, LON, PSI, V
from ..guidance import GuidedFlight, GuidedSimulation
from ..simulation import EntryProblem, FlightOutcome, TrajectoryStatus
from . import statistics as ds
from .distributions import Dispersion
from .model import DispersionModel, build_dispersion_model, nominal_problem, success_statuses
from .runner import Batch, RunRecord, SharedFixedStepBatches, run_samples
from .step_selection import StepChoice, choose_rk4_step

__all__ = [
    "FAILURE_KINDS",
    "FINAL_NAMES",
    "GUIDED_OUTCOMES",
    "OUTCOME_LIMITS",
    "OUTCOME_NAMES",
    "SCALAR_OUTCOMES",
    "MonteCarloResult",
    "PercentileStop",
    "envelope_levels_mps",
    "failure_kind",
    "monte_carlo",
    "outcome_columns",
    "summarise",
]

FINAL_NAMES = ("final_h_m", "final_lon_rad", "final_lat_rad", "final_v_mps", "final_gamma_rad", "final_psi_rad", "final_m_kg")
SCALAR_OUTCOMES = ("peak_heat_rate_W_m2", "heat_load_J_m2", "peak_load_factor_g", "peak_dynamic_pressure_Pa", "t_final_s")
#: The per-sample outcome columns of a Monte Carlo.
OUTCOME_NAMES = (*FINAL_NAMES, *SCALAR_OUTCOMES, "downrange_m", "crossrange_m")
#: The further columns of a guided Monte Carlo: the fields :class:`edla_jax.guidance.GuidedFlight` adds
#: to a flight outcome (its per-cycle history is not a column).
GUIDED_OUTCOMES = tuple(f.name for f in dataclasses.fields(GuidedFlight)
                        if f.name not in {g.name for g in dataclasses.fields(FlightOutcome)} | {"history"})
#: Limit names and the outcome each bounds.
OUTCOME_LIMITS = {
    "max_heat_rate_W_m2": "peak_heat_rate_W_m2",
    "max_heat_load_J_m2": "heat_load_J_m2",
    "max_load_factor_g": "peak_load_factor_g",
    "max_dynamic_pressure_Pa": "peak_dynamic_pressure_Pa",
}
#: The outcome classes of a failed sample (``speed_reached`` only where it is not a success).
FAILURE_KINDS = ("crash", "skip_out", "max_time", "non_finite", "solver_failure", "invalid_input")


def outcome_columns(outcomes: Mapping[str, np.ndarray], entry_state: np.ndarray, radius_m: float,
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
    for name in GUIDED_OUTCOMES:
        if name in outcomes:
            cols[name] = np.asarray(outcomes[name], dtype=float)
    status = np.asarray(outcomes["status"])
    finite = np.all(np.stack([np.isfinite(cols[n]) for n in cols]), axis=0)
    ok = np.isin(status, success_codes) & finite
    return cols, ok


def failure_kind(status: np.ndarray, ok: np.ndarray, success_codes: tuple[int, ...]) -> np.ndarray:
    """Per-sample outcome class: ``success`` or the failure's name (the status name;
    ``crash`` for reaching the altitude event when it is not a success; ``non_finite``
    for a success status with a non-finite outcome)."""
    names = np.asarray(TrajectoryStatus.names() + ("crash",), dtype=object)
    crash = (status == TrajectoryStatus.altitude_reached) & ~np.isin(status, success_codes)
    kinds = names[np.where(crash, len(TrajectoryStatus), status)]
    kinds = np.where(ok, "success", kinds)
    bad_finite = np.isin(status, success_codes) & ~ok
    return np.where(bad_finite, "non_finite", kinds)


def envelope_levels_mps(problem: EntryProblem, levels: int) -> np.ndarray:
    """Speed levels of the altitude-speed envelope: from the target speed (or 2 % of the
    entry speed) up to, not including, the entry speed, m/s."""
    top = float(problem.initial_state[V])
    bottom = max(float(problem.termination.speed_mps), 0.02 * top)
    return np.linspace(bottom, top, levels + 1)[:-1]


@dataclass(frozen=True)
class PercentileStop:
    """Stop a Monte Carlo once the ``confidence`` interval of the ``percentile`` of
    ``outcome`` (over the successful samples) is narrower than ``tolerance`` (the outcome's
    unit) or ``relative_tolerance`` times the estimate, after at least ``min_samples``."""

    outcome: str = "peak_heat_rate_W_m2"
    percentile: float = 99.87
    tolerance: float | None = None
    relative_tolerance: float | None = None
    confidence: float = 0.95
    min_samples: int = 1000

    def __post_init__(self):
        if self.outcome not in OUTCOME_NAMES:
            raise ValueError(f"outcome: expected one of {list(OUTCOME_NAMES)}, got {self.outcome!r}")
        if (self.tolerance is None) == (self.relative_tolerance is None):
            raise ValueError("tolerance, relative_tolerance: give exactly one")
        if not 0 < self.percentile < 100:
            raise ValueError(f"percentile: expected a number in (0, 100), got {self.percentile}")
        if not 0 < self.confidence < 1:
            raise ValueError(f"confidence: expected a number in (0, 1), got {self.confidence}")


@dataclass
class MonteCarloResult:
    """What a Monte Carlo found (host NumPy arrays, one entry per sample).

    Attributes:
        problem: the nominal problem, wrapped (:func:`nominal_problem`).
        model: the dispersion model.
        record: the raw run (inputs, outcomes, timings).
        inputs: each dispersed input's values, under its name and in its unit.
        columns: the outcome columns (:data:`OUTCOME_NAMES`, and :data:`GUIDED_OUTCOMES` when guided).
        status: the :class:`~edla_jax.simulation.TrajectoryStatus` codes.
        ok: success (a success status and finite outcomes).
        kinds: ``success`` or the failure class (:func:`failure_kind`).
        success_codes: the status codes that count as a success.
        envelope_speeds_mps: the speed levels of ``record.outcomes["envelope_altitude_m"]``.
        statistics: per outcome column, :func:`~edla_jax.dispersion.describe` of the
            successful samples with the percentiles' intervals.
        exceedance: per limit, the probability of exceeding it with its interval.
        footprint: the 3-sigma (downrange, crossrange) ellipse of the successes.
        status_counts, failures: counts per status name and per failure class.
        confidence: the confidence of the intervals.
        limits: the outcome limits whose exceedance is reported.
        step_choice: for ``integrator = "auto"``, the step
            :func:`~edla_jax.dispersion.choose_rk4_step` chose (None otherwise).
    """

    problem: EntryProblem
    model: DispersionModel
    record: RunRecord
    inputs: dict[str, np.ndarray]
    columns: dict[str, np.ndarray]
    status: np.ndarray
    ok: np.ndarray
    kinds: np.ndarray
    success_codes: tuple[int, ...]
    envelope_speeds_mps: np.ndarray
    statistics: dict
    exceedance: dict
    footprint: dict
    status_counts: dict
    failures: dict
    confidence: float
    limits: dict = field(default_factory=dict)
    step_choice: StepChoice | None = None

    @property
    def num_samples(self) -> int:
        return self.record.num_samples


def summarise(problem: EntryProblem, model: DispersionModel, record: RunRecord, success_codes: tuple[int, ...],
              envelope_speeds_mps: np.ndarray, limits: Mapping[str, float] | None = None,
              confidence: float = 0.95) -> MonteCarloResult:
    """The :class:`MonteCarloResult` of a finished run."""
    limits = dict(limits or {})
    for key in limits:
        if key not in OUTCOME_LIMITS:
            raise ValueError(f"limits: unknown limit {key!r} (expected one of {sorted(OUTCOME_LIMITS)})")
    radius = float(problem.planet.radius_m)
    cols, ok = outcome_columns(record.outcomes, np.asarray(problem.initial_state), radius, success_codes)
    status = np.asarray(record.outcomes["status"], dtype=np.int32)
    kinds = failure_kind(status, ok, success_codes)
    values = record.inputs["values"]
    inputs = {key: values[:, j] for j, key in enumerate(model.keys)}
    good = {name: cols[name][ok] for name in cols}
    statistics = {}
    for name in cols:
        entry = ds.describe(good[name])
        entry["percentile_intervals"] = {f"{p:g}": [lo, hi] for p, (_, lo, hi) in
                                         zip(ds.PERCENTILES, ds.percentile_intervals(good[name], ds.PERCENTILES, confidence))}
        statistics[name] = entry
    exceed = {k: {"outcome": OUTCOME_LIMITS[k], **ds.exceedance(good[OUTCOME_LIMITS[k]], v, confidence)}
              for k, v in limits.items()}
    ellipse = ds.footprint_ellipse(good["downrange_m"], good["crossrange_m"], 3.0)
    if ok.any():
        ellipse["centre_lat_deg"] = float(np.degrees(np.mean(good["final_lat_rad"])))
        ellipse["centre_lon_deg"] = float((np.degrees(np.mean(good["final_lon_rad"])) + 180.0) % 360.0 - 180.0)
    counts = {s.name: int(np.sum(status == s)) for s in TrajectoryStatus}
    speed_fails = () if TrajectoryStatus.speed_reached in success_codes else ("speed_reached",)
    # Every failure class, zeros included, so a reader (or a program) need not guess the keys.
    failures = {k: int(np.sum(kinds == k)) for k in (*FAILURE_KINDS, *speed_fails)}
    return MonteCarloResult(
        problem=problem, model=model, record=record, inputs=inputs, columns=cols, status=status, ok=ok, kinds=kinds,
        success_codes=tuple(success_codes), envelope_speeds_mps=np.asarray(envelope_speeds_mps),
        statistics=statistics, exceedance=exceed, footprint=ellipse, status_counts=counts, failures=failures,
        confidence=confidence, limits=limits,
    )


def monte_carlo(
    problem: EntryProblem,
    dispersion: Dispersion | DispersionModel,
    samples: int,
    *,
    batch_size: int = 10_000,
    integrator: str = "diffrax",
    rk4_dt_s: float = 1.0,
    envelope_levels: int = 40,
    success: Sequence[str] | None = None,
    limits: Mapping[str, float] | None = None,
    confidence: float = 0.95,
    stop: PercentileStop | None = None,
    devices=None,
    done: Sequence[Batch] = (),
    on_batch: Callable[[Batch, int], None] | None = None,
    lanes: int | None = None,
    guidance: GuidedSimulation | None = None,
    auto_tolerances: Mapping[str, float] | None = None,
    shared: SharedFixedStepBatches | None = None,
) -> MonteCarloResult:
    """Fly ``samples`` dispersed copies of ``problem`` and summarise them.

    Args:
        problem: the nominal problem (it is wrapped by :func:`nominal_problem`).
        dispersion: what is dispersed (or a model already built from it, e.g. with a
            config's exact nominal values).
        samples: sample count (samples ``0 .. samples - 1`` of the dispersion's seed).
        batch_size: samples per compiled call (over every device).
        integrator: ``"diffrax"`` (the adaptive solver of
            :func:`~edla_jax.simulation.simulate`), ``"rk4"`` (the fixed-step batch
            integrator, step ``rk4_dt_s``, lane-streamed) or ``"auto"`` (the fixed-step
            integrator at the step :func:`~edla_jax.dispersion.choose_rk4_step` chooses
            with ``auto_tolerances``, the adaptive one where no step meets them; the
            choice is in the result's ``step_choice``).
        envelope_levels: speed levels of the altitude-speed envelope.
        success: the status names that count as a success (default
            :func:`success_statuses`).
        limits: outcome limits (:data:`OUTCOME_LIMITS` names) whose exceedance is reported.
        confidence: of the percentile and exceedance intervals.
        stop: an adaptive stopping rule.
        devices: the devices to shard over (default: every device JAX sees).
        done, on_batch: continue after an earlier run's batches; a callback after each
            batch (see :func:`~edla_jax.dispersion.run_samples`).
        lanes: rk4: trajectories in flight per device.
        auto_tolerances: ``"auto"``: keyword arguments of
            :func:`~edla_jax.dispersion.choose_rk4_step` (``landing_tolerance_m``,
            ``peak_tolerance``, ...).
        guidance: fly every sample with this guidance in the loop (the true state is the
            dispersed problem, the law keeps its own nominal onboard model; ``integrator``
            is then not used); the columns gain :data:`GUIDED_OUTCOMES`.
        shared: the rk4 path: the batch program of the step check that chose
            ``rk4_dt_s`` (:class:`~edla_jax.dispersion.SharedFixedStepBatches`, built for
            this ``problem``, model, ``samples``, ``batch_size``, ``envelope_levels``,
            ``devices`` and ``lanes``): the run reuses its program and its first batch.
            ``"auto"`` builds its own.
    """
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ValueError(f"samples: expected an integer >= 1, got {samples!r}")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size: expected an integer >= 1, got {batch_size!r}")
    if integrator not in ("auto", "diffrax", "rk4"):
        raise ValueError(f"integrator: expected 'auto', 'diffrax' or 'rk4', got {integrator!r}")
    model = dispersion if isinstance(dispersion, DispersionModel) else build_dispersion_model(problem, dispersion)
    levels = envelope_levels_mps(problem, envelope_levels)
    choice = None
    if integrator == "auto" and guidance is None:
        if shared is None:
            shared = SharedFixedStepBatches(model, problem, samples, batch_size, levels, devices, lanes)
        choice = choose_rk4_step(problem, model, **dict(auto_tolerances or {}), shared=shared)
        integrator, rk4_dt_s = choice.integrator, (choice.rk4_dt_s if choice.rk4_dt_s is not None else rk4_dt_s)
    if shared is not None:
        shared.require(model, nominal=problem)
    wrapped = shared.problem if shared is not None else nominal_problem(problem, model)
    success_codes = success_statuses(problem.termination, None if success is None else tuple(success))
    radius = float(problem.planet.radius_m)
    entry = np.asarray(problem.initial_state)
    rule = None
    if stop is not None:
        rule = ds.percentile_stop_rule(
            stop.outcome, stop.percentile, stop.confidence, stop.tolerance, stop.relative_tolerance, stop.min_samples,
            lambda outs: outcome_columns(outs, entry, radius, success_codes),
        )
    record = run_samples(model, wrapped, samples, batch_size, integrator=integrator, rk4_dt_s=rk4_dt_s, levels_m=levels,
                         devices=devices, done=done, on_batch=on_batch, stop_rule=rule, lanes=lanes, guidance=guidance,
                         shared=shared)
    return dataclasses.replace(summarise(wrapped, model, record, success_codes, levels, limits, confidence),
                               step_choice=choice)
