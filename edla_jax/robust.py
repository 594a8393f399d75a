"""Robust optimisation: control schedules that optimise statistics of a dispersion.

The objective and the constraints are statistics (:mod:`edla_jax.robust_stats`) of the
outcomes of a *fixed* set of N dispersed samples (``[dispersion]``'s distributions,
drawn once with ``robust.seed``: common random numbers), e.g. for Apollo 10::

    minimise   q_0.99(miss distance)
    subject to P(peak load factor > 8 g) <= 0.001,   q_0.9987(peak heat rate) <= limit

Every evaluation flies all N samples with the dispersion's fixed-step RK4
(:func:`edla_jax.fixed_step.simulate_fixed_step`, the integrator of ``edla-jax
dispersion`` with ``integrator = "rk4"``), each sample to its own terminal event (the
event time is located inside its step and differentiated through), with the free
control nodes written into every sample. The statistics are smooth functions of the
samples' outcomes, the outcomes smooth functions of the nodes, so the rows
``[f, g]`` have an exact Jacobian: forward mode (``jax.jacfwd``, one tangent per
node, through the while loop of every sample). The problem has the interface of
:class:`edla_jax.optimise.TrajectoryOptimisation` that
:func:`edla_jax.optimise.sqp_step` uses (``evaluate``, ``rows_and_jacobian``,
``z_bounds``, ``violations`` ...), so the same SQP solves it.

The schedule's span is fixed (the time nodes do not move with a free final time: each
sample ends on its own event, and one shared ``t_f`` would not mean anything); the
nodes keep their bounds as QP bounds (the ``bounds = "clip"`` form of the nominal
optimiser).

An exceedance constraint ``P(x > T) <= p`` enters the SQP as the equivalent quantile
constraint ``q_{1-p}(x) <= T`` (:meth:`RobustOptimisation.rows`). The flights carry the
spherical state by default (:data:`DEFAULT_STATE_FORM`: the faster Jacobian).

A robust optimum is only as good as its samples:
:func:`edla_jax.robust_command.validation_outcomes` flies a schedule on fresh samples
(another seed) with the throughput path of ``edla-jax dispersion``, and ``edla-jax
optimise`` reports both schedules' statistics there (docs/robust.md).
"""

from __future__ import annotations

import math
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from pydantic import Field, model_validator

from .config import Config, ConfigError, _BadValue, _Table, validate_model
from .controls import ControlSchedules
from .dispersion import DispersionInputs, DispersionModel, nominal_problem, parse_dispersion, success_statuses
from .dynamics import LAT, LON, STATE_SIZE, V
from .fixed_step import simulate_fixed_step
from .optimise import FreeNodes, _central_angle
from .robust_stats import STATISTICS, default_bandwidth, smooth_quantile, statistic
from .simulate import EntryProblem

__all__ = [
    "OUTCOMES",
    "RobustOptimisation",
    "RobustSpec",
    "build_robust",
    "outcome_arrays",
    "read_robust_spec",
    "sample_outcomes",
]

# The integrated state of the robust flights. Measured (64 Apollo 10 samples, 10 bank
# nodes, 2-core CPU): the vmapped forward-mode Jacobian takes 198 ms in the spherical
# state and 1009 ms in the Cartesian one (whose forward pass is 2.6x faster: 5.5 ms
# against 14.5 ms); one sample alone, the two are alike (4.0 and 3.5 ms). The tangents
# of the vmapped Cartesian loop vectorise badly on XLA:CPU, so the Jacobian, which
# dominates an iteration, sets the choice.
DEFAULT_STATE_FORM = "spherical"

# Per-sample outcomes a robust statistic can read (SI, the suffix the unit).
OUTCOMES = (
    "miss_distance_m",
    "peak_heat_rate_W_m2",
    "heat_load_J_m2",
    "peak_load_factor_g",
    "peak_dynamic_pressure_Pa",
    "t_final_s",
    "final_speed_mps",
    "downrange_m",
)


# ------------------------------------------------------------------ config tables

class StatisticConfig(_Table):
    outcome: Literal[OUTCOMES]  # type: ignore[valid-type]
    statistic: Literal[STATISTICS]  # type: ignore[valid-type]
    percentile: float | None = Field(None, gt=0, lt=100)
    threshold: float | None = None
    bandwidth: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _parameters(self):
        if self.statistic in ("quantile", "cvar") and self.percentile is None:
            raise _BadValue("percentile", f"a number in (0, 100): statistic \"{self.statistic}\" needs it")
        if self.statistic == "exceedance" and self.threshold is None:
            raise _BadValue("threshold", "a number (the outcome's unit): statistic \"exceedance\" is P(outcome > threshold)")
        if self.statistic not in ("quantile", "cvar") and self.percentile is not None:
            raise _BadValue("percentile", f"no percentile for statistic \"{self.statistic}\"")
        if self.statistic != "exceedance" and self.threshold is not None:
            raise _BadValue("threshold", f"no threshold for statistic \"{self.statistic}\" (only \"exceedance\")")
        return self


class RobustObjective(StatisticConfig):
    scale: float | None = Field(None, gt=0)


class RobustConstraint(StatisticConfig):
    limit: float = Field(gt=0)

    @model_validator(mode="after")
    def _probability(self):
        if self.statistic == "exceedance" and not self.limit < 1.0:
            raise _BadValue("limit", "a probability in (0, 1) for statistic \"exceedance\"")
        if self.statistic == "exceedance" and not self.threshold > 0.0:
            raise _BadValue("threshold", "a number > 0 for an exceedance constraint (it is imposed as q_(1-limit) / threshold - 1 <= 0)")
        return self


class RobustSpec(_Table):
    samples: int = Field(gt=1, le=1_000_000)
    seed: int = Field(1, ge=0)
    validation_samples: int = Field(10_000, gt=1)
    validation_seed: int = Field(2, ge=0)
    rk4_dt_s: float | None = Field(None, gt=0)
    state_form: Literal["spherical", "cartesian", "auto"] = DEFAULT_STATE_FORM
    bandwidth_factor: float = Field(1.0, gt=0)
    trust_radius_deg: float = Field(5.0, gt=0, le=180)
    # The SQP stops when three accepted iterations change the objective by less than
    # this (relative): a statistic of a few hundred samples has no meaning in its 8th
    # digit (optimiser.objective_tolerance suits a deterministic nominal problem).
    objective_tolerance: float = Field(1e-4, gt=0)
    nominal_first: bool = True
    iterations: int | None = Field(None, gt=0)
    target_latitude_deg: float | None = Field(None, ge=-90, le=90)
    target_longitude_deg: float | None = None
    objective: RobustObjective
    constraints: list[RobustConstraint] = Field(default_factory=list)

    @model_validator(mode="after")
    def _seeds(self):
        if self.validation_seed == self.seed:
            raise _BadValue("validation_seed", f"a seed other than robust.seed = {self.seed} (validation needs fresh samples)")
        return self


def read_robust_spec(cfg: Config) -> RobustSpec:
    """Validate ``[robust]``; raises :class:`ConfigError` naming ``robust.<key>``."""
    if cfg.robust is None:
        raise ConfigError(cfg.source, "robust", "a [robust] table (samples, [robust.objective], ...)")
    spec = validate_model(RobustSpec, cfg.robust, cfg.source, prefix="robust")
    if cfg.dispersion is None:
        raise ConfigError(cfg.source, "dispersion", "a [dispersion] table: the distributions a robust optimisation samples")
    c = cfg.controls
    if not (c.alpha_deg.optimise or c.bank_deg.optimise):
        raise ConfigError(cfg.source, "controls.bank_deg.optimise", "true for at least one schedule (bank_deg or alpha_deg)")
    if c.independent != "time":
        raise ConfigError(cfg.source, "controls.independent", "\"time\" for a robust optimisation (nodes over a fixed time span)")
    uses_miss = spec.objective.outcome == "miss_distance_m" or any(k.outcome == "miss_distance_m" for k in spec.constraints)
    if uses_miss and _target_deg(cfg, spec) is None:
        raise ConfigError(cfg.source, "robust.target_latitude_deg",
                          "a target (robust.target_latitude_deg and target_longitude_deg, or an [objective] of kind \"target\") for miss_distance_m")
    return spec


def _target_deg(cfg: Config, spec: RobustSpec):
    if spec.target_latitude_deg is not None and spec.target_longitude_deg is not None:
        return spec.target_latitude_deg, spec.target_longitude_deg
    obj = cfg.objective or {}
    terms = obj.get("terms") or [obj]
    for t in terms:
        if isinstance(t, dict) and t.get("kind") == "target":
            return float(t["latitude_deg"]), float(t["longitude_deg"])
    return None


# ------------------------------------------------------------------ outcomes

def outcome_arrays(final_state, t_final_s, peaks: dict, heat_load, problem_radius_m, initial_lat_lon, target_rad) -> dict:
    """The :data:`OUTCOMES` of one or many trajectories from their end states (SI)."""
    lat, lon = final_state[..., LAT], final_state[..., LON]
    return {
        "miss_distance_m": problem_radius_m * _central_angle(target_rad[0], target_rad[1], lat, lon),
        "peak_heat_rate_W_m2": peaks["peak_heat_rate_W_m2"],
        "heat_load_J_m2": heat_load,
        "peak_load_factor_g": peaks["peak_load_factor_g"],
        "peak_dynamic_pressure_Pa": peaks["peak_dynamic_pressure_Pa"],
        "t_final_s": t_final_s,
        "final_speed_mps": final_state[..., V],
        "downrange_m": problem_radius_m * _central_angle(initial_lat_lon[0], initial_lat_lon[1], lat, lon),
    }


def _one_sample(problem: EntryProblem, model: DispersionModel, x: DispersionInputs, dt_s: float, target_rad: Array,
                state_form: str = DEFAULT_STATE_FORM):
    p = model.apply(problem, x)
    r = simulate_fixed_step(p, dt_s, state_form=state_form)
    peaks = {"peak_heat_rate_W_m2": r.peak_heat_rate_W_m2, "peak_load_factor_g": r.peak_load_factor_g,
             "peak_dynamic_pressure_Pa": r.peak_dynamic_pressure_Pa}
    x0 = p.initial_state
    out = outcome_arrays(r.final_state, r.t_final_s, peaks, r.final_state[STATE_SIZE], p.planet.radius_m,
                         (x0[LAT], x0[LON]), target_rad)
    return out, r.status


def sample_outcomes(problem: EntryProblem, model: DispersionModel, inputs: DispersionInputs, dt_s: float,
                    target_rad: Array, state_form: str = DEFAULT_STATE_FORM) -> tuple[dict, Array]:
    """Fly every sample of ``inputs`` (a leading axis of N) from ``problem`` with the
    dispersion's fixed-step RK4 (step ``dt_s``, static) and return the per-sample
    :data:`OUTCOMES` (each (N,)) and the statuses (N,). Pure and differentiable in
    forward mode with respect to every leaf of ``problem`` (the control nodes, the
    vehicle): this is the function the robust statistics compose with. ``state_form``:
    the integrated state (:func:`edla_jax.fixed_step.simulate_fixed_step`; see
    :data:`DEFAULT_STATE_FORM`)."""
    return jax.vmap(lambda x: _one_sample(problem, model, x, dt_s, target_rad, state_form))(inputs)


# ------------------------------------------------------------------ the problem

class RobustOptimisation(FreeNodes):
    """Statistics of N fixed dispersed samples as the objective and inequality rows of
    the SQP of :mod:`edla_jax.optimise`.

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

    num_equalities = 0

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

    def unpack(self, z: Array) -> EntryProblem:
        """The base problem with the decision vector's nodes written in."""
        alpha, bank, i = self.base.controls.alpha, self.base.controls.bank, 0
        if self.free_alpha:
            alpha = eqx.tree_at(lambda s: s.values_rad, alpha, z[i:i + self.n_alpha])
            i += self.n_alpha
        if self.free_bank:
            bank = eqx.tree_at(lambda s: s.values_rad, bank, z[i:i + self.n_bank])
        return eqx.tree_at(lambda p: p.controls, self.base, ControlSchedules(alpha=alpha, bank=bank))

    def outcomes(self, problem: EntryProblem) -> tuple[dict, Array]:
        """Per-sample outcomes and statuses of ``problem`` on the fixed samples."""
        return sample_outcomes(problem, self.model, self.inputs, self.dt_s, self.target_rad, self.state_form)

    def statistics(self, outcomes: dict) -> Array:
        """The objective's statistic and each constraint's, in the outcomes' units."""
        vals = []
        for k, (outcome, kind, percentile) in enumerate(self.specs):
            vals.append(statistic(kind, outcomes[outcome], percentile=percentile, threshold=self.thresholds[k],
                                  tau=self.taus[k]))
        return jnp.stack(vals)

    def rows(self, outcomes: dict) -> tuple[Array, Array]:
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
                q = smooth_quantile(outcomes[outcome], 1.0 - limit, self.taus[k])
                g.append(q / self.thresholds[k] - 1.0)
            else:
                g.append(stats[k] / limit - 1.0)
        g = jnp.stack(g) if g else jnp.zeros(0)
        return jnp.concatenate([(stats[0] / self.objective_scale)[None], g]), stats

    def evaluate(self, z: Array):
        """(objective f, equalities (none), inequalities g <= 0, named quantities)."""
        out, status = self.outcomes(self.unpack(z))
        F, stats = self.rows(out)
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in out.values()]))
        return F[0], jnp.zeros(0), F[1:], self._info(stats, status, finite)

    def _info(self, stats: Array, status: Array, finite: Array) -> dict:
        success = jnp.isin(status, jnp.asarray(self.success_codes, dtype=status.dtype))
        return {"statistics": stats, "failed_fraction": 1.0 - jnp.mean(success.astype(float)), "ok": finite}

    def rows_and_jacobian(self, z: Array):
        """Rows ``[f, g]`` and their exact Jacobian. Forward mode per sample (one tangent
        per node through the sample's flight and its terminal event: the outcomes'
        Jacobian (N, K, n) for the K outcomes the statistics read), then the chain rule
        through the statistics by reverse mode (cheap: they are explicit functions of
        the N x K outcomes). Measured 1.4x faster than ``jacfwd`` of the whole rows,
        which carries every tangent through the statistics too."""
        used = tuple(sorted({s[0] for s in self.specs}))

        def vector(zz, x):
            out, status = _one_sample(self.unpack(zz), self.model, x, self.dt_s, self.target_rad, self.state_form)
            return jnp.stack([out[k] for k in used]), status

        def per_sample(x):
            def with_aux(zz):
                o_, status_ = vector(zz, x)
                return o_, (o_, status_)

            jac, (o, status) = jax.jacfwd(with_aux, has_aux=True)(z)
            return o, jac, status

        o, do_dz, status = jax.vmap(per_sample)(self.inputs)  # (N, K), (N, K, n), (N,)

        def rows_of(o_):
            F_, stats = self.rows({k: o_[:, j] for j, k in enumerate(used)})
            return F_, (F_, stats)

        dF_do, (F, stats) = jax.jacrev(rows_of, has_aux=True)(o)  # (R, N, K)
        jac = jnp.einsum("rnk,nkm->rm", dF_do, do_dz)
        return F, jac, self._info(stats, status, jnp.all(jnp.isfinite(o)))

    def constraint_names(self) -> list[str]:
        return [_spec_name(s) for s in self.specs[1:]]

    def violations(self, c: Array, g: Array) -> Array:
        return jnp.maximum(g, 0.0)


def _spec_name(spec) -> str:
    outcome, kind, percentile = spec
    if kind in ("quantile", "cvar"):
        return f"{kind}_{percentile:g}_{outcome}"
    return f"{kind}_{outcome}"


def statistic_config_name(s: StatisticConfig) -> str:
    """A name of one configured statistic, e.g. ``quantile_99_miss_distance_m`` or
    ``exceedance_peak_load_factor_g_above_8``."""
    name = _spec_name((s.outcome, s.statistic, s.percentile))
    return f"{name}_above_{s.threshold:g}" if s.statistic == "exceedance" else name


def _dispersion_with_seed(cfg: Config, seed: int) -> tuple:
    table = dict(cfg.dispersion)
    table["seed"] = int(seed)
    return parse_dispersion(cfg.model_copy(update={"dispersion": table}))


def robust_dt_s(cfg: Config, spec: RobustSpec) -> float:
    """The RK4 step of the robust samples: ``robust.rk4_dt_s``, else ``dispersion.rk4_dt_s``."""
    if spec.rk4_dt_s is not None:
        return float(spec.rk4_dt_s)
    return float((cfg.dispersion or {}).get("rk4_dt_s", 1.0))


def build_robust(cfg: Config, spec: RobustSpec | None = None, controls: ControlSchedules | None = None,
                 samples: int | None = None) -> RobustOptimisation:
    """The :class:`RobustOptimisation` of a config: the dispersion's model with
    ``robust.seed``, its first ``samples`` (default ``robust.samples``) samples drawn
    once, the starting schedules (``controls``, default the config's), and the kernel
    scales of the smoothed statistics frozen from the starting point's outcomes
    (:func:`edla_jax.robust_stats.default_bandwidth` times ``robust.bandwidth_factor``,
    unless a statistic gives ``bandwidth``). The objective's scale is ``scale`` or the
    absolute starting value of the objective statistic."""
    spec = read_robust_spec(cfg) if spec is None else spec
    dspec, model = _dispersion_with_seed(cfg, spec.seed)
    n = int(spec.samples if samples is None else samples)
    base = nominal_problem(cfg, model)
    if controls is not None:
        base = eqx.tree_at(lambda p: p.controls, base, controls)
    inputs = model.sample_batch(jnp.arange(n))
    target = _target_deg(cfg, spec) or (0.0, 0.0)
    target_rad = jnp.asarray([math.radians(target[0]), math.radians(target[1])], dtype=float)
    dt = robust_dt_s(cfg, spec)
    stats_cfg = [spec.objective, *spec.constraints]
    prob = RobustOptimisation(
        base=base, model=model, inputs=inputs, target_rad=target_rad,
        objective_scale=jnp.asarray(1.0), limits=jnp.asarray([k.limit for k in spec.constraints], dtype=float),
        taus=jnp.ones(len(stats_cfg)),
        thresholds=jnp.asarray([s.threshold if s.threshold is not None else 0.0 for s in stats_cfg], dtype=float),
        success_codes=success_statuses(cfg, dspec),
        specs=tuple((s.outcome, s.statistic, s.percentile) for s in stats_cfg),
        dt_s=dt, state_form=spec.state_form, free_alpha=bool(cfg.controls.alpha_deg.optimise), free_bank=bool(cfg.controls.bank_deg.optimise),
    )
    out, _ = eqx.filter_jit(prob.outcomes)(prob.base)
    out = {k: np.asarray(v) for k, v in out.items()}
    taus = [s.bandwidth if s.bandwidth is not None else default_bandwidth(out[s.outcome], spec.bandwidth_factor)
            for s in stats_cfg]
    prob = eqx.tree_at(lambda p: p.taus, prob, jnp.asarray(taus, dtype=float))
    if spec.objective.scale is not None:
        scale = spec.objective.scale
    else:
        start = float(eqx.filter_jit(prob.statistics)({k: jnp.asarray(v) for k, v in out.items()})[0])
        scale = abs(start) if math.isfinite(start) and start != 0.0 else 1.0
    return eqx.tree_at(lambda p: p.objective_scale, prob, jnp.asarray(scale, dtype=float))


def validation_model(cfg: Config, spec: RobustSpec) -> DispersionModel:
    """The dispersion's model with ``robust.validation_seed`` (fresh samples)."""
    return _dispersion_with_seed(cfg, spec.validation_seed)[1]
