"""Entry trajectory optimisation: control schedules under path and terminal constraints.

The decision vector ``z`` holds the free control nodes (angle of attack, bank) in an
unbounded coordinate, the final time ``t_f`` (as ``log(t_f / t_f0)``) and the epigraph
bounds of min-max objectives. Each evaluation flies the trajectory by single shooting:

* ``transcription = "fixed_step"`` (default): classical RK4 with a fixed number of steps
  over ``[0, t_f]`` in normalised time ``t/t_f``, ``t_f`` free; the end of the flight is
  defined by the terminal equality constraints (e.g. the Shuttle's h, v and gamma at the
  TAEM interface). A ``lax.scan`` of one RK4 step compiles in a fraction of the time of
  an adaptive solver with events, and compile time dominates the wall time of a
  single-shooting optimisation (see ``experiments/bench_optimise.py``).
* ``transcription = "adaptive"``: :func:`edla_jax.simulate.simulate` (diffrax Tsit5 with
  a PID controller) ending on the config's termination events; the terminal constraints
  are evaluated at the event, whose time sensitivity the event root find includes.

Constraints (scale-aware: each is divided by its limit or by a stated unit, so a scaled
violation of 1e-4 means 0.01 % of a limit, 1e-4 deg of an angle or 0.1 m of altitude
per km of target):

* path inequalities at every transcription point: ``q/q_max - 1 <= 0`` for the heat
  rate, load factor and dynamic pressure, each point with its own multiplier;
* ``Q/Q_max - 1 <= 0`` for the heat load;
* terminal equalities on altitude, speed, flight-path angle, heading, latitude,
  longitude;
* rate limits ``|u_{i+1} - u_i| / (dt_node * rate_max) - 1 <= 0`` on time schedules.

They enter an augmented Lagrangian (Hestenes–Powell–Rockafellar, Nocedal & Wright,
*Numerical Optimization*, §17.3–17.4)::

    L(z; lam, nu, mu) = f(z) + lam.c(z) + mu/2 |c(z)|^2
                        + 1/(2 mu) sum(max(0, nu + mu g(z))^2 - nu^2)

minimised over ``z`` by optax L-BFGS (zoom line search) or Adam for a number of inner
iterations, after which ``lam += mu c``, ``nu = max(0, nu + mu g)`` and ``mu`` grows
when the worst violation has not dropped by 4x. The run ends when every constraint is
met to ``constraint_tolerance`` and the inner problem is converged (gradient norm or
objective change), or after ``iterations``, or at the first non-finite value or
gradient (status ``non_finite``: the best iterate so far is returned).

One iteration is :func:`step`, a pure function of (problem, state) with static shapes:
multipliers and the penalty weight are traced, so the outer loop never recompiles.
:func:`solve` runs it in a ``lax.while_loop`` (jittable, vmappable); the CLI drives the
same step from Python for its progress bar and checkpoints.
"""

from __future__ import annotations

import math
from typing import Any, Literal, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import optax
from jax import Array
from pydantic import Field, model_validator

from .config import (
    Config,
    ConfigError,
    _BadValue,
    _Table,
    build_problem,
    validate_model,
)
from .controls import ControlSchedules, Schedule
from .dynamics import GAMMA, LAT, LON, MODELS, PSI, STATE_SIZE, H, V
from .simulate import EntryProblem, _vector_field, simulate
from .vehicle import flight_condition

DEG = math.pi / 180.0

OBJECTIVE_KINDS = (
    "max_final_latitude",
    "min_final_latitude",
    "max_downrange",
    "target_downrange",
    "target",
    "min_heat_load",
    "min_peak_heat_rate",
    "min_peak_load_factor",
    "min_peak_dynamic_pressure",
)
PEAK_KINDS = {
    "min_peak_heat_rate": "heat_rate_W_m2",
    "min_peak_load_factor": "load_factor_g",
    "min_peak_dynamic_pressure": "dynamic_pressure_Pa",
}
PATH_LIMITS = {
    "max_heat_rate_W_m2": "heat_rate_W_m2",
    "max_load_factor_g": "load_factor_g",
    "max_dynamic_pressure_Pa": "dynamic_pressure_Pa",
}
FINAL_KEYS = ("altitude_m", "speed_mps", "flight_path_deg", "heading_deg", "latitude_deg", "longitude_deg")
STATUS = ("running", "converged", "max_iterations", "non_finite")


# ------------------------------------------------------------------ config tables

class ObjectiveTerm(_Table):
    kind: Literal[OBJECTIVE_KINDS]  # type: ignore[valid-type]
    weight: float = Field(1.0, gt=0)
    latitude_deg: float | None = Field(None, ge=-90, le=90)
    longitude_deg: float | None = None
    downrange_m: float | None = Field(None, gt=0)
    scale_m: float = Field(10_000.0, gt=0)

    @model_validator(mode="after")
    def _needs(self):
        if self.kind == "target" and (self.latitude_deg is None or self.longitude_deg is None):
            missing = "latitude_deg" if self.latitude_deg is None else "longitude_deg"
            raise _BadValue(missing, "a number (deg): kind = \"target\" needs latitude_deg and longitude_deg")
        if self.kind == "target_downrange" and self.downrange_m is None:
            raise _BadValue("downrange_m", "a number > 0 (m): kind = \"target_downrange\" needs it")
        return self


class ObjectiveConfig(ObjectiveTerm):
    """``[objective]``: one term (``kind`` ...) or a weighted sum (``[[objective.terms]]``)."""

    kind: Literal[OBJECTIVE_KINDS] | None = None  # type: ignore[valid-type]
    terms: list[ObjectiveTerm] | None = None

    @model_validator(mode="after")
    def _one_form(self):
        if (self.kind is None) == (self.terms is None or len(self.terms) == 0):
            raise _BadValue("kind", f"exactly one of kind (one of {', '.join(OBJECTIVE_KINDS)}) or [[objective.terms]]")
        return self

    def term_list(self) -> list[ObjectiveTerm]:
        if self.terms:
            return list(self.terms)
        data = self.model_dump(exclude={"terms"})
        return [ObjectiveTerm(**data)]


class FinalConstraints(_Table):
    altitude_m: float | None = None
    speed_mps: float | None = Field(None, ge=0)
    flight_path_deg: float | None = Field(None, ge=-90, le=90)
    heading_deg: float | None = None
    latitude_deg: float | None = Field(None, ge=-90, le=90)
    longitude_deg: float | None = None


class ConstraintsConfig(_Table):
    max_heat_rate_W_m2: float | None = Field(None, gt=0)
    max_heat_load_J_m2: float | None = Field(None, gt=0)
    max_load_factor_g: float | None = Field(None, gt=0)
    max_dynamic_pressure_Pa: float | None = Field(None, gt=0)
    max_alpha_rate_deg_s: float | None = Field(None, gt=0)
    max_bank_rate_deg_s: float | None = Field(None, gt=0)
    final: FinalConstraints = FinalConstraints()


class OptimiserConfig(_Table):
    method: Literal["sqp", "lbfgs", "adam"] = "lbfgs"
    iterations: int = Field(500, gt=0)
    transcription: Literal["fixed_step", "adaptive"] = "fixed_step"
    steps: int = Field(400, ge=10, le=100_000)
    final_time_guess_s: float | None = Field(None, gt=0)
    inner_iterations: int = Field(60, gt=0)
    constraint_tolerance: float = Field(1e-4, gt=0)
    gradient_tolerance: float = Field(1e-7, gt=0)
    objective_tolerance: float = Field(1e-12, ge=0)
    penalty_initial: float = Field(10.0, gt=0)
    penalty_growth: float = Field(10.0, gt=1)
    penalty_max: float = Field(1e8, gt=0)
    learning_rate: float = Field(1e-2, gt=0)
    memory_size: int = Field(10, gt=0)
    checkpoint_every: int = Field(25, gt=0)
    bounds: Literal["squash", "clip"] = "squash"


class OptimiseSetup(NamedTuple):
    objective: ObjectiveConfig
    constraints: ConstraintsConfig
    optimiser: OptimiserConfig


def read_optimise_tables(cfg: Config) -> OptimiseSetup:
    """Validate ``[objective]``, ``[constraints]`` and ``[optimiser]``; raises ConfigError."""
    if cfg.objective is None:
        raise ConfigError(cfg.source, "objective", "an [objective] table (kind = ...) for optimise")
    objective = validate_model(ObjectiveConfig, cfg.objective, cfg.source, prefix="objective")
    constraints = validate_model(ConstraintsConfig, cfg.constraints or {}, cfg.source, prefix="constraints")
    optimiser = validate_model(OptimiserConfig, cfg.optimiser or {}, cfg.source, prefix="optimiser")
    c = cfg.controls
    free = c.alpha_deg.optimise or c.bank_deg.optimise
    if not free:
        raise ConfigError(cfg.source, "controls.bank_deg.optimise", "true for at least one schedule (bank_deg or alpha_deg)")
    final_given = [k for k in FINAL_KEYS if getattr(constraints.final, k) is not None]
    if optimiser.transcription == "fixed_step" and not final_given:
        raise ConfigError(
            cfg.source, "constraints.final",
            "at least one terminal condition (altitude_m, speed_mps, ...): it defines the end of a fixed-step flight",
        )
    return OptimiseSetup(objective, constraints, optimiser)


# ------------------------------------------------------------------ the problem pytree

class Outcome(eqx.Module):
    """What the objective and constraints read from one flown trajectory (SI).

    ``final_state`` is the 7 states followed by the heat load (J/m^2); the path arrays
    are at the transcription points, ``valid`` marks the points flown.
    """

    t_final_s: Array
    final_state: Array
    t_s: Array
    heat_rate_W_m2: Array
    load_factor_g: Array
    dynamic_pressure_Pa: Array
    valid: Array
    ok: Array


class _FlownControls(eqx.Module):
    """Control values already evaluated (rad): what :func:`flight_condition` calls with
    ``(t, state, planet)`` inside one RK4 stage of the fixed-step flight."""

    alpha_rad: Array
    bank_rad: Array

    def __call__(self, t_s, state, planet):
        return self.alpha_rad, self.bank_rad


def _time_schedules(problem: EntryProblem) -> bool:
    return problem.controls.alpha.independent == "time" and problem.controls.bank.independent == "time"


def _stage_controls(problem: EntryProblem, t_final_s: Array, steps: int) -> tuple[Array, Array]:
    """(alpha, bank) in rad at the RK4 stage times ``j dt/2``, ``j = 0 .. 2 steps``, of
    time schedules: evaluated once, vectorised, outside the integration loop."""
    t = jnp.arange(2 * steps + 1, dtype=float) * (0.5 * t_final_s / steps)
    return jax.vmap(problem.controls.alpha)(t), jax.vmap(problem.controls.bank)(t)


N_FIELD = STATE_SIZE + 1  # the 7 states and the heat load


def _extended_field(problem: EntryProblem, y: Array, a: Array, b: Array) -> Array:
    """``[dy/dt (8), load factor (g), dynamic pressure (Pa)]`` at state ``y`` flown with
    alpha ``a`` and bank ``b`` (rad): :func:`edla_jax.simulate._vector_field` (whose last
    entry, the heat load's rate, is the heat rate) and the path quantities from the same
    :func:`flight_condition`, so one program and its Jacobian serve both."""
    state = y[:STATE_SIZE]
    force, cond = flight_condition(0.0, state, problem.vehicle, _FlownControls(a, b), problem.atmosphere,
                                   problem.planet)
    d_state = MODELS[problem.settings.dynamics](state, force, problem.planet)
    return jnp.concatenate([d_state, jnp.stack([cond.heat_rate_W_m2, cond.load_factor_g, cond.dynamic_pressure_Pa])])


PATH_ROWS = slice(STATE_SIZE, STATE_SIZE + 3)  # heat rate, load factor, dynamic pressure in _extended_field


def _per_stage_and_end(u: Array) -> Array:
    """Values at the half-step times ``j dt/2`` (2 steps + 1) -> the value each RK4 stage
    reads (start, middle, middle, end of every step), then the final time's: the
    ``4 steps + 1`` points of :func:`_rk4_flight`'s stage loop."""
    per_stage = jnp.stack([u[0:-1:2], u[1::2], u[1::2], u[2::2]], axis=1).reshape(-1)
    return jnp.concatenate([per_stage, u[-1:]])


def _rk4_flight(problem: EntryProblem, t_final_s: Array, steps: int, alpha: Array, bank: Array):
    """The RK4 scan with the controls given at the stage times. Returns the states
    (steps + 1, 8), per step the four stage inputs and slopes (steps, 4, 8), and the
    heat rate, load factor and dynamic pressure at the states (steps + 1, 3)."""
    dt = t_final_s / steps
    y0 = jnp.concatenate([problem.initial_state, jnp.zeros(1)])

    # One RK4 stage per pass (the loop body holds one copy of the equations of motion,
    # a quarter of the program a four-stage body compiles to): stage i of a step reads
    # the state y + c_i dt k_{i-1}, c = (0, 1/2, 1/2, 1), adds w_i k_i, w = (1, 2, 2, 1),
    # to the step's sum, and the last stage advances y by dt/6 times the sum.
    def stage(carry, x):
        y, acc, k_prev = carry
        a, b, c, w, last = x
        y_in = y + c * dt * k_prev
        out = _extended_field(problem, y_in, a, b)
        k = out[:N_FIELD]
        acc = acc + w * k
        y_out = jnp.where(last, y + dt / 6.0 * acc, y)
        return (y_out, jnp.where(last, 0.0, acc), k), (y_in, k, y_out, out[PATH_ROWS])

    # A last pass at the final state (c = w = 0) gives its path quantities: those of
    # every state y_k are read off the first stage of step k, from the same program.
    stage_a, stage_b = _per_stage_and_end(alpha), _per_stage_and_end(bank)
    c = jnp.concatenate([jnp.tile(jnp.asarray([0.0, 0.5, 0.5, 1.0]), steps), jnp.zeros(1)])
    w = jnp.concatenate([jnp.tile(jnp.asarray([1.0, 2.0, 2.0, 1.0]), steps), jnp.zeros(1)])
    last = jnp.concatenate([jnp.tile(jnp.asarray([False, False, False, True]), steps), jnp.zeros(1, bool)])
    zero = jnp.zeros_like(y0)
    _, (y_in, k, y_out, paths) = jax.lax.scan(stage, (y0, zero, zero), (stage_a, stage_b, c, w, last))
    ny = y0.shape[0]
    ys = jnp.concatenate([y0[None, :], y_out[3:-1:4]])
    path_at_states = paths[0::4]  # stages 0, 4, ..., 4N: the first stage of each step, then y_N
    return ys, y_in[:-1].reshape(steps, 4, ny), k[:-1].reshape(steps, 4, ny), path_at_states


def fixed_step_outcome(problem: EntryProblem, t_final_s: Array, steps: int) -> Outcome:
    """Fly ``problem`` over ``[0, t_final_s]`` by ``steps`` classical RK4 steps (global
    error O(dt^4); the integrated heat load rides along as a state).

    Time schedules are evaluated once at the 2 steps + 1 stage times, outside the loop
    (the loop body is then the equations of motion only: smaller to compile, cheaper to
    differentiate); energy or speed schedules are evaluated at each stage's state."""
    ts = jnp.arange(steps + 1, dtype=float) * (t_final_s / steps)
    if _time_schedules(problem):
        alpha, bank = _stage_controls(problem, t_final_s, steps)
        ys, _, _, p = _rk4_flight(problem, t_final_s, steps, alpha, bank)
        heat, load, qdyn = p[:, 0], p[:, 1], p[:, 2]
    else:
        ys = _state_scheduled_flight(problem, t_final_s, steps)

        def condition_at(t, y):
            return flight_condition(t, y[:STATE_SIZE], problem.vehicle, problem.controls, problem.atmosphere,
                                    problem.planet)[1]

        c = jax.vmap(condition_at)(ts, ys)
        heat, load, qdyn = c.heat_rate_W_m2, c.load_factor_g, c.dynamic_pressure_Pa
    ok = jnp.all(jnp.isfinite(ys)) & jnp.isfinite(t_final_s)
    return Outcome(
        t_final_s=t_final_s, final_state=ys[-1], t_s=ts, heat_rate_W_m2=heat,
        load_factor_g=load, dynamic_pressure_Pa=qdyn,
        valid=jnp.ones(steps + 1, dtype=bool), ok=ok,
    )


def _state_scheduled_flight(problem: EntryProblem, t_final_s: Array, steps: int) -> Array:
    """RK4 with the schedules evaluated at each stage (energy or speed schedules)."""
    dt = t_final_s / steps
    y0 = jnp.concatenate([problem.initial_state, jnp.zeros(1)])

    def rk4(y, k):
        t = k * dt
        k1 = _vector_field(t, y, problem)
        k2 = _vector_field(t + 0.5 * dt, y + 0.5 * dt * k1, problem)
        k3 = _vector_field(t + 0.5 * dt, y + 0.5 * dt * k2, problem)
        k4 = _vector_field(t + dt, y + dt * k3, problem)
        y_next = y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return y_next, y_next

    _, ys = jax.lax.scan(rk4, y0, jnp.arange(steps, dtype=float))
    return jnp.concatenate([y0[None, :], ys])


def _field_jacobians(problem: EntryProblem, points: Array, a: Array, b: Array) -> tuple[Array, Array]:
    """Jacobians of :func:`_extended_field` with respect to the state (P, 10, 8) and to
    (alpha, bank) (P, 10, 2) at P points at once (one vectorised program, no loop)."""
    def f(y, u):
        return _extended_field(problem, y, u[0], u[1])

    return jax.vmap(jax.jacfwd(f, argnums=(0, 1)))(points, jnp.stack([a, b], axis=1))


def _rk4_step_jacobians(dt, Jy, Ju, stage_k):
    """Jacobians of every RK4 step map ``y_{k+1} = Phi(y_k, u_k, dt)`` with respect to
    ``y_k`` (steps, 8, 8) and to ``(a0, a1, a2, b0, b1, b2, dt)`` (steps, 8, 7), where a, b
    are alpha and bank at the step's start, middle and end, from the vector field's
    Jacobians ``Jy`` (4 steps, 8, 8) and ``Ju`` (4 steps, 8, 2) at the stage points
    (:func:`_field_jacobians`). The step's Jacobian follows by the chain rule
    through the four stages: dk1 = J1 dy + G1 du0, dY2 = dy + dt/2 dk1 + k1/2 d(dt), ...,
    dy' = dy + dt/6 (dk1 + 2 dk2 + 2 dk3 + dk4) + (k1 + 2 k2 + 2 k3 + k4)/6 d(dt)."""
    n_steps, ny = stage_k.shape[0], stage_k.shape[2]
    Jy = Jy.reshape(n_steps, 4, ny, ny)
    Ju = Ju.reshape(n_steps, 4, ny, 2)
    m = ny + 7  # columns: y (8), a0 a1 a2 b0 b1 b2 (6), dt (1)
    eye = jnp.eye(m)
    dy = jnp.broadcast_to(eye[:ny], (n_steps, ny, m))
    e_dt = eye[m - 1][None, None, :]
    # Stage i reads alpha/bank columns (start, mid, mid, end).
    sel = [(ny + 0, ny + 3), (ny + 1, ny + 4), (ny + 1, ny + 4), (ny + 2, ny + 5)]
    dtv = jnp.reshape(dt, ())

    def dk(i, dY):
        du = jnp.stack([eye[sel[i][0]], eye[sel[i][1]]])  # (2, m)
        return jnp.einsum("nij,njm->nim", Jy[:, i], dY) + jnp.einsum("nij,jm->nim", Ju[:, i], du)

    k = stage_k
    dk1 = dk(0, dy)
    dk2 = dk(1, dy + 0.5 * dtv * dk1 + 0.5 * k[:, 0, :, None] * e_dt)
    dk3 = dk(2, dy + 0.5 * dtv * dk2 + 0.5 * k[:, 1, :, None] * e_dt)
    dk4 = dk(3, dy + dtv * dk3 + k[:, 2, :, None] * e_dt)
    incr = (k[:, 0] + 2.0 * k[:, 1] + 2.0 * k[:, 2] + k[:, 3]) / 6.0
    d_next = dy + dtv / 6.0 * (dk1 + 2.0 * dk2 + 2.0 * dk3 + dk4) + incr[:, :, None] * e_dt
    return d_next[:, :, :ny], d_next[:, :, ny:]


def fixed_step_jacobian(prob: "TrajectoryOptimisation", z: Array) -> tuple[Array, Array, dict]:
    """Rows ``F = [f, c, g]`` of :func:`_flat_evaluation` and their Jacobian ``dF/dz``
    for the fixed-step transcription with time schedules, by discrete forward
    sensitivities (the exact derivative of the RK4 recursion, as forward-mode AD would
    give, but structured):

    * the controls at the stage times and t_f as functions of z: one small Jacobian;
    * the vector field's Jacobian at every stage point, all at once, composed into each
      step's Jacobians ``A_k = dy_{k+1}/dy_k``, ``B_k = dy_{k+1}/du_k``
      (:func:`_rk4_step_jacobians`);
    * the sensitivities ``S_{k+1} = A_k S_k + B_k du_k/dz`` (one scan of small matrix
      products), the path quantities' by their pointwise Jacobians;
    * the rows by one forward-mode product through :meth:`evaluate_outcome`.

    Only the plain RK4 scan and small matrix recursions run in a loop, so it compiles in
    a fraction of the time of ``jacfwd`` through the flight and runs several times
    faster (``experiments/bench_optimise.py``)."""
    steps = prob.steps
    n = z.shape[0]

    def controls_of(zz):
        problem_, t_final_, _ = prob.unpack(zz)
        a_, b_ = _stage_controls(problem_, t_final_, steps)
        return a_, b_, t_final_

    problem, _, _ = prob.unpack(z)
    alpha, bank, t_final = controls_of(z)
    d_alpha, d_bank, d_tf = jax.jacfwd(controls_of)(z)  # (2N+1, n), (2N+1, n), (n,)
    ys, stage_y, stage_k, paths = _rk4_flight(problem, t_final, steps, alpha, bank)
    dt = t_final / steps
    ny = ys.shape[1]
    # The stage points of every step, then the last state (for the path quantities).
    points = jnp.concatenate([stage_y.reshape(-1, ny), ys[-1:]])
    Jy, Ju = _field_jacobians(problem, points, _per_stage_and_end(alpha), _per_stage_and_end(bank))
    A, B = _rk4_step_jacobians(dt, Jy[:-1, :ny], Ju[:-1, :ny], stage_k)
    Q = jnp.stack([d_alpha[0:-1:2], d_alpha[1::2], d_alpha[2::2], d_bank[0:-1:2], d_bank[1::2], d_bank[2::2],
                   jnp.broadcast_to(d_tf / steps, (steps, n))], axis=1)  # (N, 7, n)
    BQ = jnp.einsum("kij,kjm->kim", B, Q)

    def sens(S, x):
        a_k, bq_k = x
        S_next = a_k @ S + bq_k
        return S_next, S_next

    _, S = jax.lax.scan(sens, jnp.zeros((ny, n)), (A, BQ))
    S = jnp.concatenate([jnp.zeros((1, ny, n)), S])  # (N+1, 8, n)

    if any(prob.path_active) or prob.peak_terms:
        # Point k is the first stage of step k (the last state: the extra point).
        at_points = jnp.concatenate([jnp.arange(steps) * 4, jnp.asarray([4 * steps])])
        Cy, Cu = Jy[at_points][:, PATH_ROWS], Ju[at_points][:, PATH_ROWS]
        d_paths = (jnp.einsum("kpi,kin->kpn", Cy, S) + Cu[:, :, 0, None] * d_alpha[::2][:, None, :]
                   + Cu[:, :, 1, None] * d_bank[::2][:, None, :])
    else:
        d_paths = jnp.zeros(paths.shape + (n,))
    ts = jnp.arange(steps + 1, dtype=float) * dt
    d_ts = (jnp.arange(steps + 1, dtype=float) / steps)[:, None] * d_tf[None, :]
    ok = jnp.all(jnp.isfinite(ys)) & jnp.isfinite(t_final)
    valid = jnp.ones(steps + 1, dtype=bool)

    def rows(zz, tf, fs, tt, p):
        out = Outcome(t_final_s=tf, final_state=fs, t_s=tt, heat_rate_W_m2=p[:, 0], load_factor_g=p[:, 1],
                      dynamic_pressure_Pa=p[:, 2], valid=valid, ok=ok)
        f, c, g, info = prob.evaluate_outcome(zz, out)
        return jnp.concatenate([f[None], c, g]), info

    primals = (z, t_final, ys[-1], ts, paths)
    F, info = rows(*primals)

    def column(e, dtf_i, dfs_i, dts_i, dp_i):
        return jax.jvp(lambda *a: rows(*a)[0], primals, (e, dtf_i, dfs_i, dts_i, dp_i))[1]

    jac = jax.vmap(column, out_axes=1)(jnp.eye(n), d_tf, S[-1].T, d_ts.T, jnp.moveaxis(d_paths, 2, 0))
    return F, jac, info


def adaptive_outcome(problem: EntryProblem) -> Outcome:
    """Fly ``problem`` with :func:`edla_jax.simulate.simulate` (ends on its events)."""
    from .simulate import STATUS_CODES

    tr = simulate(problem)
    bad = (tr.status == STATUS_CODES["non_finite"]) | (tr.status == STATUS_CODES["solver_failure"])
    c = tr.condition
    return Outcome(
        t_final_s=tr.t_final_s, final_state=tr.final_state, t_s=tr.t_s, heat_rate_W_m2=c.heat_rate_W_m2,
        load_factor_g=c.load_factor_g, dynamic_pressure_Pa=c.dynamic_pressure_Pa, valid=tr.valid,
        ok=jnp.logical_not(bad) & jnp.all(jnp.isfinite(tr.final_state)),
    )


def _squash(w, lower, upper):
    mid, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
    # The clip removes rounding only (mid + half tanh can land an ulp outside).
    return jnp.clip(mid + half * jnp.tanh(w), lower, upper)


def _unsquash(x, lower, upper):
    mid, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
    r = jnp.where(half > 0, (x - mid) / jnp.where(half > 0, half, 1.0), 0.0)
    return jnp.arctanh(jnp.clip(r, -1.0 + 1e-9, 1.0 - 1e-9))


class FreeNodes(eqx.Module):
    """The free control nodes' counts of a problem with the fields ``base`` (an
    :class:`EntryProblem`), ``free_alpha`` and ``free_bank``: shared by the nominal
    (:class:`TrajectoryOptimisation`) and the robust (:mod:`edla_jax.robust`) problems."""

    @property
    def n_alpha(self) -> int:
        return self.base.controls.alpha.values_rad.shape[0] if self.free_alpha else 0

    @property
    def n_bank(self) -> int:
        return self.base.controls.bank.values_rad.shape[0] if self.free_bank else 0


class TrajectoryOptimisation(FreeNodes):
    """One optimisation problem: the base :class:`EntryProblem`, which controls are free,
    the objective terms and the constraints. A pytree: every number is a traced leaf
    (an issue-7 batch can vmap over ``base.initial_state``); what shapes the program is
    static.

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
    final_targets: Array  # (6,) SI, in FINAL_KEYS order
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
    @property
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

    def fly(self, z: Array) -> tuple[EntryProblem, Outcome, Array]:
        problem, t_final, peaks = self.unpack(z)
        if self.transcription == "fixed_step":
            out = fixed_step_outcome(problem, t_final, self.steps)
        else:
            out = adaptive_outcome(problem)
        return problem, out, peaks

    # ---- objective and constraints
    def evaluate(self, z: Array) -> tuple[Array, Array, Array, dict]:
        """(objective f, equalities c, inequalities g <= 0, named raw quantities)."""
        _, out, _ = self.fly(z)
        return self.evaluate_outcome(z, out)

    def evaluate_outcome(self, z: Array, out: Outcome) -> tuple[Array, Array, Array, dict]:
        """:func:`evaluate` given the flown outcome of ``z`` (the rows as a function of
        the decision vector and of the trajectory: see :func:`fixed_step_jacobian`)."""
        problem, _, peaks = self.unpack(z)
        fs = out.final_state
        radius = problem.planet.radius_m
        lat0, lon0 = self.base.initial_state[LAT], self.base.initial_state[LON]
        downrange_m = radius * _central_angle(lat0, lon0, fs[LAT], fs[LON])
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
        info = {
            "t_final_s": out.t_final_s, "final_state": fs, "downrange_m": downrange_m,
            "peak_heat_rate_W_m2": jnp.max(jnp.where(out.valid, out.heat_rate_W_m2, -jnp.inf)),
            "peak_load_factor_g": jnp.max(jnp.where(out.valid, out.load_factor_g, -jnp.inf)),
            "peak_dynamic_pressure_Pa": jnp.max(jnp.where(out.valid, out.dynamic_pressure_Pa, -jnp.inf)),
            "ok": out.ok,
        }
        return f, c, g, info

    def constraint_names(self) -> list[str]:
        """Names of the reported violations, in :func:`violations` order."""
        names = [f"peak_{PEAK_KINDS[self.term_kinds[j]]}_bound" for j in self.peak_terms]
        names += [k for k, a in zip(PATH_LIMITS, self.path_active) if a]
        if self.heat_load_active:
            names.append("max_heat_load_J_m2")
        names += [f"{n}_rate" for n, a in zip(("alpha", "bank"), self.rate_active) if a]
        names += [f"final_{k}" for k, a in zip(FINAL_KEYS, self.final_active) if a]
        return names

    def violations(self, c: Array, g: Array) -> Array:
        """Worst scaled violation of each named constraint (0 where met)."""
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


def _central_angle(lat1, lon1, lat2, lon2):
    """Great-circle angle, rad (haversine form; smooth away from zero separation)."""
    a = jnp.sin(0.5 * (lat2 - lat1)) ** 2 + jnp.cos(lat1) * jnp.cos(lat2) * jnp.sin(0.5 * (lon2 - lon1)) ** 2
    return 2.0 * jnp.arcsin(jnp.sqrt(jnp.clip(a, 1e-30, 1.0)))


def _chord_m(radius, lat1, lon1, lat2, lon2):
    a = jnp.sin(0.5 * (lat2 - lat1)) ** 2 + jnp.cos(lat1) * jnp.cos(lat2) * jnp.sin(0.5 * (lon2 - lon1)) ** 2
    return 2.0 * radius * jnp.sqrt(a + 1e-30)


def miss_distance_m(radius_m, lat_rad, lon_rad, target_lat_rad, target_lon_rad) -> Array:
    """Great-circle distance from (lat, lon) to the target, m."""
    return radius_m * _central_angle(target_lat_rad, target_lon_rad, lat_rad, lon_rad)


# ------------------------------------------------------------------ the solver

class SolverState(eqx.Module):
    """The optimiser's whole state (a pytree: checkpointed leaf by leaf)."""

    z: Array
    opt_state: Any
    lam: Array
    nu: Array
    mu: Array
    inner: Array
    outer: Array
    iteration: Array
    last_value: Array
    last_violation: Array
    best_z: Array
    best_objective: Array
    best_violation: Array
    status: Array
    record: Array  # this iteration's history row (see HISTORY_COLUMNS)


class SolverOptions(eqx.Module):
    """Static solver settings (they shape the compiled step)."""

    method: str = eqx.field(static=True, default="lbfgs")
    inner_iterations: int = eqx.field(static=True, default=60)
    constraint_tolerance: float = eqx.field(static=True, default=1e-4)
    gradient_tolerance: float = eqx.field(static=True, default=1e-7)
    objective_tolerance: float = eqx.field(static=True, default=1e-12)
    penalty_initial: float = eqx.field(static=True, default=10.0)
    penalty_growth: float = eqx.field(static=True, default=10.0)
    penalty_max: float = eqx.field(static=True, default=1e8)
    learning_rate: float = eqx.field(static=True, default=1e-2)
    memory_size: int = eqx.field(static=True, default=10)
    # SQP: the step box |d_i| <= trust_radius in the decision vector's units (rad for the
    # nodes). 1 rad lets the nominal problems take the QP's full steps; the robust
    # problems use a smaller box (edla_jax.robust_command: their statistics are only
    # piecewise smooth where samples change event, e.g. from landing to skip-out).
    trust_radius: float = eqx.field(static=True, default=1.0)

    def optimiser(self) -> optax.GradientTransformationExtraArgs:
        if self.method == "adam":
            return optax.adam(self.learning_rate)
        return optax.lbfgs(
            memory_size=self.memory_size,
            linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=30, initial_guess_strategy="one"),
        )


def history_columns(prob: TrajectoryOptimisation, method: str = "lbfgs") -> list[str]:
    """Columns of one history row (the state's ``record``; wall time added by the driver).

    ``lbfgs``/``adam``: outer (augmented-Lagrangian) iteration, the augmented Lagrangian,
    the penalty weight mu and the gradient norm of the Lagrangian. ``sqp``: line-search
    halvings, the merit function, its penalty weight and the KKT residual."""
    if method == "sqp":
        head = ["iteration", "line_search_halvings", "objective", "merit", "merit_weight", "worst_violation", "grad_norm"]
    else:
        head = ["iteration", "outer", "objective", "lagrangian", "penalty", "worst_violation", "grad_norm"]
    return [*head, *[f"violation_{n}" for n in prob.constraint_names()]]


def _lagrangian(prob: TrajectoryOptimisation, z, lam, nu, mu):
    f, c, g, info = prob.evaluate(z)
    value = f + jnp.dot(lam, c) + 0.5 * mu * jnp.dot(c, c)
    value = value + jnp.sum(jnp.maximum(0.0, nu + mu * g) ** 2 - nu ** 2) / (2.0 * mu)
    # A failed flight is +inf, which the line search treats as "too far" and backs off.
    value = jnp.where(info["ok"], value, jnp.inf)
    return value, (f, c, g, info)


def _init_optimiser(options: SolverOptions, z: Array):
    with jax.numpy_dtype_promotion("standard"):
        return options.optimiser().init(z)


def init_state(prob: TrajectoryOptimisation, options: SolverOptions, z0: Array | None = None):
    """Solver state at the start (``z0`` defaults to the problem's initial guess)."""
    if options.method == "sqp":
        return sqp_init_state(prob, options, z0)
    z = prob.initial_z() if z0 is None else jnp.asarray(z0, float)
    _, c, g, _ = jax.eval_shape(prob.evaluate, z)
    n_rec = len(history_columns(prob))
    state = SolverState(
        z=z, opt_state=_init_optimiser(options, z), lam=jnp.zeros(c.shape), nu=jnp.zeros(g.shape),
        mu=jnp.asarray(options.penalty_initial, float), inner=jnp.asarray(0), outer=jnp.asarray(0),
        iteration=jnp.asarray(0), last_value=jnp.asarray(jnp.inf), last_violation=jnp.asarray(jnp.inf),
        best_z=z, best_objective=jnp.asarray(jnp.inf), best_violation=jnp.asarray(jnp.inf),
        status=jnp.asarray(0), record=jnp.full(n_rec, jnp.nan),
    )
    return _strong(state)


def step(prob: TrajectoryOptimisation, options: SolverOptions, state):
    """One iteration. ``lbfgs``/``adam``: evaluate the augmented Lagrangian and its
    gradient at ``state.z``; then either update the multipliers (inner problem converged)
    or take one optimiser step. ``sqp``: :func:`sqp_step`. Pure, static shapes; a
    finished state (status != 0) is returned unchanged."""
    if options.method == "sqp":
        return sqp_step(prob, options, state)
    opt = options.optimiser()
    tol = options.constraint_tolerance

    def value_fn(z):
        return _lagrangian(prob, z, state.lam, state.nu, state.mu)[0]

    (value, (f, c, g, info)), grad = jax.value_and_grad(
        lambda z: _lagrangian(prob, z, state.lam, state.nu, state.mu), has_aux=True
    )(state.z)
    viol = prob.violations(c, g)
    worst = jnp.max(viol) if viol.shape[0] else jnp.zeros(())
    grad_norm = jnp.max(jnp.abs(grad))
    finite = jnp.isfinite(value) & jnp.all(jnp.isfinite(grad)) & info["ok"]

    # Best iterate: feasible beats infeasible; then the lower objective (feasible) or
    # the lower violation (infeasible).
    feasible, best_feasible = worst <= tol, state.best_violation <= tol
    better = finite & jnp.where(
        feasible, jnp.logical_not(best_feasible) | (f < state.best_objective),
        jnp.logical_not(best_feasible) & (worst < state.best_violation),
    )
    best_z = jnp.where(better, state.z, state.best_z)
    best_objective = jnp.where(better, f, state.best_objective)
    best_violation = jnp.where(better, worst, state.best_violation)

    change = jnp.abs(state.last_value - value)
    stalled = change <= options.objective_tolerance * (1.0 + jnp.abs(value))
    inner_done = (grad_norm <= options.gradient_tolerance) | stalled | (state.inner >= options.inner_iterations)
    converged = inner_done & feasible & ((grad_norm <= options.gradient_tolerance) | stalled)
    record = jnp.concatenate([
        jnp.stack([state.iteration.astype(float), state.outer.astype(float), f, value, state.mu, worst, grad_norm]),
        viol,
    ])

    def multipliers(_):
        with jax.numpy_dtype_promotion("standard"):
            fresh = opt.init(state.z)
        lam = state.lam + state.mu * c
        nu = jnp.maximum(0.0, state.nu + state.mu * g)
        grow = worst > 0.25 * state.last_violation
        mu = jnp.where(grow, jnp.minimum(state.mu * options.penalty_growth, options.penalty_max), state.mu)
        return state.z, fresh, lam, nu, mu, jnp.asarray(0), state.outer + 1, jnp.asarray(jnp.inf), worst

    def descend(_):
        # optax's L-BFGS mixes int32 and int64 indices: allow standard promotion inside it
        # (the tests run with strict promotion).
        with jax.numpy_dtype_promotion("standard"):
            if options.method == "adam":
                updates, opt_state = opt.update(grad, state.opt_state, state.z)
            else:
                updates, opt_state = opt.update(
                    grad, state.opt_state, state.z, value=value, grad=grad, value_fn=value_fn
                )
        z = state.z + updates
        return z, opt_state, state.lam, state.nu, state.mu, state.inner + 1, state.outer, value, state.last_violation

    z, opt_state, lam, nu, mu, inner, outer, last_value, last_violation = jax.lax.cond(
        inner_done & jnp.logical_not(converged), multipliers, descend, None
    )
    bad_step = jnp.logical_not(jnp.all(jnp.isfinite(z)))
    status = jnp.where(converged, 1, 0)
    status = jnp.where(finite & bad_step, 3, status)
    status = jnp.where(finite, status, 3)
    stop = status != 0
    new = SolverState(
        z=jnp.where(stop, state.z, z),
        opt_state=jax.tree.map(lambda a, b: jnp.where(stop, a, b), state.opt_state, opt_state),
        lam=jnp.where(stop, state.lam, lam), nu=jnp.where(stop, state.nu, nu), mu=jnp.where(stop, state.mu, mu),
        inner=inner, outer=outer, iteration=state.iteration + 1, last_value=last_value,
        last_violation=last_violation, best_z=best_z, best_objective=best_objective,
        best_violation=best_violation, status=status, record=record,
    )
    # A finished state stays as it is.
    return jax.tree.map(lambda old, upd: jnp.where(state.status != 0, old, upd), state, new)


def finish(state, max_iterations: int):
    """Mark a state that ran out of iterations (status ``max_iterations``)."""
    status = jnp.where((state.status == 0) & (state.iteration >= max_iterations), 2, state.status)
    return eqx.tree_at(lambda s: s.status, state, status)


def solve(prob: TrajectoryOptimisation, options: SolverOptions, iterations: int, z0: Array | None = None):
    """The whole optimisation as one pure function (``lax.while_loop`` of :func:`step`):
    jittable and vmappable (e.g. over ``prob.base.initial_state``). Returns the final
    state; its ``best_z`` is the answer (``unpack``/``evaluate`` it)."""
    state = init_state(prob, options, z0)
    state = jax.lax.while_loop(
        lambda s: (s.status == 0) & (s.iteration < iterations), lambda s: step(prob, options, s), state
    )
    return finish(state, iterations)


# ------------------------------------------------------------------ from a config

def _trajectory_guess(problem: EntryProblem):
    return eqx.filter_jit(simulate)(problem)


def build_optimisation(cfg: Config, setup: OptimiseSetup | None = None) -> tuple[TrajectoryOptimisation, SolverOptions]:
    """The :class:`TrajectoryOptimisation` and :class:`SolverOptions` a config describes.

    The scales of the heat-load and peak objectives and the final-time guess (where the
    config gives none) come from one adaptive simulation of the initial guess.
    """
    setup = read_optimise_tables(cfg) if setup is None else setup
    obj, cons, opt = setup
    base = build_problem(cfg)
    c = cfg.controls
    tie = bool(c.optimise_final_time)
    terms = obj.term_list()
    needs_guess = any(t.kind == "min_heat_load" or t.kind in PEAK_KINDS for t in terms)
    t_guess = None
    if tie:
        t_guess = c.span[1] if c.span is not None else cfg.termination.max_time_s
    if opt.final_time_guess_s is not None:
        t_guess = opt.final_time_guess_s
    tr0 = None
    if needs_guess or (t_guess is None and opt.transcription == "fixed_step"):
        tr0 = _trajectory_guess(base)
        if t_guess is None:
            t_guess = float(tr0.t_final_s)
    if t_guess is None:
        t_guess = cfg.termination.max_time_s
    scales = []
    for t in terms:
        if t.kind == "min_heat_load":
            s = cons.max_heat_load_J_m2 or float(tr0.heat_load_J_m2)
        elif t.kind in PEAK_KINDS:
            s = {"min_peak_heat_rate": cons.max_heat_rate_W_m2 or float(tr0.peak_heat_rate_W_m2),
                 "min_peak_load_factor": cons.max_load_factor_g or float(tr0.peak_load_factor_g),
                 "min_peak_dynamic_pressure": cons.max_dynamic_pressure_Pa or float(tr0.peak_dynamic_pressure_Pa)}[t.kind]
        else:
            s = t.scale_m
        scales.append(max(s, 1e-30))
    fin = cons.final
    targets, fscales, active = [], [], []
    for key in FINAL_KEYS:
        v = getattr(fin, key)
        active.append(v is not None)
        v = 0.0 if v is None else v
        if key == "altitude_m":
            targets.append(v)
            fscales.append(max(abs(v), 1000.0))  # relative, or per km near the ground
        elif key == "speed_mps":
            targets.append(v)
            fscales.append(max(abs(v), 100.0))
        else:
            targets.append(math.radians(v))
            fscales.append(DEG)  # a scaled violation of 1e-4 is 1e-4 deg
    rates = [cons.max_alpha_rate_deg_s, cons.max_bank_rate_deg_s]
    free = (c.alpha_deg.optimise, c.bank_deg.optimise)
    for name, r, fr, sched in zip(("alpha", "bank"), rates, free, (base.controls.alpha, base.controls.bank)):
        if r is None:
            continue
        key = f"constraints.max_{name}_rate_deg_s"
        if c.independent != "time":
            raise ConfigError(cfg.source, key, "a rate limit only on schedules in time (controls.independent = \"time\")")
        if not fr or sched.values_rad.shape[0] < 2:
            raise ConfigError(cfg.source, key, f"a free schedule (controls.{name}_deg.optimise = true) of at least two nodes")
    prob = TrajectoryOptimisation(
        base=base,
        t_final_guess_s=jnp.asarray(t_guess, float),
        target_lat_lon_rad=jnp.asarray([[math.radians(t.latitude_deg or 0.0), math.radians(t.longitude_deg or 0.0)]
                                        for t in terms], float),
        target_downrange_m=jnp.asarray([t.downrange_m or 0.0 for t in terms], float),
        term_weights=jnp.asarray([t.weight for t in terms], float),
        term_scales=jnp.asarray(scales, float),
        path_limits=jnp.asarray([getattr(cons, k) or jnp.inf for k in PATH_LIMITS], float),
        heat_load_limit_J_m2=jnp.asarray(cons.max_heat_load_J_m2 or jnp.inf, float),
        final_targets=jnp.asarray(targets, float),
        final_scales=jnp.asarray(fscales, float),
        rate_limits_rad_s=jnp.asarray([math.radians(r) if r else jnp.inf for r in rates], float),
        free_alpha=bool(c.alpha_deg.optimise),
        free_bank=bool(c.bank_deg.optimise),
        free_final_time=opt.transcription == "fixed_step" or tie,
        tie_span=tie,
        term_kinds=tuple(t.kind for t in terms),
        path_active=tuple(getattr(cons, k) is not None for k in PATH_LIMITS),
        heat_load_active=cons.max_heat_load_J_m2 is not None,
        final_active=tuple(active),
        rate_active=tuple(bool(r is not None and fr) for r, fr in zip(rates, free)),
        transcription=opt.transcription,
        steps=opt.steps,
        bounds=opt.bounds,
    )
    options = SolverOptions(
        method=opt.method, inner_iterations=opt.inner_iterations, constraint_tolerance=opt.constraint_tolerance,
        gradient_tolerance=opt.gradient_tolerance, objective_tolerance=opt.objective_tolerance,
        penalty_initial=opt.penalty_initial, penalty_growth=opt.penalty_growth, penalty_max=opt.penalty_max,
        learning_rate=opt.learning_rate, memory_size=opt.memory_size,
    )
    return prob, options


# ------------------------------------------------------------------ SQP (method = "sqp")

class SQPState(eqx.Module):
    """State of the SQP iteration (a pytree; checkpointed leaf by leaf)."""

    z: Array
    hessian: Array  # damped-BFGS approximation of the Hessian of the Lagrangian
    lam: Array  # multipliers of the equalities
    nu: Array  # multipliers of the inequalities (>= 0)
    rho: Array  # weight of the l1 merit function
    prev_z: Array
    prev_grad_lagrangian: Array  # at prev_z with the current multipliers' structure
    prev_valid: Array
    iteration: Array
    best_z: Array
    best_objective: Array
    best_violation: Array
    status: Array
    record: Array
    last_objective: Array
    quiet: Array  # consecutive accepted iterations that changed the objective by < tolerance


def _qp_interior_point(B, q, E, e, G, h, lo, hi, iterations: int = 40):
    """min 1/2 d'Bd + q'd  s.t.  E d = e,  G d <= h,  lo <= d <= hi  by an
    infeasible-start primal-dual interior-point method (Nocedal & Wright §16.6) with a
    fixed iteration count (static shape, jittable). B must be positive definite. The
    bounds are rows of the inequality system ``A = [G; I; -I]`` whose products are done
    without forming them. Returns (d, lambda_E, y) with y the multipliers of
    ``[G d <= h, d <= hi, -d <= -lo]``.

    Tried and reverted: Mehrotra's predictor-corrector (no fewer SQP iterations, the
    same compile time) and stopping early on a KKT-residual test (it converges to
    round-off in ~20 iterations on the Shuttle, but the Apollo 10 case's SQP path is
    sensitive to the QP's last digits: 80-400 SQP iterations instead of 28, or a stop at
    a 33 km miss)."""
    n, me, mg = B.shape[0], E.shape[0], G.shape[0]
    b = jnp.concatenate([h, hi, -lo])
    mi = b.shape[0]

    def A_mul(v):
        return jnp.concatenate([G @ v, v, -v])

    def AT_mul(y):
        return G.T @ y[:mg] + y[mg:mg + n] - y[mg + n:]

    def residuals(d, s, y, lam):
        r_d = B @ d + q + E.T @ lam + AT_mul(y)
        r_e = E @ d - e
        r_p = A_mul(d) + s - b
        return r_d, r_e, r_p

    def max_step(v, dv):
        # Largest step in (0, 1] keeping v + step dv >= 0.
        ratio = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
        return jnp.minimum(1.0, jnp.min(ratio, initial=jnp.inf))

    def body(_, carry):
        d, s, y, lam = carry
        r_d, r_e, r_p = residuals(d, s, y, lam)
        mu = jnp.dot(s, y) / mi
        # Newton step towards the centred complementarity s y = mu / 10. Eliminating
        # ds = -r_p - A dd and dy = rhs_y + w A dd (w = y/s) leaves
        # [[B + A'WA, E'], [E, 0]] [dd; dlam] = [-(r_d + A' rhs_y); -r_e].
        w = y / s
        rhs_y = (0.1 * mu - s * y) / s + w * r_p
        BW = B + G.T @ (w[:mg, None] * G) + jnp.diag(w[mg:mg + n] + w[mg + n:])
        K = jnp.block([[BW, E.T], [E, jnp.zeros((me, me))]]) + 1e-12 * jnp.eye(n + me)
        sol = jnp.linalg.solve(K, jnp.concatenate([-(r_d + AT_mul(rhs_y)), -r_e]))
        dd, dlam = sol[:n], sol[n:]
        Add = A_mul(dd)
        ds = -r_p - Add
        dy = rhs_y + w * Add
        # Fraction to the boundary: keep s, y > 0.
        alpha = 0.99 * jnp.minimum(max_step(s, ds), max_step(y, dy))
        new = (d + alpha * dd, s + alpha * ds, y + alpha * dy, lam + alpha * dlam)
        # Converged to round-off, the complementarity pairs can underflow (s y -> 0,
        # w = y/s = 0/0) before the fixed iteration count is reached: keep the last
        # finite iterate (seen on the robust problems' few, steep inequality rows).
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in new]))
        return tuple(jnp.where(finite, a, b) for a, b in zip(new, carry))

    start = (jnp.zeros(n), jnp.maximum(b, 1.0), jnp.ones(mi), jnp.zeros(me))
    d, s, y, lam = jax.lax.fori_loop(0, iterations, body, start)
    return d, lam, y


def _flat_evaluation(prob: TrajectoryOptimisation, z):
    f, c, g, info = prob.evaluate(z)
    F = jnp.concatenate([f[None], c, g])
    return F, (F, info)


def _sqp_split(prob, F):
    me = prob.num_equalities
    return F[0], F[1:1 + me], F[1 + me:]


def sqp_init_state(prob: TrajectoryOptimisation, options: SolverOptions, z0: Array | None = None) -> SQPState:
    z = prob.initial_z() if z0 is None else jnp.asarray(z0, float)
    F = jax.eval_shape(lambda z: _flat_evaluation(prob, z)[0], z)
    n, m = z.shape[0], F.shape[0]
    me = prob.num_equalities
    state = SQPState(
        z=z, hessian=jnp.eye(n), lam=jnp.zeros(me), nu=jnp.zeros(m - 1 - me), rho=jnp.asarray(1.0, float),
        prev_z=z, prev_grad_lagrangian=jnp.zeros((m, n)), prev_valid=jnp.asarray(False),
        iteration=jnp.asarray(0), best_z=z, best_objective=jnp.asarray(jnp.inf, float),
        best_violation=jnp.asarray(jnp.inf, float), status=jnp.asarray(0),
        record=jnp.full(len(history_columns(prob)), jnp.nan, dtype=float),
        last_objective=jnp.asarray(jnp.inf, float), quiet=jnp.asarray(0),
    )
    # Every leaf has the dtype and weak type of step's output, so the jitted step
    # compiles once (a weakly typed leaf in the first state made the second call
    # compile the whole step again).
    return _strong(state)


def _strong(state):
    """``state`` with every array strongly typed (an explicit dtype drops the weak type)."""
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype) if isinstance(x, jax.Array) else x, state)


def sqp_step(prob: TrajectoryOptimisation, options: SolverOptions, st: SQPState) -> SQPState:
    """One SQP iteration (Nocedal & Wright Algorithm 18.3): forward-mode Jacobian of the
    objective and every constraint, damped-BFGS update of the Lagrangian's Hessian
    (Powell), the QP subproblem in a box ``|d| <= trust`` solved by interior point, then
    a backtracking line search on the l1 merit function."""
    tol = options.constraint_tolerance
    # Fixed step: forward mode, one batched JVP of the flight per unknown (measured
    # cheaper to compile and to run than reverse mode here, even with terminal
    # constraints only). Adaptive: reverse mode (diffrax's checkpointed adjoint).
    if not isinstance(prob, TrajectoryOptimisation):
        # Another problem with the same interface (edla_jax.robust): its own Jacobian.
        F, jac, info = prob.rows_and_jacobian(st.z)
    elif prob.transcription == "fixed_step" and _time_schedules(prob.base):
        F, jac, info = fixed_step_jacobian(prob, st.z)
    else:
        jacobian = jax.jacfwd if prob.transcription == "fixed_step" else jax.jacrev
        jac, (F, info) = jacobian(lambda z: _flat_evaluation(prob, z), has_aux=True)(st.z)
    f, c, g = _sqp_split(prob, F)
    gf, J, G = _sqp_split(prob, jac)
    finite = jnp.all(jnp.isfinite(F)) & jnp.all(jnp.isfinite(jac)) & info["ok"]
    jac = jnp.where(finite, jac, 0.0)
    F = jnp.where(finite, F, 0.0)
    f, c, g = _sqp_split(prob, F)
    gf, J, G = _sqp_split(prob, jac)
    n = st.z.shape[0]

    # Damped BFGS with the latest multipliers: y = grad L(z) - grad L(z_prev).
    mult = jnp.concatenate([jnp.ones(1), st.lam, st.nu])
    y = (jac - st.prev_grad_lagrangian).T @ mult
    sk = st.z - st.prev_z
    B = st.hessian
    sy = jnp.dot(sk, y)
    Bs = B @ sk
    sBs = jnp.dot(sk, Bs)
    theta = jnp.where(sy >= 0.2 * sBs, 1.0, 0.8 * sBs / jnp.where(sBs - sy != 0, sBs - sy, 1.0))
    r = theta * y + (1.0 - theta) * Bs
    sr = jnp.dot(sk, r)
    update = st.prev_valid & (sBs > 1e-16) & (sr > 1e-16)
    B_new = B - jnp.outer(Bs, Bs) / jnp.where(update, sBs, 1.0) + jnp.outer(r, r) / jnp.where(update, sr, 1.0)
    B = jnp.where(update & jnp.all(jnp.isfinite(B_new)), B_new, B)

    viol = prob.violations(c, g)
    worst = jnp.max(viol) if viol.shape[0] else jnp.zeros(())
    grad_lagr = gf + J.T @ st.lam + G.T @ st.nu
    kkt = jnp.max(jnp.abs(grad_lagr))

    trust = options.trust_radius
    # The step box |d| <= trust, within the node bounds (bounds = "clip": the iterate
    # stays inside them, so the flown controls are never clipped).
    z_lo, z_hi = prob.z_bounds()
    box_lo = jnp.minimum(jnp.maximum(-trust, z_lo - st.z), 0.0)
    box_hi = jnp.maximum(jnp.minimum(trust, z_hi - st.z), 0.0)
    d, lam_qp, y_qp = _qp_interior_point(B, gf, J, -c, G, -g, box_lo, box_hi)
    nu_qp = y_qp[:g.shape[0]]
    # Augmented-Lagrangian merit (Schittkowski's NLPQL; Nocedal & Wright eq. 18.51) with
    # the QP's multipliers: smooth, so the curvature of the terminal constraints does not
    # reject unit steps as the l1 merit does (the Maratos effect). rho is raised until d
    # descends: slope = a - rho |c|^2 <= -dBd/2.
    dBd = jnp.dot(d, B @ d)
    a = jnp.dot(gf, d) + jnp.dot(lam_qp, J @ d) + jnp.dot(jnp.maximum(0.0, nu_qp + st.rho * g), G @ d)
    cc = jnp.dot(c, c)
    need = jnp.where(cc > 1e-30, (a + 0.5 * dBd) / jnp.where(cc > 1e-30, cc, 1.0), 0.0)
    # A failed QP (non-finite d) must not poison the weight for the rest of the run.
    qp_ok = jnp.all(jnp.isfinite(d)) & jnp.all(jnp.isfinite(lam_qp)) & jnp.all(jnp.isfinite(nu_qp))
    need = jnp.where(qp_ok & jnp.isfinite(need), need, 0.0)
    rho = jnp.maximum(st.rho, jnp.minimum(2.0 * need, 1e12))

    def _merit_at(f_, c_, g_):
        return (f_ + jnp.dot(lam_qp, c_) + 0.5 * rho * jnp.dot(c_, c_)
                + jnp.sum(jnp.maximum(0.0, nu_qp + rho * g_) ** 2 - nu_qp ** 2) / (2.0 * rho))

    phi0 = _merit_at(f, c, g)
    slope = jnp.dot(gf + J.T @ (lam_qp + rho * c) + G.T @ jnp.maximum(0.0, nu_qp + rho * g), d)

    def accept(phi, alpha):
        return phi <= phi0 + 1e-4 * alpha * jnp.minimum(slope, 0.0)

    # Second-order correction (Nocedal & Wright §18.3): when the full step is rejected
    # (the Maratos effect of curved terminal constraints), add the least-norm step back
    # onto the linearised equalities and active inequalities evaluated at z + d.
    active = (g + G @ d) >= -1e-8

    def soc_direction(F1):
        # The least-norm d_soc with R d_soc = -res (R: the equality rows and the active
        # inequality rows), regularised: d_soc = -(R'R + eps I)^-1 R' res, which equals
        # -R'(RR' + eps I)^-1 res but needs a factorisation of the unknowns' size (n)
        # rather than of the rows' (the heat-limited case has 400 path rows: a 400 x 400
        # solve took ~150 ms on this CPU, the n x n Cholesky 0.1 ms).
        _, c1, g1 = _sqp_split(prob, F1)
        Ga = jnp.where(active[:, None], G, 0.0)
        res_c = jnp.where(jnp.isfinite(c1), c1, 0.0)
        res_g = jnp.where(active & jnp.isfinite(g1), g1, 0.0)
        M = J.T @ J + Ga.T @ Ga
        eps = 1e-10 * jnp.maximum(jnp.max(jnp.diag(M)), 1e-300)
        chol = jax.scipy.linalg.cho_factor(M + eps * jnp.eye(n))
        d_soc = -jax.scipy.linalg.cho_solve(chol, J.T @ res_c + Ga.T @ res_g)
        return jnp.where(jnp.all(jnp.isfinite(d_soc)) & (jnp.max(jnp.abs(d_soc)) <= jnp.max(jnp.abs(d))), d_soc, 0.0)

    # One loop, one flight per pass (one copy of the flight in the compiled step):
    # phase 0 tries the full step z + d; when it is rejected, phase 1 tries the
    # corrected step z + d + d_soc; then phase 2 halves alpha (at most 20 halvings).
    def ls_body(carry):
        phase, alpha, k, d_soc, _, _ = carry
        trial_step = jnp.where(phase == 1, jnp.clip(d + d_soc, box_lo, box_hi), alpha * d)
        Ft, (_, it) = _flat_evaluation(prob, st.z + trial_step)
        ft, ct, gt = _sqp_split(prob, Ft)
        phi_t = _merit_at(ft, ct, gt)
        phi_t = jnp.where(it["ok"] & jnp.isfinite(phi_t), phi_t, jnp.inf)
        ok_t = accept(phi_t, jnp.where(phase == 1, 1.0, alpha))
        d_soc = jax.lax.cond((phase == 0) & jnp.logical_not(ok_t), soc_direction, lambda _: d_soc, Ft)
        has_soc = jnp.any(d_soc != 0.0)
        k = jnp.where(phase == 2, k + 1, k)
        done = ok_t | (k >= 20)
        next_phase = jnp.where((phase == 0) & has_soc, 1, 2)
        next_alpha = jnp.where((phase == 0) & has_soc, 1.0, 0.5 * jnp.where(phase == 2, alpha, 1.0))
        flags = jnp.stack([ok_t, done])  # (accepted, finished)
        return jnp.where(done, phase, next_phase), jnp.where(done, alpha, next_alpha), k, d_soc, flags, phi_t

    init = (jnp.asarray(0), jnp.asarray(1.0, float), jnp.asarray(0), jnp.zeros_like(d), jnp.zeros(2, bool),
            jnp.asarray(jnp.inf, float))
    phase, alpha, k, d_soc, flags, phi = jax.lax.while_loop(lambda cr: jnp.logical_not(cr[4][1]), ls_body, init)
    soc_ok = (phase == 1) & flags[0]
    accepted = flags[0] & qp_ok
    d = jnp.where(soc_ok, jnp.clip(d + d_soc, box_lo, box_hi), d)
    alpha = jnp.where(soc_ok, 1.0, alpha)
    step_norm = jnp.max(jnp.abs(d))

    feasible, best_feasible = worst <= tol, st.best_violation <= tol
    better = finite & jnp.where(
        feasible, jnp.logical_not(best_feasible) | (f < st.best_objective),
        jnp.logical_not(best_feasible) & (worst < st.best_violation),
    )
    small_change = jnp.abs(f - st.last_objective) <= options.objective_tolerance * (1.0 + jnp.abs(f))
    # Only accepted steps count: a rejected step leaves f unchanged without progress.
    quiet = jnp.where(small_change & feasible & st.prev_valid, st.quiet + 1, 0)
    converged = feasible & ((jnp.max(jnp.abs(gf + J.T @ lam_qp + G.T @ nu_qp)) <= options.gradient_tolerance)
                            | (step_norm <= 1e-10) | (quiet >= 3))
    record = jnp.concatenate([
        jnp.stack([st.iteration.astype(float), k.astype(float), f, phi0, rho, worst, kkt]), viol,
    ])
    z_new = jnp.where(accepted, st.z + alpha * d, st.z)
    status = jnp.where(converged, 1, 0)
    status = jnp.where(finite, status, 3)
    new = SQPState(
        z=jnp.where(status == 0, z_new, st.z),
        # A failed line search restarts the curvature model from the identity.
        hessian=jnp.where(accepted, B, jnp.eye(n)),
        lam=jnp.where(qp_ok, lam_qp, st.lam), nu=jnp.where(qp_ok, nu_qp, st.nu), rho=rho,
        prev_z=st.z, prev_grad_lagrangian=jac,
        prev_valid=accepted, iteration=st.iteration + 1,
        best_z=jnp.where(better, st.z, st.best_z), best_objective=jnp.where(better, f, st.best_objective),
        best_violation=jnp.where(better, worst, st.best_violation), status=status, record=record,
        last_objective=f, quiet=quiet,
    )
    return jax.tree.map(lambda old, upd: jnp.where(st.status != 0, old, upd), st, new)
