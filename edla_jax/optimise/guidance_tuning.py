"""Robust tuning of a guidance law: its continuous parameters against dispersion statistics.

The robust problem of :mod:`edla_jax.optimise.robust` with the guidance in the loop: the
decision vector is a set of a law's continuous parameters (the final bank, the corridor's
widths, the filter gain, the tracking gain, the hold speed, ...), scaled; the objective
and the constraints are smoothed statistics (:mod:`edla_jax.optimise.robust_stats`) of N
fixed dispersed samples flown in closed loop (common random numbers), e.g.::

    minimise   q_0.99(miss distance)
    subject to q_0.999(peak load factor) <= 10 g

Every evaluation flies the N samples with :func:`edla_jax.guidance.simulate_guided`; the
statistics are smooth functions of the flights, the flights of the parameters (through
the predictor-corrector's implicit solve), so the rows have an exact Jacobian, forward
mode, one tangent per parameter (:meth:`AbstractConstrainedProblem.rows_and_jacobian`).
The solvers solve it as they solve every other problem (:func:`run_optimisation`). A
tuning is only as good as its samples: validate the tuned law on fresh samples
(``monte_carlo(..., guidance=...)`` with another seed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..dispersion import DispersionInputs, DispersionModel, navigation_error, nominal_problem
from ..guidance import GuidedFlight, GuidedSimulation
from ..models import check_number
from ..simulation import EntryProblem, TrajectoryStatus
from .nominal import OptimisationResult, run_optimisation
from .robust_stats import smooth_quantile
from .solvers import AbstractConstrainedProblem, Evaluation, SolverOptions

__all__ = ["TUNABLE_PARAMETERS", "GuidanceTuning", "build_guidance_tuning", "tune_guidance"]

#: The tunable parameters: a name, where it lives in a :class:`GuidedSimulation`, and the
#: scale of its decision variable (the unit in which a step of 1 is large).
TUNABLE_PARAMETERS = {
    "final_bank_rad": (lambda g: g.law.final_bank_rad, 0.2),
    "initial_guess_rad": (lambda g: g.law.initial_guess_rad, 0.2),
    "filter_gain": (lambda g: g.law.filter_gain, 0.1),
    "hold_speed_mps": (lambda g: g.law.hold_speed_mps, 100.0),
    "gain": (lambda g: g.law.gain, 1.0),
    "corridor.width_at_zero": (lambda g: g.law.corridor.width_at_zero, 500.0),
    "corridor.width_per_mps": (lambda g: g.law.corridor.width_per_mps, 1.0),
    "corridor.width_per_mps2": (lambda g: g.law.corridor.width_per_mps2, 1e-4),
    "corridor.delay_periods": (lambda g: g.law.corridor.delay_periods, 0.5),
}


class GuidanceTuning(AbstractConstrainedProblem):
    """Smoothed statistics of N fixed guided samples as a constrained problem in a law's
    parameters (build it with :func:`build_guidance_tuning`).

    Decision vector: ``z_k = theta_k / scale_k`` for the named parameters, bounded.
    Rows: ``f = q_percentile(miss) / miss_scale_m``; with a load limit,
    ``g = q_load_percentile(peak load factor) / max_load_factor_g - 1 <= 0``.
    """

    loop: GuidedSimulation
    problems: EntryProblem  # the N dispersed problems (a leading axis on every leaf)
    navigation_errors: Array  # (N, 7)
    theta0: Array
    scales: Array
    lower: Array
    upper: Array
    miss_tau_m: Array
    miss_scale_m: Array
    load_tau_g: Array
    max_load_factor_g: Array
    names: tuple[str, ...] = eqx.field(static=True)
    percentile: float = eqx.field(static=True)
    load_percentile: float = eqx.field(static=True)

    def initial_z(self) -> Array:
        return self.theta0 / self.scales

    def z_bounds(self) -> tuple[Array, Array]:
        return self.lower / self.scales, self.upper / self.scales

    def num_equalities(self) -> int:
        return 0

    def loop_at(self, z: Array) -> GuidedSimulation:
        """The guidance loop with the parameters of ``z``."""
        theta = z * self.scales
        getters = [TUNABLE_PARAMETERS[name][0] for name in self.names]
        return eqx.tree_at(lambda g: tuple(get(g) for get in getters), self.loop, tuple(theta[k] for k in
                                                                                         range(len(self.names))))

    def flights(self, z: Array) -> GuidedFlight:
        loop = self.loop_at(z)
        return jax.vmap(lambda p, e: loop(p, navigation_error=e))(self.problems, self.navigation_errors)

    def evaluate(self, z: Array) -> Evaluation:
        flights = self.flights(z)
        miss = smooth_quantile(flights.miss_m, self.percentile / 100.0, self.miss_tau_m)
        # With an infinite limit the row is -1: present (static shape), never binding.
        load = smooth_quantile(flights.peak_load_factor_g, self.load_percentile / 100.0, self.load_tau_g)
        rows = [load / self.max_load_factor_g - 1.0]
        # Every sample reached the terminal altitude or speed: no skip-out, no failure.
        ok = jnp.all((flights.status == TrajectoryStatus.altitude_reached) | (flights.status == TrajectoryStatus.speed_reached))
        info = {"miss_quantile_m": miss, "load_quantile_g": load, "mean_miss_m": jnp.mean(flights.miss_m)}
        return Evaluation(objective=miss / self.miss_scale_m, equalities=jnp.zeros(0), inequalities=jnp.stack(rows),
                          ok=ok, info=info)

    def constraint_names(self) -> list[str]:
        return [f"q{self.load_percentile:g}_peak_load_factor_g"]

    def violations(self, evaluation: Evaluation) -> Array:
        return jnp.maximum(evaluation.inequalities, 0.0)

    def optimum(self, z: Array) -> GuidedSimulation:
        return self.loop_at(z)

    def final_time_s(self, z: Array, evaluation: Evaluation) -> float:
        return float("nan")  # every sample ends on its own event


def build_guidance_tuning(
    problem: EntryProblem,
    model: DispersionModel,
    loop: GuidedSimulation,
    parameters: Sequence[str],
    *,
    samples: int = 64,
    first_sample: int = 0,
    bounds: dict[str, tuple[float, float]] | None = None,
    percentile: float = 99.0,
    max_load_factor_g: float = math.inf,
    load_percentile: float = 99.9,
    miss_tau_m: float = 200.0,
    load_tau_g: float = 0.1,
    miss_scale_m: float = 1000.0,
) -> GuidanceTuning:
    """The tuning problem of ``loop``'s ``parameters`` (names of :data:`TUNABLE_PARAMETERS`)
    on samples ``first_sample .. first_sample + samples - 1`` of ``model``.

    Args:
        bounds: per parameter ``(lower, upper)`` in its unit (default: unbounded).
        percentile: the miss percentile minimised; miss_tau_m its smoothing scale, m.
        max_load_factor_g, load_percentile, load_tau_g: the load constraint (``inf``: the
            row is kept but can never bind).
        miss_scale_m: the objective's unit, m.
    """
    for name in parameters:
        if name not in TUNABLE_PARAMETERS:
            raise ValueError(f"parameters: unknown {name!r}; expected some of {sorted(TUNABLE_PARAMETERS)}")
    if not parameters:
        raise ValueError("parameters: name at least one")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 2:
        raise ValueError(f"samples: expected an integer >= 2, got {samples!r}")
    for name, value in (("percentile", percentile), ("load_percentile", load_percentile)):
        check_number(name, value, positive=True, optional=False)
        if not value < 100.0:
            raise ValueError(f"{name}: expected a number in (0, 100), got {value}")
    for name, value in (("miss_tau_m", miss_tau_m), ("load_tau_g", load_tau_g), ("miss_scale_m", miss_scale_m)):
        check_number(name, value, positive=True, optional=False)
    bounds = dict(bounds or {})
    for name in bounds:
        if name not in parameters:
            raise ValueError(f"bounds: {name!r} is not a tuned parameter")
    wrapped = nominal_problem(problem, model)
    indices = jnp.arange(first_sample, first_sample + samples)
    inputs: DispersionInputs = model.sample_batch(indices)
    problems = jax.vmap(lambda x: model.apply(wrapped, x))(inputs)
    errors = jax.vmap(lambda i: navigation_error(model, loop, i))(indices)
    theta0 = jnp.stack([jnp.asarray(TUNABLE_PARAMETERS[n][0](loop), dtype=float) for n in parameters])
    scales = jnp.asarray([TUNABLE_PARAMETERS[n][1] for n in parameters], dtype=float)
    lower = jnp.asarray([bounds.get(n, (-np.inf, np.inf))[0] for n in parameters], dtype=float)
    upper = jnp.asarray([bounds.get(n, (-np.inf, np.inf))[1] for n in parameters], dtype=float)
    return GuidanceTuning(
        loop=loop, problems=problems, navigation_errors=errors, theta0=theta0, scales=scales, lower=lower, upper=upper,
        miss_tau_m=jnp.asarray(miss_tau_m), miss_scale_m=jnp.asarray(miss_scale_m), load_tau_g=jnp.asarray(load_tau_g),
        max_load_factor_g=jnp.asarray(max_load_factor_g), names=tuple(parameters), percentile=float(percentile),
        load_percentile=float(load_percentile),
    )


def tune_guidance(tuning: GuidanceTuning, options: SolverOptions = SolverOptions(method="sqp"),
                  iterations: int = 20, **kwargs) -> OptimisationResult:
    """Solve a :class:`GuidanceTuning` (``result.problem`` is the tuned
    :class:`GuidedSimulation`); ``kwargs`` go to :func:`run_optimisation`."""
    return run_optimisation(tuning, options, iterations, what="guidance tuning", **kwargs)
