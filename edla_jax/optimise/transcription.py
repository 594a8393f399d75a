"""Single-shooting transcriptions of an entry flight for the optimiser.

* fixed step (:func:`fixed_step_outcome`): classical RK4 (:data:`edla_jax.simulation.RK4`)
  with a fixed number of steps over ``[0, t_f]`` in normalised time ``t/t_f``; a time
  schedule is evaluated once at the stage times, outside the loop, and the loop takes one
  RK4 stage per pass, so its body is one copy of the equations of motion (a quarter of the
  program a four-stage body compiles to: compile time dominates a short optimisation);
* its exact Jacobian by discrete forward sensitivities (:func:`fixed_step_jacobian`);
* adaptive (:func:`adaptive_outcome`): :func:`edla_jax.simulation.simulate`, ending on the
  problem's termination events.

Both return a :class:`TranscribedFlight`, the optimiser's member of the outcome family.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from ..dynamics import DYNAMICS_MODELS, STATE_SIZE
from ..simulation import (
    AbstractOutcome,
    EntryProblem,
    TrajectoryStatus,
    flight_condition,
    outcome_fields,
    peak_fields,
    require_simple_environment,
    rk4_step,
    simulate,
    stage_coefficients,
    vector_field,
)
from .solvers import Evaluation

__all__ = [
    "PATH_ROWS",
    "TranscribedFlight",
    "adaptive_outcome",
    "extended_field",
    "fixed_step_jacobian",
    "fixed_step_outcome",
    "time_schedules",
]

_STAGES = stage_coefficients()


class TranscribedFlight(AbstractOutcome):
    """A flight as the optimiser's rows read it: the outcome of
    :class:`~edla_jax.simulation.AbstractOutcome` and the path quantities at the
    transcription points (SI).

    Attributes:
        t_s: (P,) the transcription points' times, s.
        heat_rate_W_m2, load_factor_g, dynamic_pressure_Pa: (P,) at those points.
        valid: (P,) the points flown.
        ok: the flight did not fail (finite, within its step budget).
    """

    t_final_s: Array
    final_state: Array
    status: Array
    num_steps: Array
    heat_load_J_m2: Array
    peak_heat_rate_W_m2: Array
    peak_heat_rate_time_s: Array
    peak_load_factor_g: Array
    peak_load_factor_time_s: Array
    peak_dynamic_pressure_Pa: Array
    peak_dynamic_pressure_time_s: Array
    t_s: Array
    heat_rate_W_m2: Array
    load_factor_g: Array
    dynamic_pressure_Pa: Array
    valid: Array
    ok: Array

    @classmethod
    def from_path(cls, t_final_s, final_state, t_s, heat_rate, load_factor, dynamic_pressure, valid, ok,
                  num_steps: int) -> TranscribedFlight:
        """The flight of a fixed-step transcription: its peaks are the largest values at
        the transcription points (where the path constraints are imposed)."""
        peaks, times = [], []
        for values in (heat_rate, load_factor, dynamic_pressure):
            masked = jnp.where(valid, values, -jnp.inf)
            k = jnp.argmax(masked)
            peaks.append(masked[k])
            times.append(jax.lax.stop_gradient(t_s[k]))
        status = jnp.where(ok, TrajectoryStatus.max_time, TrajectoryStatus.non_finite).astype(jnp.int32)
        return cls(
            t_final_s=t_final_s, final_state=final_state, status=status, num_steps=jnp.asarray(num_steps),
            heat_load_J_m2=final_state[STATE_SIZE],
            **peak_fields(peaks, times),
            t_s=t_s, heat_rate_W_m2=heat_rate, load_factor_g=load_factor, dynamic_pressure_Pa=dynamic_pressure,
            valid=valid, ok=ok,
        )


class _FlownControls(eqx.Module):
    """Control values already evaluated (rad): what :func:`flight_condition` calls with
    ``(t, state, planet)`` inside one RK4 stage of the fixed-step flight."""

    alpha_rad: Array
    bank_rad: Array

    def __call__(self, t_s, state, planet):
        return self.alpha_rad, self.bank_rad


def time_schedules(problem: EntryProblem) -> bool:
    """Whether both control schedules are in time (then the fixed-step flight evaluates
    them once, outside its loop)."""
    return problem.controls.alpha.independent == "time" and problem.controls.bank.independent == "time"


def _stage_controls(problem: EntryProblem, t_final_s: Array, steps: int) -> tuple[Array, Array]:
    """(alpha, bank) in rad at the RK4 stage times ``j dt/2``, ``j = 0 .. 2 steps``, of
    time schedules: evaluated once, vectorised, outside the integration loop."""
    t = jnp.arange(2 * steps + 1, dtype=float) * (0.5 * t_final_s / steps)
    return jax.vmap(problem.controls.alpha)(t), jax.vmap(problem.controls.bank)(t)


N_FIELD = STATE_SIZE + 1  # the 7 states and the heat load


def extended_field(problem: EntryProblem, y: Array, a: Array, b: Array) -> Array:
    """``[dy/dt (8), load factor (g), dynamic pressure (Pa)]`` at state ``y`` flown with
    alpha ``a`` and bank ``b`` (rad): :func:`edla_jax.simulation.vector_field` (whose last
    entry, the heat load's rate, is the heat rate) and the path quantities from the same
    :func:`flight_condition`, so one program and its Jacobian serve both."""
    state = y[:STATE_SIZE]
    force, cond = flight_condition(0.0, state, problem.vehicle, _FlownControls(a, b), problem.atmosphere,
                                   problem.planet)
    d_state = DYNAMICS_MODELS[problem.settings.dynamics](state, force, problem.planet)
    return jnp.concatenate([d_state, jnp.stack([cond.heat_rate_W_m2, cond.load_factor_g, cond.dynamic_pressure_Pa])])


PATH_ROWS = slice(STATE_SIZE, STATE_SIZE + 3)  # heat rate, load factor, dynamic pressure in extended_field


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

    # One RK4 stage per pass (the loop body holds one copy of the equations of motion):
    # stage i of a step reads the state y + c_i dt k_{i-1} (the tableau's sub-diagonal),
    # adds w_i k_i (its weights' numerators) to the step's sum, and the last stage
    # advances y by dt / (the weights' denominator) times the sum.
    def stage(carry, x):
        y, acc, k_prev = carry
        a, b, c, w, last = x
        y_in = y + c * dt * k_prev
        out = extended_field(problem, y_in, a, b)
        k = out[:N_FIELD]
        acc = acc + w * k
        y_out = jnp.where(last, y + dt / _STAGES.weight_denominator * acc, y)
        return (y_out, jnp.where(last, 0.0, acc), k), (y_in, k, y_out, out[PATH_ROWS])

    # A last pass at the final state (c = w = 0) gives its path quantities: those of
    # every state y_k are read off the first stage of step k, from the same program.
    stage_a, stage_b = _per_stage_and_end(alpha), _per_stage_and_end(bank)
    c = jnp.concatenate([jnp.tile(jnp.asarray(_STAGES.input_fraction), steps), jnp.zeros(1)])
    w = jnp.concatenate([jnp.tile(jnp.asarray(_STAGES.weight_numerator), steps), jnp.zeros(1)])
    last = jnp.concatenate([jnp.tile(jnp.asarray([False, False, False, True]), steps), jnp.zeros(1, bool)])
    zero = jnp.zeros_like(y0)
    _, (y_in, k, y_out, paths) = jax.lax.scan(stage, (y0, zero, zero), (stage_a, stage_b, c, w, last))
    ny = y0.shape[0]
    ys = jnp.concatenate([y0[None, :], y_out[3:-1:4]])
    path_at_states = paths[0::4]  # stages 0, 4, ..., 4N: the first stage of each step, then y_N
    return ys, y_in[:-1].reshape(steps, 4, ny), k[:-1].reshape(steps, 4, ny), path_at_states


def fixed_step_outcome(problem: EntryProblem, t_final_s: Array, steps: int) -> TranscribedFlight:
    """Fly ``problem`` over ``[0, t_final_s]`` by ``steps`` classical RK4 steps (global
    error O(dt^4); the integrated heat load rides along as a state).

    Time schedules are evaluated once at the 2 steps + 1 stage times, outside the loop
    (the loop body is then the equations of motion only: smaller to compile, cheaper to
    differentiate); energy or speed schedules are evaluated at each stage's state."""
    require_simple_environment(problem, "the optimiser's transcription")
    ts = jnp.arange(steps + 1, dtype=float) * (t_final_s / steps)
    if time_schedules(problem):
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
    return TranscribedFlight.from_path(t_final_s, ys[-1], ts, heat, load, qdyn, jnp.ones(steps + 1, dtype=bool), ok,
                                       num_steps=steps)


def _state_scheduled_flight(problem: EntryProblem, t_final_s: Array, steps: int) -> Array:
    """RK4 with the schedules evaluated at each stage (energy or speed schedules)."""
    dt = t_final_s / steps
    y0 = jnp.concatenate([problem.initial_state, jnp.zeros(1)])

    def rk4(y, k):
        y_next = rk4_step(lambda t, yy: vector_field(t, yy, problem), k * dt, y, dt)
        return y_next, y_next

    _, ys = jax.lax.scan(rk4, y0, jnp.arange(steps, dtype=float))
    return jnp.concatenate([y0[None, :], ys])


def _field_jacobians(problem: EntryProblem, points: Array, a: Array, b: Array) -> tuple[Array, Array]:
    """Jacobians of :func:`extended_field` with respect to the state (P, 10, 8) and to
    (alpha, bank) (P, 10, 2) at P points at once (one vectorised program, no loop)."""
    def f(y, u):
        return extended_field(problem, y, u[0], u[1])

    return jax.vmap(jax.jacfwd(f, argnums=(0, 1)))(points, jnp.stack([a, b], axis=1))


def _rk4_step_jacobians(dt, Jy, Ju, stage_k):
    """Jacobians of every RK4 step map ``y_{k+1} = Phi(y_k, u_k, dt)`` with respect to
    ``y_k`` (steps, 8, 8) and to ``(a0, a1, a2, b0, b1, b2, dt)`` (steps, 8, 7), where a, b
    are alpha and bank at the step's start, middle and end, from the vector field's
    Jacobians ``Jy`` (4 steps, 8, 8) and ``Ju`` (4 steps, 8, 2) at the stage points
    (:func:`_field_jacobians`). The step's Jacobian follows by the chain rule through the
    stages of the tableau (stage i at ``Y_i = y + c_i dt k_{i-1}``, weights ``w_i / W``):
    dk_1 = J_1 dy + G_1 du_1, dY_i = dy + c_i dt dk_{i-1} + c_i k_{i-1} d(dt), ...,
    dy' = dy + dt/W sum_i w_i dk_i + (sum_i w_i k_i)/W d(dt). The stage times must lie on the
    half-step grid (RK4's c = 0, 1/2, 1/2, 1), where the controls are given."""
    n_steps, ny = stage_k.shape[0], stage_k.shape[2]
    Jy = Jy.reshape(n_steps, 4, ny, ny)
    Ju = Ju.reshape(n_steps, 4, ny, 2)
    m = ny + 7  # columns: y (8), a0 a1 a2 b0 b1 b2 (6), dt (1)
    eye = jnp.eye(m)
    dy = jnp.broadcast_to(eye[:ny], (n_steps, ny, m))
    e_dt = eye[m - 1][None, None, :]
    # Stage i reads the alpha/bank columns of its time on the half-step grid (start,
    # middle or end of the step: 0, 1, 2).
    half_steps = [int(round(2.0 * c)) for c in _STAGES.input_fraction]
    sel = [(ny + h, ny + 3 + h) for h in half_steps]
    dtv = jnp.reshape(dt, ())

    def dk(i, dY):
        du = jnp.stack([eye[sel[i][0]], eye[sel[i][1]]])  # (2, m)
        return jnp.einsum("nij,njm->nim", Jy[:, i], dY) + jnp.einsum("nij,jm->nim", Ju[:, i], du)

    k = stage_k
    c, w, den = _STAGES.input_fraction, _STAGES.weight_numerator, _STAGES.weight_denominator
    dks = [dk(0, dy)]
    for i in range(1, len(c)):
        dks.append(dk(i, dy + c[i] * dtv * dks[i - 1] + c[i] * k[:, i - 1, :, None] * e_dt))
    incr = sum(w[i] * k[:, i] for i in range(len(c))) / den
    d_next = dy + dtv / den * sum(w[i] * dks[i] for i in range(len(c))) + incr[:, :, None] * e_dt
    return d_next[:, :, :ny], d_next[:, :, ny:]


def fixed_step_jacobian(prob, z: Array) -> tuple[Array, Array, Evaluation]:
    """Rows ``F = [f, c, g]`` of ``prob.evaluate(z)`` (a
    :class:`~edla_jax.optimise.TrajectoryOptimisation`) and their Jacobian ``dF/dz``
    for the fixed-step transcription with time schedules, by discrete forward
    sensitivities (the exact derivative of the RK4 recursion, as forward-mode AD would
    give, but structured):

    * the controls at the stage times and t_f as functions of z: one small Jacobian;
    * the vector field's Jacobian at every stage point, all at once, composed into each
      step's Jacobians ``A_k = dy_{k+1}/dy_k``, ``B_k = dy_{k+1}/du_k``
      (:func:`_rk4_step_jacobians`);
    * the sensitivities ``S_{k+1} = A_k S_k + B_k du_k/dz`` (one scan of small matrix
      products), the path quantities' by their pointwise Jacobians;
    * the rows by one forward-mode product through ``prob.evaluate_outcome``.

    Only the plain RK4 scan and small matrix recursions run in a loop, so it compiles in
    a fraction of the time of ``jacfwd`` through the flight and runs several times
    faster (``experiments/bench_optimise.py`` compares them)."""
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
        out = TranscribedFlight.from_path(tf, fs, tt, p[:, 0], p[:, 1], p[:, 2], valid, ok, num_steps=steps)
        ev = prob.evaluate_outcome(zz, out)
        return ev.rows(), ev

    primals = (z, t_final, ys[-1], ts, paths)
    F, evaluation = rows(*primals)

    def column(e, dtf_i, dfs_i, dts_i, dp_i):
        return jax.jvp(lambda *a: rows(*a)[0], primals, (e, dtf_i, dfs_i, dts_i, dp_i))[1]

    jac = jax.vmap(column, out_axes=1)(jnp.eye(n), d_tf, S[-1].T, d_ts.T, jnp.moveaxis(d_paths, 2, 0))
    return F, jac, evaluation


def adaptive_outcome(problem: EntryProblem) -> TranscribedFlight:
    """Fly ``problem`` with :func:`edla_jax.simulation.simulate` (ends on its events)."""
    tr = simulate(problem)
    bad = jnp.isin(tr.status, jnp.asarray([int(s) for s in TrajectoryStatus.failures()], dtype=tr.status.dtype))
    c = tr.condition
    return TranscribedFlight(
        **outcome_fields(tr),
        t_s=tr.t_s, heat_rate_W_m2=c.heat_rate_W_m2, load_factor_g=c.load_factor_g,
        dynamic_pressure_Pa=c.dynamic_pressure_Pa, valid=tr.valid,
        ok=jnp.logical_not(bad) & jnp.all(jnp.isfinite(tr.final_state)),
    )


