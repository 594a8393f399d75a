"""Robust optimisation: control schedules that optimise statistics of a dispersion.

The objective and the constraints are statistics (:mod:`edla_jax.optimise.robust_stats`) of
the outcomes of a *fixed* set of N dispersed samples (drawn once: common random numbers),
e.g. for Apollo 10::

    minimise   q_0.99(miss distance)
    subject to P(peak load factor > 8 g) <= 0.001,   q_0.9987(peak heat rate) <= limit

Every evaluation flies all N samples with the dispersion's fixed-step RK4
(:func:`edla_jax.simulation.simulate_fixed_step`), each sample to its own terminal event
(the event time is located inside its step and differentiated through), with the free
control nodes written into every sample. The statistics are smooth functions of the
samples' outcomes, the outcomes smooth functions of the nodes, so the rows ``[f, g]`` have
an exact Jacobian: forward mode, one tangent per node, through the while loop of every
sample. :class:`RobustOptimisation` is an
:class:`~edla_jax.optimise.AbstractConstrainedProblem`, so the SQP solves it as it solves
the nominal problem.

The schedule's span is fixed (each sample ends on its own event: one shared final time
would not mean anything); the nodes keep their bounds as solver bounds. An exceedance
constraint ``P(x > T) <= p`` enters as the equivalent quantile constraint
``q_{1-p}(x) <= T`` (:meth:`RobustOptimisation.rows`). The flights carry the spherical
state by default (:data:`DEFAULT_STATE_FORM`).

A robust optimum is only as good as its samples: :func:`validation_outcomes` flies a
schedule on fresh samples (another seed) with the throughput path of a Monte Carlo.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
import dataclasses
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..dispersion import DispersionInputs, DispersionModel, make_batch_function, nominal_problem
from ..dynamics import LAT, LON, V
from ..models import check_number, great_circle_angle_rad
from ..names import DEFAULT_STATE_FORM  # the configs check it without JAX
from ..simulation import ControlSchedules, EntryProblem, TrajectoryStatus, simulate_fixed_step
from .nominal import FreeNodes, OptimisationResult, run_optimisation
from .robust_stats import STATISTICS, default_bandwidth, smooth_quantile, statistic
from .solvers import Evaluation, History, SolverOptions, StepReport

__all__ = [
    "DEFAULT_STATE_FORM",
    "OUTCOMES",
    "QP_RELAXATION_WEIGHT",
    "RobustConstraint",
    "RobustInfo",
    "RobustObjective",
    "RobustOptimisation",
    "SampleOutcomes",
    "build_robust",
    "optimise_robust",
    "outcomes_of",
    "sample_outcomes",
    "validation_outcomes",
]

#: The SQP's relaxed-QP weight for robust problems (``SolverOptions.qp_relaxation_weight``).
#: Started from an infeasible point (a nominal optimum that violates the statistics'
#: limits), a step box often cannot meet the linearised rows; with this weight a row's
#: multiplier is 1e3 times its remaining linearised violation, so the relaxed step is
#: all but the most feasible one in the box (the statistics' rows are O(1)).
QP_RELAXATION_WEIGHT = 1e3


class SampleOutcomes(eqx.Module):
    """The outcomes of dispersed flights that a robust statistic can read (SI, the suffix
    the unit): each field one value per sample (a leading axis of N, or a scalar for one
    flight).

    Attributes:
        miss_distance_m: great-circle distance from the landing point to the target.
        downrange_m: great-circle distance from the sample's own entry point.
    """

    miss_distance_m: Array
    peak_heat_rate_W_m2: Array
    heat_load_J_m2: Array
    peak_load_factor_g: Array
    peak_dynamic_pressure_Pa: Array
    t_final_s: Array
    final_speed_mps: Array
    downrange_m: Array

    def stacked(self) -> Array:
        """The outcomes side by side, ``(..., len(OUTCOMES))`` in :data:`OUTCOMES` order."""
        return jnp.stack([getattr(self, name) for name in OUTCOMES], axis=-1)

    @classmethod
    def from_stacked(cls, values: Array) -> SampleOutcomes:
        """The inverse of :meth:`stacked`."""
        return cls(*[values[..., j] for j in range(len(OUTCOMES))])


#: The names of :class:`SampleOutcomes`' fields: what a robust statistic can read.
OUTCOMES = tuple(f.name for f in dataclasses.fields(SampleOutcomes))


@dataclass(frozen=True)
class _Statistic:
    outcome: str
    statistic: str
    percentile: float | None = None
    threshold: float | None = None
    bandwidth: float | None = None

    def __post_init__(self):
        if self.outcome not in OUTCOMES:
            raise ValueError(f"outcome: expected one of {OUTCOMES}, got {self.outcome!r}")
        if self.statistic not in STATISTICS:
            raise ValueError(f"statistic: expected one of {STATISTICS}, got {self.statistic!r}")
        for name in ("percentile", "threshold", "bandwidth"):
            check_number(name, getattr(self, name))
        if self.statistic in ("quantile", "cvar") and (self.percentile is None or not 0 < self.percentile < 100):
            raise ValueError(f"percentile: a number in (0, 100): statistic {self.statistic!r} needs it")
        if self.statistic not in ("quantile", "cvar") and self.percentile is not None:
            raise ValueError(f"percentile: no percentile for statistic {self.statistic!r}")
        if self.statistic == "exceedance" and self.threshold is None:
            raise ValueError("threshold: statistic 'exceedance' is P(outcome > threshold) and needs it")
        if self.statistic != "exceedance" and self.threshold is not None:
            raise ValueError(f"threshold: no threshold for statistic {self.statistic!r} (only 'exceedance')")
        check_number("bandwidth", self.bandwidth, positive=True)

    @property
    def name(self) -> str:
        """e.g. ``quantile_99_miss_distance_m`` or ``exceedance_peak_load_factor_g_above_8``."""
        name = _spec_name((self.outcome, self.statistic, self.percentile))
        return f"{name}_above_{self.threshold:g}" if self.statistic == "exceedance" else name


@dataclass(frozen=True)
class RobustObjective(_Statistic):
    """The statistic minimised: ``statistic`` (one of ``robust_stats.STATISTICS``) of
    ``outcome`` (one of :data:`OUTCOMES`), with its ``percentile`` (quantile, cvar, in
    (0, 100)) or ``threshold`` (exceedance, the outcome's unit), and its kernel scale
    ``bandwidth`` (default: frozen from the starting point's samples). ``scale``: the
    objective's normalisation (default: the starting value's magnitude)."""

    scale: float | None = None

    def __post_init__(self):
        super().__post_init__()
        check_number("scale", self.scale, positive=True)


@dataclass(frozen=True)
class RobustConstraint(_Statistic):
    """A constraint ``statistic(outcome) <= limit`` (an exceedance's ``limit`` is a
    probability in (0, 1); it is imposed as ``q_(1 - limit) / threshold - 1 <= 0``)."""

    limit: float = math.inf

    def __post_init__(self):
        super().__post_init__()
        check_number("limit", self.limit, positive=True, optional=False)
        if self.statistic == "exceedance" and not self.limit < 1.0:
            raise ValueError("limit: a probability in (0, 1) for statistic 'exceedance'")
        if self.statistic == "exceedance" and not self.threshold > 0.0:
            raise ValueError("threshold: a number > 0 for an exceedance constraint "
                             "(it is imposed as q_(1-limit) / threshold - 1 <= 0)")


class RobustInfo(eqx.Module):
    """What a report reads from one evaluation: the statistics (objective first, in the
    outcomes' units) and the fraction of samples that did not succeed."""

    statistics: Array
    failed_fraction: Array


def outcomes_of(flight, radius_m, initial_lat_lon, target_rad) -> SampleOutcomes:
    """The :class:`SampleOutcomes` of one or many flights (an
    :class:`~edla_jax.simulation.AbstractOutcome`: final state, peaks, heat load) on a
    planet of radius ``radius_m``, from entry points ``initial_lat_lon`` (rad) to the
    target ``target_rad`` (latitude, longitude, rad)."""
    final_state = flight.final_state
    lat, lon = final_state[..., LAT], final_state[..., LON]
    return SampleOutcomes(
        miss_distance_m=radius_m * great_circle_angle_rad(target_rad[0], target_rad[1], lat, lon),
        peak_heat_rate_W_m2=flight.peak_heat_rate_W_m2,
        heat_load_J_m2=flight.heat_load_J_m2,
        peak_load_factor_g=flight.peak_load_factor_g,
        peak_dynamic_pressure_Pa=flight.peak_dynamic_pressure_Pa,
        t_final_s=flight.t_final_s,
        final_speed_mps=final_state[..., V],
        downrange_m=radius_m * great_circle_angle_rad(initial_lat_lon[0], initial_lat_lon[1], lat, lon),
    )


def _one_sample(problem: EntryProblem, model: DispersionModel, x: DispersionInputs, dt_s: float, target_rad: Array,
                state_form: str = DEFAULT_STATE_FORM) -> tuple[SampleOutcomes, Array]:
    p = model.apply(problem, x)
    r = simulate_fixed_step(p, dt_s, state_form=state_form)
    x0 = p.initial_state
    return outcomes_of(r, p.planet.radius_m, (x0[LAT], x0[LON]), target_rad), r.status


def sample_outcomes(problem: EntryProblem, model: DispersionModel, inputs: DispersionInputs, dt_s: float,
                    target_rad: Array, state_form: str = DEFAULT_STATE_FORM) -> tuple[SampleOutcomes, Array]:
    """Fly every sample of ``inputs`` (a leading axis of N) from ``problem`` with the
    dispersion's fixed-step RK4 (step ``dt_s``, static) and return the per-sample
    :class:`SampleOutcomes` (each (N,)) and the statuses (N,). Pure and differentiable in
    forward mode with respect to every leaf of ``problem`` (the control nodes, the
    vehicle): this is the function the robust statistics compose with. ``state_form``:
    the integrated state (:func:`edla_jax.simulation.simulate_fixed_step`; see
    :data:`DEFAULT_STATE_FORM`)."""
    return jax.vmap(lambda x: _one_sample(problem, model, x, dt_s, target_rad, state_form))(inputs)


class RobustOptimisation(FreeNodes):
    """Statistics of N fixed dispersed samples as the objective and inequality rows of a
    constrained problem (build it with :func:`build_robust`).

    Decision vector: ``[alpha nodes | bank nodes]`` (rad; each part present when free),
    bounded by the schedules' bounds. Rows: ``f = stat_0 / scale`` and, per constraint,
    ``g_k = stat_k / limit_k - 1 <= 0`` (a scaled violation of 1e-4 is 0.01 % of a limit),
    an exceedance constraint in its quantile form (:meth:`rows`).
    """

    base: EntryProblem
    model: DispersionModel
    inputs: DispersionInputs
    target_rad: Array  # (2,) latitude, longitude of the miss-distance target
    objective_scale: Array
    limits: Array  # (m,)
    taus: Array  # (1 + m,) kernel scales of the smoothed statistics (outcome units)
    thresholds: Array  # (1 + m,) exceedance thresholds (unused for other statistics)
    success_codes: tuple = eqx.field(static=True)
    specs: tuple = eqx.field(static=True)  # (1 + m) x (outcome, statistic, percentile)
    dt_s: float = eqx.field(static=True)
    state_form: str = eqx.field(static=True)
    free_alpha: bool = eqx.field(static=True)
    free_bank: bool = eqx.field(static=True)
    # Drawn samples left out for an input outside its physical range (see build_robust).
    invalid_input_samples: int = eqx.field(static=True, default=0)

    def num_equalities(self) -> int:
        return 0

    @property
    def num_samples(self) -> int:
        return self.inputs.values.shape[0]

    def initial_z(self) -> Array:
        parts = []
        for free, s in ((self.free_alpha, self.base.controls.alpha), (self.free_bank, self.base.controls.bank)):
            if free:
                parts.append(jnp.clip(s.values_rad, s.lower_rad, s.upper_rad))
        return jnp.concatenate(parts)

    def z_bounds(self) -> tuple[Array, Array]:
        lo, hi = [], []
        for free, s, n in ((self.free_alpha, self.base.controls.alpha, self.n_alpha),
                           (self.free_bank, self.base.controls.bank, self.n_bank)):
            if free:
                lo.append(jnp.full(n, s.lower_rad, dtype=float))
                hi.append(jnp.full(n, s.upper_rad, dtype=float))
        return jnp.concatenate(lo), jnp.concatenate(hi)

    def optimum(self, z: Array) -> EntryProblem:
        """The problem with the nodes of ``z``."""
        return self.unpack(z)

    def final_time_s(self, z: Array, evaluation: Evaluation) -> float:
        """The schedules' (fixed) span end, s (each sample ends on its own event)."""
        return float(self.base.controls.bank.end)

    def unpack(self, z: Array) -> EntryProblem:
        """The base problem with the decision vector's nodes written in."""
        alpha, bank, i = self.base.controls.alpha, self.base.controls.bank, 0
        if self.free_alpha:
            alpha = eqx.tree_at(lambda s: s.values_rad, alpha, z[i:i + self.n_alpha])
            i += self.n_alpha
        if self.free_bank:
            bank = eqx.tree_at(lambda s: s.values_rad, bank, z[i:i + self.n_bank])
        return eqx.tree_at(lambda p: p.controls, self.base, ControlSchedules(alpha=alpha, bank=bank))

    def outcomes(self, problem: EntryProblem) -> tuple[SampleOutcomes, Array]:
        """Per-sample outcomes and statuses of ``problem`` on the fixed samples."""
        return sample_outcomes(problem, self.model, self.inputs, self.dt_s, self.target_rad, self.state_form)

    def statistics(self, outcomes: SampleOutcomes) -> Array:
        """The objective's statistic and each constraint's, in the outcomes' units."""
        vals = []
        for k, (outcome, kind, percentile) in enumerate(self.specs):
            vals.append(statistic(kind, getattr(outcomes, outcome), percentile=percentile, threshold=self.thresholds[k],
                                  tau=self.taus[k]))
        return jnp.stack(vals)

    def rows(self, outcomes: SampleOutcomes) -> tuple[Array, Array]:
        """The SQP rows ``[f, g_1 .. g_m]`` and the reported statistics.

        An exceedance constraint ``P(x > T) <= p`` enters in its equivalent quantile form
        ``q_{1-p}(x) / T - 1 <= 0``: under the smoothed distribution function ``F_tau``
        both say ``F_tau(T) >= 1 - p`` (``F_tau`` is increasing), so the feasible set is
        the same, but the quantile's gradient is a kernel-weighted average of the samples
        nearest the quantile, whereas the exceedance's comes from the samples within a
        few ``tau`` of ``T`` and vanishes (sigmoid' -> 0) for the samples far past it: the
        exceedance form stalled the SQP with 1 % of the samples well above 8 g, the
        quantile form does not."""
        stats = self.statistics(outcomes)
        g = []
        for k, (outcome, kind, _) in enumerate(self.specs[1:], start=1):
            limit = self.limits[k - 1]
            if kind == "exceedance":
                q = smooth_quantile(getattr(outcomes, outcome), 1.0 - limit, self.taus[k])
                g.append(q / self.thresholds[k] - 1.0)
            else:
                g.append(stats[k] / limit - 1.0)
        g = jnp.stack(g) if g else jnp.zeros(0)
        return jnp.concatenate([(stats[0] / self.objective_scale)[None], g]), stats

    def evaluate(self, z: Array) -> Evaluation:
        """The objective statistic (scaled) and the constraints' rows (<= 0) at ``z``."""
        out, status = self.outcomes(self.unpack(z))
        F, stats = self.rows(out)
        finite = jnp.all(jnp.isfinite(out.stacked()))
        return self._evaluation(F, stats, status, finite)

    def _evaluation(self, F: Array, stats: Array, status: Array, finite: Array) -> Evaluation:
        success = jnp.isin(status, jnp.asarray(self.success_codes, dtype=status.dtype))
        info = RobustInfo(statistics=stats, failed_fraction=1.0 - jnp.mean(success.astype(float)))
        return Evaluation(objective=F[0], equalities=jnp.zeros(0), inequalities=F[1:], ok=finite, info=info)

    def rows_and_jacobian(self, z: Array):
        """Rows ``[f, g]`` and their exact Jacobian. Forward mode per sample (one tangent
        per node through the sample's flight and its terminal event: the outcomes'
        Jacobian (N, K, n) for the K :data:`OUTCOMES`), then the chain rule
        through the statistics by reverse mode (cheap: they are explicit functions of
        the N x K outcomes): cheaper than ``jacfwd`` of the whole rows, which would carry
        every tangent through the statistics too."""
        def vector(zz, x):
            out, status = _one_sample(self.unpack(zz), self.model, x, self.dt_s, self.target_rad, self.state_form)
            return out.stacked(), status

        def per_sample(x):
            def with_aux(zz):
                o_, status_ = vector(zz, x)
                return o_, (o_, status_)

            jac, (o, status) = jax.jacfwd(with_aux, has_aux=True)(z)
            return o, jac, status

        o, do_dz, status = jax.vmap(per_sample)(self.inputs)  # (N, K), (N, K, n), (N,)

        def rows_of(o_):
            F_, stats = self.rows(SampleOutcomes.from_stacked(o_))
            return F_, (F_, stats)

        dF_do, (F, stats) = jax.jacrev(rows_of, has_aux=True)(o)  # (R, N, K)
        jac = jnp.einsum("rnk,nkm->rm", dF_do, do_dz)
        return F, jac, self._evaluation(F, stats, status, jnp.all(jnp.isfinite(o)))

    def constraint_names(self) -> list[str]:
        return [_spec_name(s) for s in self.specs[1:]]

    def violations(self, evaluation: Evaluation) -> Array:
        return jnp.maximum(evaluation.inequalities, 0.0)


def _spec_name(spec) -> str:
    outcome, kind, percentile = spec
    if kind in ("quantile", "cvar"):
        return f"{kind}_{percentile:g}_{outcome}"
    return f"{kind}_{outcome}"


def build_robust(
    problem: EntryProblem,
    model: DispersionModel,
    objective: RobustObjective,
    constraints: Sequence[RobustConstraint] = (),
    *,
    samples: int,
    rk4_dt_s: float,
    target_rad: tuple[float, float] = (0.0, 0.0),
    free_alpha: bool = False,
    free_bank: bool = True,
    success_codes: tuple[int, ...],
    state_form: str = DEFAULT_STATE_FORM,
    bandwidth_factor: float = 1.0,
) -> RobustOptimisation:
    """The :class:`RobustOptimisation` of ``problem``'s schedules on the first ``samples``
    samples of ``model`` (drawn once; a sample with an input outside its physical range
    is left out, and counted in ``invalid_input_samples``), the kernel scales of the smoothed statistics frozen
    from the starting schedules' outcomes (:func:`~edla_jax.optimise.robust_stats.default_bandwidth`
    times ``bandwidth_factor``, unless a statistic gives its ``bandwidth``), and the
    objective's scale its ``scale`` or the magnitude of the starting value.

    Args:
        problem: the nominal problem; its schedules (in time, over a fixed span) are the
            starting point.
        model: the dispersion model (with the seed of the optimisation samples).
        rk4_dt_s: the samples' RK4 step, s.
        target_rad: (latitude, longitude) of ``miss_distance_m``'s target, rad.
        success_codes: the status codes of a successful sample.
    """
    if not (free_alpha or free_bank):
        raise ValueError("free_alpha, free_bank: at least one schedule must be free")
    for name, schedule in (("alpha", problem.controls.alpha), ("bank", problem.controls.bank)):
        if schedule.independent != "time":
            raise ValueError(f"problem.controls.{name}: a robust optimisation needs schedules in time (a fixed span)")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 2:
        raise ValueError(f"samples: expected an integer >= 2, got {samples!r}")
    stats = [objective, *constraints]
    base = nominal_problem(problem, model)
    inputs, invalid = _valid_samples(model, samples)
    prob = RobustOptimisation(
        base=base, model=model, inputs=inputs, target_rad=jnp.asarray(target_rad, dtype=float),
        objective_scale=jnp.asarray(1.0, dtype=float), limits=jnp.asarray([k.limit for k in constraints], dtype=float),
        taus=jnp.ones(len(stats)),
        thresholds=jnp.asarray([s.threshold if s.threshold is not None else 0.0 for s in stats], dtype=float),
        success_codes=tuple(int(c) for c in success_codes),
        specs=tuple((s.outcome, s.statistic, s.percentile) for s in stats),
        dt_s=float(rk4_dt_s), state_form=state_form, free_alpha=free_alpha, free_bank=free_bank,
        invalid_input_samples=invalid,
    )
    from ..simulation.executable_cache import call_cached

    # Kept where the command line keeps executables: a repeated command loads the
    # starting schedules' sample flights instead of tracing them.
    out, _ = call_cached(_start_outcomes, _start_outcomes_jit, prob, name="robust-start-outcomes")
    taus = [s.bandwidth if s.bandwidth is not None
            else default_bandwidth(np.asarray(getattr(out, s.outcome)), bandwidth_factor) for s in stats]
    prob = eqx.tree_at(lambda p: p.taus, prob, jnp.asarray(taus, dtype=float))
    if objective.scale is not None:
        scale = objective.scale
    else:
        start = float(_statistics_jit(prob, out)[0])
        scale = abs(start) if math.isfinite(start) and start != 0.0 else 1.0
    return eqx.tree_at(lambda p: p.objective_scale, prob, jnp.asarray(scale, dtype=float))


def _start_outcomes(prob: RobustOptimisation) -> tuple[SampleOutcomes, Array]:
    return prob.outcomes(prob.base)


_start_outcomes_jit = eqx.filter_jit(_start_outcomes)
_statistics_jit = eqx.filter_jit(lambda prob, out: prob.statistics(out))


def _valid_samples(model: DispersionModel, samples: int) -> tuple[DispersionInputs, int]:
    """Samples ``0 .. samples - 1`` of ``model`` without those drawn with an input outside
    its physical range (``DispersionModel.out_of_range``: a mass, area, coefficient or
    scale at or below zero), and how many were left out. Such a flight means nothing: in
    a Monte Carlo it is classed ``TrajectoryStatus.invalid_input``; here it would enter
    every statistic as if it had flown (its outcomes may be finite), so it is dropped.
    The samples are fixed (common random numbers), so which ones are invalid does not
    change with the controls."""
    drawn = model.sample_batch(jnp.arange(samples))
    invalid = model.out_of_range(np.asarray(drawn.values))
    keep = np.flatnonzero(~invalid)
    if keep.size < 2:
        raise ValueError(f"samples: {int(invalid.sum())} of the {samples} samples have an input outside its physical "
                         "range (a mass, area, coefficient or scale <= 0); at least 2 valid samples are needed")
    if keep.size == samples:
        return drawn, 0
    return jax.tree.map(lambda a: a[jnp.asarray(keep)], drawn), int(invalid.sum())


def optimise_robust(
    robust: RobustOptimisation,
    options: SolverOptions = SolverOptions(method="sqp", trust_radius=math.radians(5.0), objective_tolerance=1e-4,
                                           qp_relaxation_weight=QP_RELAXATION_WEIGHT),
    iterations: int = 100,
    state=None,
    history: History | None = None,
    on_step: Callable[[object, StepReport, History], None] | None = None,
) -> OptimisationResult:
    """Solve a robust problem (the SQP's forward-mode Jacobian through the samples; the
    step box of ``options.trust_radius`` keeps the steps where the statistics are smooth)
    and return the best schedule found (``result.problem``, wrapped for the dispersion)."""
    return run_optimisation(robust, options, iterations, state=state, history=history, on_step=on_step,
                            what="robust optimisation")


def validation_outcomes(problem: EntryProblem, model: DispersionModel, controls: ControlSchedules, samples: int,
                        rk4_dt_s: float, target_rad: tuple[float, float], state_form: str = DEFAULT_STATE_FORM,
                        batch: int = 20_000) -> dict[str, np.ndarray]:
    """Fly ``controls`` on samples ``0 .. samples - 1`` of ``model`` (a seed other than the
    optimisation's: fresh samples) with the lane-streamed RK4 of a Monte Carlo (the same
    integrator, state form and step as the optimisation samples: the same results as the
    vmapped path); returns per-sample :data:`OUTCOMES`, ``status`` (``invalid_input``
    for a sample drawn outside the inputs' physical range), the landing point in degrees
    and the inputs (NumPy)."""
    flown = eqx.tree_at(lambda p: p.controls, nominal_problem(problem, model), controls)
    run, n_dev = make_batch_function(model, flown, "rk4", rk4_dt_s, np.zeros(0), state_form=state_form)
    batch = max(n_dev, min(batch, samples) // n_dev * n_dev)
    parts = []
    for start in range(0, samples, batch):
        idx = np.arange(start, min(start + batch, samples))
        pad = np.concatenate([idx, np.full(batch - idx.size, idx[-1])]) if idx.size < batch else idx
        inputs, out = run(pad)
        parts.append((jax.tree.map(lambda a: np.asarray(a)[:idx.size], inputs),
                      jax.tree.map(lambda a: np.asarray(a)[:idx.size], out)))
    inputs = jax.tree.map(lambda *a: np.concatenate(a), *[p[0] for p in parts])
    out = jax.tree.map(lambda *a: np.concatenate(a), *[p[1] for p in parts])
    radius = float(flown.planet.radius_m)
    # The entry point of each sample (for the downrange): its dispersed initial state.
    x0 = np.asarray(jax.jit(jax.vmap(lambda x: model.apply(flown, x).initial_state))(jax.tree.map(jnp.asarray, inputs)))
    flights = jax.tree.map(jnp.asarray, out)
    outcomes = outcomes_of(flights, radius, (x0[:, LAT], x0[:, LON]), jnp.asarray(target_rad, dtype=float))
    res = {name: np.asarray(getattr(outcomes, name)) for name in OUTCOMES}
    # As in a Monte Carlo: a sample drawn outside the inputs' physical range is a failure
    # of its own class, whatever its flight did.
    res["status"] = np.where(model.out_of_range(np.asarray(inputs.values)), np.int32(TrajectoryStatus.invalid_input),
                             np.asarray(out.status)).astype(np.int32)
    res["final_latitude_deg"] = np.degrees(np.asarray(out.final_state[:, LAT]))
    res["final_longitude_deg"] = np.degrees(np.asarray(out.final_state[:, LON]))
    res["input_values"] = np.asarray(inputs.values)
    return res
