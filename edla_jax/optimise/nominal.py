"""The nominal entry optimisation: control schedules under path and terminal constraints.

:func:`build_optimisation` turns an :class:`~edla_jax.simulation.EntryProblem` and the
objects of :mod:`edla_jax.optimise.specs` (objective terms, constraints, free controls,
transcription) into a :class:`TrajectoryOptimisation`, a
:class:`~edla_jax.optimise.AbstractConstrainedProblem` any solver of
:mod:`edla_jax.optimise.solvers` can solve; :func:`optimise_nominal` does both and runs the
solver.

The decision vector ``z`` holds the free control nodes (in an unbounded coordinate, or
bounded in the solver), the final time (as ``log(t_f / t_f0)``) and the epigraph bounds of
min-max objectives. Each evaluation flies the trajectory by single shooting
(:mod:`edla_jax.optimise.transcription`). Constraints are scale-aware: each is divided by
its limit or by a stated unit, so a scaled violation of 1e-4 means 0.01 % of a limit,
1e-4 deg of an angle or 0.1 m of altitude per km of target:

* path inequalities at every transcription point: ``q/q_max - 1 <= 0`` for the heat rate,
  load factor and dynamic pressure;
* ``Q/Q_max - 1 <= 0`` for the heat load;
* terminal equalities on altitude, speed, flight-path angle, heading, latitude, longitude;
* rate limits ``|u_{i+1} - u_i| / (dt_node * rate_max) - 1 <= 0`` on time schedules.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..dynamics import GAMMA, LAT, LON, PSI, STATE_SIZE, H, V
from ..models import great_circle_angle_rad, haversine
from ..models.constants import DEG
from ..simulation import ControlSchedules, EntryProblem, Schedule, simulate
from .solvers import (
    AbstractConstrainedProblem,
    Evaluation,
    History,
    OptimiserStatus,
    SolverOptions,
    StepReport,
    run_steps,
)
from .specs import (
    DEFAULT_TARGET_SCALE_M,
    FINAL_CONDITIONS,
    PATH_LIMITS,
    PEAK_KINDS,
    Constraints,
    FreeControls,
    ObjectiveTerm,
    Transcription,
)
from .transcription import TranscribedFlight, adaptive_outcome, fixed_step_jacobian, fixed_step_outcome, time_schedules

__all__ = [
    "FINAL_CONDITION_NAMES",
    "FreeNodes",
    "NominalInfo",
    "OptimisationResult",
    "TrajectoryOptimisation",
    "build_optimisation",
    "optimise_nominal",
    "result_of",
    "run_optimisation",
]

#: Names of the terminal conditions in reports (the angles' scaled violations are in deg).
FINAL_CONDITION_NAMES = ("altitude_m", "speed_mps", "flight_path_deg", "heading_deg", "latitude_deg", "longitude_deg")


class NominalInfo(eqx.Module):
    """What a report reads from one evaluation of a :class:`TrajectoryOptimisation` (SI)."""

    t_final_s: Array
    final_state: Array
    downrange_m: Array
    peak_heat_rate_W_m2: Array
    peak_load_factor_g: Array
    peak_dynamic_pressure_Pa: Array


def _chord_m(radius, lat1, lon1, lat2, lon2):
    # Smooth at zero separation (the arc length is not): the objective of a target.
    return 2.0 * radius * jnp.sqrt(haversine(lat1, lon1, lat2, lon2) + 1e-30)


def _squash(w, lower, upper):
    mid, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
    # The clip removes rounding only (mid + half tanh can land an ulp outside).
    return jnp.clip(mid + half * jnp.tanh(w), lower, upper)


def _unsquash(x, lower, upper):
    mid, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
    r = jnp.where(half > 0, (x - mid) / jnp.where(half > 0, half, 1.0), 0.0)
    return jnp.arctanh(jnp.clip(r, -1.0 + 1e-9, 1.0 - 1e-9))


class FreeNodes(AbstractConstrainedProblem):
    """The free control nodes' counts of a problem with the fields ``base`` (an
    :class:`EntryProblem`), ``free_alpha`` and ``free_bank``: shared by the nominal
    (:class:`TrajectoryOptimisation`) and the robust (:class:`RobustOptimisation`) problems."""

    @property
    def n_alpha(self) -> int:
        return self.base.controls.alpha.values_rad.shape[0] if self.free_alpha else 0

    @property
    def n_bank(self) -> int:
        return self.base.controls.bank.values_rad.shape[0] if self.free_bank else 0


class TrajectoryOptimisation(FreeNodes):
    """One entry optimisation problem (build it with :func:`build_optimisation`): the base
    :class:`EntryProblem`, which controls are free, the objective terms and the
    constraints. A pytree: every number is a traced leaf (a batch can vmap over
    ``base.initial_state``); what shapes the program is static.

    Decision vector layout: ``[alpha nodes | bank nodes | log(t_f/t_f0) | peak bounds]``
    (each part present when free).
    """

    base: EntryProblem
    t_final_guess_s: Array
    target_lat_lon_rad: Array  # (n_terms, 2)
    target_downrange_m: Array  # (n_terms,)
    term_weights: Array
    term_scales: Array  # objective normalisation per term
    path_limits: Array  # (3,) heat rate, load factor, dynamic pressure (inf: none)
    heat_load_limit_J_m2: Array
    final_targets: Array  # (6,) SI, in FINAL_CONDITIONS order
    final_scales: Array
    rate_limits_rad_s: Array  # (2,) alpha, bank (inf: none)
    free_alpha: bool = eqx.field(static=True)
    free_bank: bool = eqx.field(static=True)
    free_final_time: bool = eqx.field(static=True)
    tie_span: bool = eqx.field(static=True)
    term_kinds: tuple = eqx.field(static=True)
    path_active: tuple = eqx.field(static=True)
    heat_load_active: bool = eqx.field(static=True)
    final_active: tuple = eqx.field(static=True)
    rate_active: tuple = eqx.field(static=True)
    transcription: str = eqx.field(static=True)
    steps: int = eqx.field(static=True)
    bounds: str = eqx.field(static=True)

    # ---- decision vector
    def num_equalities(self) -> int:
        """Equality rows (the active terminal conditions), first after the objective."""
        return sum(self.final_active)

    @property
    def peak_terms(self) -> tuple:
        return tuple(i for i, k in enumerate(self.term_kinds) if k in PEAK_KINDS)

    def initial_z(self) -> Array:
        parts = []
        for free, s in ((self.free_alpha, self.base.controls.alpha), (self.free_bank, self.base.controls.bank)):
            if free:
                v = jnp.clip(s.values_rad, s.lower_rad, s.upper_rad)
                parts.append(_unsquash(v, s.lower_rad, s.upper_rad) if self.bounds == "squash" else v)
        if self.free_final_time:
            parts.append(jnp.zeros(1))
        parts.append(jnp.zeros(len(self.peak_terms)))  # peak bound = its scale at z = 0
        return jnp.concatenate(parts)

    def z_bounds(self) -> tuple[Array, Array]:
        """Bounds on the decision vector (rad for the nodes; -inf/+inf where none): the
        node bounds with ``bounds = "clip"`` (the unknown is the node value), none with
        ``"squash"`` (the unknown is unbounded) and for t_f and the peak bounds."""
        lo, hi = [], []
        for free, s, n in ((self.free_alpha, self.base.controls.alpha, self.n_alpha),
                           (self.free_bank, self.base.controls.bank, self.n_bank)):
            if free:
                clip = self.bounds == "clip"
                lo.append(jnp.full(n, s.lower_rad if clip else -jnp.inf, dtype=float))
                hi.append(jnp.full(n, s.upper_rad if clip else jnp.inf, dtype=float))
        rest = int(self.free_final_time) + len(self.peak_terms)
        lo.append(jnp.full(rest, -jnp.inf))
        hi.append(jnp.full(rest, jnp.inf))
        return jnp.concatenate(lo), jnp.concatenate(hi)

    def unpack(self, z: Array) -> tuple[EntryProblem, Array, Array]:
        """(problem with the free nodes, t_f in s, peak bounds (normalised))."""
        i = 0
        problem = self.base
        controls = problem.controls

        def nodes(s: Schedule, w):
            return _squash(w, s.lower_rad, s.upper_rad) if self.bounds == "squash" else w

        alpha, bank = controls.alpha, controls.bank
        if self.free_alpha:
            alpha = eqx.tree_at(lambda s: s.values_rad, alpha, nodes(alpha, z[i:i + self.n_alpha]))
            i += self.n_alpha
        if self.free_bank:
            bank = eqx.tree_at(lambda s: s.values_rad, bank, nodes(bank, z[i:i + self.n_bank]))
            i += self.n_bank
        t_final = self.t_final_guess_s
        if self.free_final_time:
            t_final = self.t_final_guess_s * jnp.exp(z[i])
            i += 1
        if self.tie_span:
            alpha = eqx.tree_at(lambda s: s.end, alpha, t_final)
            bank = eqx.tree_at(lambda s: s.end, bank, t_final)
        peaks = jnp.exp(z[i:i + len(self.peak_terms)])
        problem = eqx.tree_at(lambda p: p.controls, problem, ControlSchedules(alpha=alpha, bank=bank))
        return problem, t_final, peaks

    def optimum(self, z: Array) -> EntryProblem:
        """The problem with the schedules of ``z``."""
        return self.unpack(z)[0]

    def final_time_s(self, z: Array, evaluation: Evaluation) -> float:
        """The final time of ``z``'s flight, s (the transcription's: a free final time, or
        the adaptive flight's end)."""
        return float(evaluation.info.t_final_s)

    def fly(self, z: Array) -> tuple[EntryProblem, TranscribedFlight, Array]:
        """(problem with the nodes of ``z``, its flight by the transcription, the peak bounds)."""
        problem, t_final, peaks = self.unpack(z)
        if self.transcription == "fixed_step":
            out = fixed_step_outcome(problem, t_final, self.steps)
        else:
            out = adaptive_outcome(problem)
        return problem, out, peaks

    # ---- objective and constraints
    def evaluate(self, z: Array) -> Evaluation:
        """Objective, terminal equalities and inequalities (<= 0) at ``z``."""
        _, out, _ = self.fly(z)
        return self.evaluate_outcome(z, out)

    def evaluate_outcome(self, z: Array, out: TranscribedFlight) -> Evaluation:
        """:meth:`evaluate` given the flight of ``z`` (the rows as a function of the
        decision vector and of the trajectory: see :func:`fixed_step_jacobian`)."""
        problem, _, peaks = self.unpack(z)
        fs = out.final_state
        radius = problem.planet.radius_m
        lat0, lon0 = self.base.initial_state[LAT], self.base.initial_state[LON]
        downrange_m = radius * great_circle_angle_rad(lat0, lon0, fs[LAT], fs[LON])
        paths = {"heat_rate_W_m2": out.heat_rate_W_m2, "load_factor_g": out.load_factor_g,
                 "dynamic_pressure_Pa": out.dynamic_pressure_Pa}
        f = jnp.zeros(())
        peak_index = 0
        ineq = []
        for j, kind in enumerate(self.term_kinds):
            w, scale = self.term_weights[j], self.term_scales[j]
            if kind == "max_final_latitude":
                term = -fs[LAT]
            elif kind == "min_final_latitude":
                term = fs[LAT]
            elif kind == "max_downrange":
                term = -downrange_m / radius
            elif kind == "target_downrange":
                term = ((downrange_m - self.target_downrange_m[j]) / scale) ** 2
            elif kind == "target":
                # Squared chord to the target (smooth at zero, unlike the arc length),
                # equal to the squared great-circle miss to O(d^4/R^2).
                lat_t, lon_t = self.target_lat_lon_rad[j, 0], self.target_lat_lon_rad[j, 1]
                term = (_chord_m(radius, fs[LAT], fs[LON], lat_t, lon_t) / scale) ** 2
            elif kind == "min_heat_load":
                term = fs[STATE_SIZE] / scale
            else:  # epigraph: minimise the bound p with x_k / scale <= p at every point
                p = peaks[peak_index]
                peak_index += 1
                term = p
                values = paths[PEAK_KINDS[kind]] / scale
                ineq.append(jnp.where(out.valid, values - p, -1.0))
            f = f + w * term
        limits = self.path_limits
        for k, name in enumerate(("heat_rate_W_m2", "load_factor_g", "dynamic_pressure_Pa")):
            if self.path_active[k]:
                ineq.append(jnp.where(out.valid, paths[name] / limits[k] - 1.0, -1.0))
        if self.heat_load_active:
            ineq.append((fs[STATE_SIZE] / self.heat_load_limit_J_m2 - 1.0)[None])
        for k, sched in enumerate((problem.controls.alpha, problem.controls.bank)):
            if self.rate_active[k]:
                n = sched.values_rad.shape[0]
                dt_node = (sched.end - sched.start) / (n - 1)
                rate = jnp.diff(sched.nodes_rad) / (jnp.abs(dt_node) * self.rate_limits_rad_s[k])
                ineq.extend([rate - 1.0, -rate - 1.0])
        finals = jnp.stack([fs[H], fs[V], fs[GAMMA], fs[PSI], fs[LAT], fs[LON]])
        eq = [((finals[k] - self.final_targets[k]) / self.final_scales[k])[None] for k in range(6) if self.final_active[k]]
        c = jnp.concatenate(eq) if eq else jnp.zeros(0)
        g = jnp.concatenate(ineq) if ineq else jnp.zeros(0)
        info = NominalInfo(
            t_final_s=out.t_final_s, final_state=fs, downrange_m=downrange_m,
            peak_heat_rate_W_m2=out.peak_heat_rate_W_m2, peak_load_factor_g=out.peak_load_factor_g,
            peak_dynamic_pressure_Pa=out.peak_dynamic_pressure_Pa,
        )
        return Evaluation(objective=f, equalities=c, inequalities=g, ok=out.ok, info=info)

    def constraint_names(self) -> list[str]:
        """Names of the reported violations, in :meth:`violations` order."""
        names = [f"peak_{PEAK_KINDS[self.term_kinds[j]]}_bound" for j in self.peak_terms]
        names += [k for k, a in zip(PATH_LIMITS, self.path_active) if a]
        if self.heat_load_active:
            names.append("max_heat_load_J_m2")
        names += [f"{n}_rate" for n, a in zip(("alpha", "bank"), self.rate_active) if a]
        names += [f"final_{k}" for k, a in zip(FINAL_CONDITION_NAMES, self.final_active) if a]
        return names

    def violations(self, evaluation: Evaluation) -> Array:
        """Worst scaled violation of each named constraint (0 where met)."""
        c, g = evaluation.equalities, evaluation.inequalities
        n_points = self.steps + 1 if self.transcription == "fixed_step" else self.base.settings.num_saved(
            self.base.termination.max_time_s)
        sizes = [n_points] * len(self.peak_terms) + [n_points] * sum(self.path_active)
        sizes += [1] * int(self.heat_load_active)
        for k, sched in enumerate((self.base.controls.alpha, self.base.controls.bank)):
            if self.rate_active[k]:
                sizes.append(2 * (sched.values_rad.shape[0] - 1))
        out, i = [], 0
        gv = jnp.maximum(g, 0.0)
        for s in sizes:
            out.append(jnp.max(gv[i:i + s]) if s else jnp.zeros(()))
            i += s
        out += [jnp.abs(c[k]) for k in range(c.shape[0])]
        return jnp.stack(out) if out else jnp.zeros(0)


    def rows_and_jacobian(self, z: Array) -> tuple[Array, Array, Evaluation]:
        """Rows and their exact Jacobian: the structured forward sensitivities of the
        fixed-step flight with time schedules (:func:`fixed_step_jacobian`), forward mode
        through other fixed-step flights, reverse mode (diffrax's checkpointed adjoint)
        through the adaptive one."""
        if self.transcription == "fixed_step" and time_schedules(self.base):
            return fixed_step_jacobian(self, z)

        def rows(zz):
            ev = self.evaluate(zz)
            return ev.rows(), ev

        jacobian = jax.jacfwd if self.transcription == "fixed_step" else jax.jacrev
        jac, ev = jacobian(rows, has_aux=True)(z)
        return ev.rows(), jac, ev


def _guess_trajectory(problem: EntryProblem):
    return eqx.filter_jit(simulate)(problem)


def build_optimisation(
    problem: EntryProblem,
    objective: ObjectiveTerm | Sequence[ObjectiveTerm],
    constraints: Constraints = Constraints(),
    free: FreeControls = FreeControls(bank=True),
    transcription: Transcription = Transcription(),
) -> TrajectoryOptimisation:
    """The :class:`TrajectoryOptimisation` of ``problem``: its control schedules are the
    initial guess, its termination the adaptive transcription's end.

    The scales of the heat-load and peak objectives (without a limit or a given scale) and
    the final-time guess (where neither the transcription nor a free-final-time schedule
    gives one) come from one adaptive simulation of the initial guess.

    Raises:
        ValueError: naming the argument, for a combination that cannot be optimised (a
            rate limit on a schedule that is not in time, free, and of two nodes or more;
            a fixed-step transcription without any terminal condition).
    """
    terms = (objective,) if isinstance(objective, ObjectiveTerm) else tuple(objective)
    if not terms or not all(isinstance(t, ObjectiveTerm) for t in terms):
        raise TypeError("objective: expected an ObjectiveTerm or a non-empty sequence of them")
    final = constraints.final
    fixed_step = transcription.kind == "fixed_step"
    if fixed_step and not any(final.active()):
        raise ValueError("constraints.final: a fixed-step transcription needs at least one terminal condition "
                         "(it defines the end of the flight)")
    controls = problem.controls
    rates = (constraints.max_alpha_rate_rad_s, constraints.max_bank_rate_rad_s)
    for name, rate, is_free, schedule in zip(("alpha", "bank"), rates, (free.alpha, free.bank),
                                             (controls.alpha, controls.bank)):
        if rate is None:
            continue
        if schedule.independent != "time":
            raise ValueError(f"constraints.max_{name}_rate_rad_s: a rate limit needs a schedule in time")
        if not is_free or schedule.values_rad.shape[0] < 2:
            raise ValueError(f"constraints.max_{name}_rate_rad_s: a rate limit needs a free schedule of two nodes or more")
    if free.final_time and (controls.alpha.independent != "time" or controls.bank.independent != "time"):
        raise ValueError("free.final_time: a free final time needs schedules in time (span [0, t_f])")

    t_guess = float(controls.bank.end) if free.final_time else None
    if transcription.final_time_guess_s is not None:
        t_guess = transcription.final_time_guess_s
    limits = {"min_heat_load": constraints.max_heat_load_J_m2, "min_peak_heat_rate": constraints.max_heat_rate_W_m2,
              "min_peak_load_factor": constraints.max_load_factor_g,
              "min_peak_dynamic_pressure": constraints.max_dynamic_pressure_Pa}
    # A heat or peak term without a scale of its own is scaled by its constraint's limit,
    # or, without one, by its value on the guess's flight.
    needs_guess = any(t.scale is None and t.kind in limits and not limits[t.kind] for t in terms)
    guess = None
    if needs_guess or (t_guess is None and fixed_step):
        guess = _guess_trajectory(problem)
        if t_guess is None:
            t_guess = float(guess.t_final_s)
    if t_guess is None:
        t_guess = problem.termination.max_time_s

    guessed = {"min_heat_load": "heat_load_J_m2", "min_peak_heat_rate": "peak_heat_rate_W_m2",
               "min_peak_load_factor": "peak_load_factor_g", "min_peak_dynamic_pressure": "peak_dynamic_pressure_Pa"}
    scales = []
    for t in terms:
        if t.scale is not None:
            s = t.scale
        elif t.kind in limits:
            s = limits[t.kind] or float(getattr(guess, guessed[t.kind]))
        elif t.kind in ("target", "target_downrange"):
            s = DEFAULT_TARGET_SCALE_M
        else:
            s = 1.0  # the latitude and downrange terms are in rad already
        scales.append(max(s, 1e-30))
    targets, final_scales = [], []
    for name in FINAL_CONDITIONS:
        value = getattr(final, name)
        value = 0.0 if value is None else value
        targets.append(value)
        if name == "altitude_m":
            final_scales.append(max(abs(value), 1000.0))  # relative, or per km near the ground
        elif name == "speed_mps":
            final_scales.append(max(abs(value), 100.0))
        else:
            final_scales.append(DEG)  # a scaled violation of 1e-4 is 1e-4 deg
    return TrajectoryOptimisation(
        base=problem,
        t_final_guess_s=jnp.asarray(t_guess, float),
        target_lat_lon_rad=jnp.asarray([[t.latitude_rad or 0.0, t.longitude_rad or 0.0] for t in terms], float),
        target_downrange_m=jnp.asarray([t.downrange_m or 0.0 for t in terms], float),
        term_weights=jnp.asarray([t.weight for t in terms], float),
        term_scales=jnp.asarray(scales, float),
        path_limits=jnp.asarray([getattr(constraints, k) or jnp.inf for k in PATH_LIMITS], float),
        heat_load_limit_J_m2=jnp.asarray(constraints.max_heat_load_J_m2 or jnp.inf, float),
        final_targets=jnp.asarray(targets, float),
        final_scales=jnp.asarray(final_scales, float),
        rate_limits_rad_s=jnp.asarray([r if r else jnp.inf for r in rates], float),
        free_alpha=free.alpha,
        free_bank=free.bank,
        free_final_time=fixed_step or free.final_time,
        tie_span=free.final_time,
        term_kinds=tuple(t.kind for t in terms),
        path_active=tuple(getattr(constraints, k) is not None for k in PATH_LIMITS),
        heat_load_active=constraints.max_heat_load_J_m2 is not None,
        final_active=final.active(),
        rate_active=tuple(r is not None and f for r, f in zip(rates, (free.alpha, free.bank))),
        transcription=transcription.kind,
        steps=transcription.steps,
        bounds=free.bounds,
    )


@dataclass
class OptimisationResult:
    """The outcome of an optimisation run (host values; SI).

    Attributes:
        problem: the optimal :class:`EntryProblem` (its schedules hold the optimum).
        optimisation: the problem that was solved.
        z: the best decision vector (the initial guess if no iterate was finite).
        status: how the run ended.
        iterations: iterations run.
        evaluation: the rows at ``z`` (its ``info`` the problem's report quantities).
        violations: scaled violation of each named constraint at ``z``.
        worst_violation: the largest of them.
        t_final_s: the final time of ``z``'s flight, s.
        history: the per-iteration history.
        state: the solver's final state (continue a run from it).
        message: why a run that did not converge stopped ("" when it converged).
        first_step_s, loop_s: wall time of the first step (its compilation) and of the loop.
    """

    problem: EntryProblem
    optimisation: AbstractConstrainedProblem
    z: Array
    status: OptimiserStatus
    iterations: int
    evaluation: Evaluation
    violations: dict
    worst_violation: float
    t_final_s: float
    history: History
    state: object
    message: str
    first_step_s: float | None
    loop_s: float


def result_of(optimisation: AbstractConstrainedProblem, run, what: str = "optimisation"
              ) -> tuple[Array, OptimiserStatus, str, tuple[Evaluation, Array, EntryProblem]]:
    """The best decision vector of a finished run (the initial guess if none was finite),
    its status, a message, and :func:`evaluate_at` there (the evaluation, the violations,
    the problem)."""
    state = run.state
    status = OptimiserStatus(int(state.status))
    never_finite = not np.isfinite(float(state.best.objective))
    z = optimisation.initial_z() if never_finite else state.best.z
    message = ""
    if status == OptimiserStatus.non_finite:
        message = (f"{what} stopped at iteration {int(state.iteration)}: a non-finite objective, constraint or "
                   f"gradient (a failed flight); returning the best iterate so far"
                   + (" (none was finite: the initial guess)" if never_finite else ""))
    elif status == OptimiserStatus.max_iterations:
        message = f"{what} stopped after {int(state.iteration)} iterations without meeting the convergence tests"
    return z, status, message, evaluate_at(optimisation, z)


def _evaluate(optimisation: AbstractConstrainedProblem, z: Array) -> tuple[Evaluation, Array, EntryProblem]:
    evaluation = optimisation.evaluate(z)
    return evaluation, optimisation.violations(evaluation), optimisation.optimum(z)


_evaluate_jit = eqx.filter_jit(_evaluate)


def evaluate_at(optimisation: AbstractConstrainedProblem, z: Array) -> tuple[Evaluation, Array, EntryProblem]:
    """``optimisation.evaluate(z)``, the violations of that evaluation and the problem of
    ``z`` (``optimum``), as one program per problem structure (kept where the command line
    keeps executables: a repeated command loads it instead of tracing the flight again,
    and the violations and the schedules are not a dozen small programs of their own)."""
    from ..simulation.executable_cache import call_cached

    return call_cached(_evaluate, _evaluate_jit, optimisation, jnp.asarray(z, dtype=float), name="optimiser-evaluate")


def run_optimisation(
    optimisation: FreeNodes,
    options: SolverOptions = SolverOptions(),
    iterations: int = 500,
    state=None,
    history: History | None = None,
    on_step: Callable[[object, StepReport, History], None] | None = None,
    what: str = "optimisation",
    alongside: Callable[[], None] | None = None,
    before_evaluation: Callable[[], None] | None = None,
) -> OptimisationResult:
    """Solve a built problem (:class:`TrajectoryOptimisation`, :class:`RobustOptimisation`)
    with ``options.solver()`` for at most ``iterations`` iterations.

    ``state``, ``history``: continue a run (a checkpoint); ``on_step(state, report,
    history)`` after every iteration (a progress bar, a checkpoint); ``alongside()``
    once the solver's step program is being compiled or has been loaded (see
    :func:`run_steps`);
    ``before_evaluation()`` after the last iteration, before the answer is evaluated (a
    caller building that program on another thread waits for it there).
    """
    run = run_steps(optimisation, options.solver(), iterations, state=state, history=history, on_step=on_step,
                    alongside=alongside)
    if before_evaluation is not None:
        before_evaluation()
    z, status, message, (evaluation, violations, problem) = result_of(optimisation, run, what)
    violations = np.asarray(violations)
    return OptimisationResult(
        problem=problem, optimisation=optimisation, z=z, status=status,
        iterations=int(run.state.iteration), evaluation=evaluation,
        violations=dict(zip(optimisation.constraint_names(), violations.tolist())),
        worst_violation=float(violations.max()) if violations.size else 0.0,
        t_final_s=optimisation.final_time_s(z, evaluation),
        history=run.history, state=run.state, message=message, first_step_s=run.first_step_s, loop_s=run.loop_s,
    )


def optimise_nominal(
    problem: EntryProblem,
    objective: ObjectiveTerm | Sequence[ObjectiveTerm],
    constraints: Constraints = Constraints(),
    free: FreeControls = FreeControls(bank=True),
    transcription: Transcription = Transcription(),
    options: SolverOptions = SolverOptions(),
    iterations: int = 500,
    state=None,
    history: History | None = None,
    on_step: Callable[[object, StepReport, History], None] | None = None,
) -> OptimisationResult:
    """Optimise ``problem``'s free control schedules: :func:`build_optimisation`, then
    :func:`run_optimisation` (see both for the arguments)."""
    optimisation = build_optimisation(problem, objective, constraints, free, transcription)
    return run_optimisation(optimisation, options, iterations, state=state, history=history, on_step=on_step)
