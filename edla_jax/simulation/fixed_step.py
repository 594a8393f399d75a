"""Fixed-step RK4 integration of the same dynamics, for large batches (DESIGN.md, simulation layer).

The adaptive diffrax path (:func:`edla_jax.simulation.simulate`) is the reference: it
controls its error and saves a uniform grid. For a Monte Carlo of 10^5 trajectories the
grid and the step control cost more than the physics, so this integrator does only what
a dispersion needs, with the same vector field (:func:`edla_jax.simulation.flight_condition`
and :data:`edla_jax.dynamics.DYNAMICS_MODELS`) and the same events:

* classical RK4 (:data:`edla_jax.simulation.RK4`) with a constant step ``dt`` (the last
  step lands on ``max_time_s``), the state carried as a tuple of scalars: for the
  ``rotating``, ``nonrotating`` and ``free_flight`` models by default the planet-fixed
  Cartesian state of :mod:`edla_jax.dynamics.cartesian` ``[x, y, z, w_x, w_y, w_z, m, Q,
  lon]`` (no sines and cosines of the state: fewer operations per step than the spherical
  state), otherwise (or with ``state_form="spherical"``) ``[h, lon, lat, v, gamma, psi,
  m, Q]`` (Q the heat load); the result is given in the spherical state either way;
* a ``lax.while_loop`` that stops when the trajectory has ended (vmapped, it runs until
  the last trajectory of the batch has ended, the ended ones frozen);
* the events of :func:`edla_jax.simulation.simulate` (altitude, speed, skip-out,
  non-finite, max time), located inside the step where the event function changes sign by Newton
  iterations on the cubic Hermite interpolant of the step (the states and rates at
  both ends), so the final state is the state at the event to the order of the RK4
  step's own error, not the next step point;
* peak heat rate, load factor and dynamic pressure as running maxima over the step
  points, refined by the vertex of the parabola through the largest value and its two
  neighbours (error O(dt^3) of the peak's curvature scale instead of O(dt^2)), with the
  vertex's time;
* the altitude at the first downward crossing of given speed levels (for the
  altitude–speed envelope of a dispersion: the speed falls monotonically through an
  entry, the altitude does not), linearly interpolated in the step.

Accuracy: RK4's global error is O(dt^4); for Apollo 10 (rotating Earth, USSA 1976,
bank schedule) ``dt = 1 s`` lands within a few metres of the tight-tolerance diffrax
solution (``experiments/bench_dispersion.py`` measures it). Forward-mode derivatives go
through the ``while_loop``; reverse mode needs :func:`edla_jax.simulation.simulate`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from ..dynamics import (
    CARTESIAN_MODELS,
    DYNAMICS_MODELS,
    MASS,
    PSI,
    Q_INDEX,
    STATE_SIZE,
    H,
    V,
    altitude_speed,
    cartesian_vector_field,
    from_spherical,
    heading_rad,
    pseudo_spherical,
    to_spherical,
)
from ..models import is_traced
from .forces import flight_condition
from .jit_entry import jit_when_concrete
from .outcome import FlightOutcome, peak_fields
from .problem import EntryProblem, check_initial_state, require_simple_environment
from .rk4 import rk4_step_with_rate
from .status import TrajectoryStatus

__all__ = ["STATE_FORMS", "simulate_fixed_step", "simulate_fixed_step_lanes"]

STATE_FORMS = ("auto", "spherical", "cartesian")


def _form(problem: EntryProblem, state_form: str) -> str:
    """The state the integrator carries: ``"cartesian"`` or ``"spherical"`` (static)."""
    if state_form not in STATE_FORMS:
        raise ValueError(f"state_form must be one of {STATE_FORMS}, got {state_form!r}")
    allowed = problem.settings.dynamics in CARTESIAN_MODELS
    if state_form == "cartesian" and not allowed:
        raise ValueError(f"state_form 'cartesian' covers the models {CARTESIAN_MODELS}, not {problem.settings.dynamics!r}")
    # The air-relative velocity needs the flight-path angle and heading, which the
    # Cartesian form does not carry: a wind is flown in the spherical form.
    if state_form == "cartesian" and problem.wind is not None:
        raise ValueError("state_form 'cartesian' flies still air: a wind is flown with state_form 'spherical' (or 'auto')")
    if state_form == "auto":
        return "cartesian" if allowed and problem.wind is None else "spherical"
    return state_form


def _altitude_speed(y, p: EntryProblem, form: str):
    if form == "cartesian":
        return altitude_speed(y, p.planet)
    return y[H], y[V]


def _rhs(t, y, p: EntryProblem, form: str):
    """d(state, Q)/dt and the (heat rate, load factor, dynamic pressure) at (t, y)."""
    if form == "cartesian":
        h, v = altitude_speed(y, p.planet)
        force, c = flight_condition(t, pseudo_spherical(h, v, y[MASS]), p.vehicle, p.controls, p.atmosphere, p.planet)
        d = cartesian_vector_field(y, h, v, force, p.planet, p.settings.dynamics)
        d = (*(d[i] for i in range(Q_INDEX)), c.heat_rate_W_m2, *(d[i] for i in range(Q_INDEX, d.shape[0])))
    else:
        state = jnp.stack(y[:STATE_SIZE])
        force, c = flight_condition(t, state, p.vehicle, p.controls, p.atmosphere, p.planet, p.wind)
        d = DYNAMICS_MODELS[p.settings.dynamics](state, force, p.planet)
        d = (*(d[i] for i in range(STATE_SIZE)), c.heat_rate_W_m2)
    loads = jnp.stack([c.heat_rate_W_m2, c.load_factor_g, c.dynamic_pressure_Pa])
    return d, loads


def _combine(coefficients, states):
    """sum_j c_j states_j, component by component (states are tuples of scalars)."""
    return tuple(sum(c * x[i] for c, x in zip(coefficients, states)) for i in range(len(states[0])))


def _select(condition, a, b):
    return tuple(jnp.where(condition, x, y) for x, y in zip(a, b))


def _event_values(y, p: EntryProblem, form: str):
    """Event functions (altitude, speed, skip): each crosses zero in its direction."""
    term = p.termination
    h, v = _altitude_speed(y, p, form)
    return jnp.stack([h - term.altitude_m, v - term.speed_mps, term.skip_altitude_m - h])


def _setup(problem: EntryProblem, dt_s: float, envelope_speeds_mps):
    max_time = problem.termination.max_time_s
    if is_traced(dt_s):
        # A step traced as an argument (one program for every step: the step selection's
        # candidates): the same arithmetic, done in the program.
        n_steps = jnp.maximum(jnp.ceil(max_time / dt_s - 1e-9), 1.0)
        dt = max_time / n_steps
        n_steps = n_steps.astype(int)
    else:
        n_steps = max(math.ceil(max_time / dt_s - 1e-9), 1)
        dt = max_time / n_steps
    levels = jnp.zeros((0,), dtype=float) if envelope_speeds_mps is None else jnp.asarray(envelope_speeds_mps, dtype=float)
    return n_steps, dt, levels


def _start(problem: EntryProblem, levels: Array, form: str):
    """Initial (y, f, peak tracker, envelope) of a trajectory."""
    q0 = jnp.zeros((), dtype=float)
    if form == "cartesian":
        y0 = from_spherical(problem.initial_state, q0, problem.planet)
    else:
        y0 = jnp.concatenate([problem.initial_state, q0[None]])
    # The state is carried as a tuple of scalars, not one array: vmapped, each component
    # is then a contiguous (batch,) array and XLA's CPU loops over it vectorise; a
    # (batch, 9) array's concatenated rows do not vectorise as well.
    y0 = tuple(y0[i] for i in range(y0.shape[0]))
    f0, loads0 = _rhs(0.0, y0, problem, form)
    peak0 = (loads0, jnp.full((3,), jnp.nan), jnp.full((3,), jnp.nan), loads0, jnp.zeros((3,), dtype=int))
    # "env": the envelope altitudes and the heading of the last step point (the branch
    # of the Cartesian state's heading, see edla_jax.dynamics.cartesian.heading_rad).
    return y0, f0, peak0, (jnp.full(levels.shape, jnp.nan), problem.initial_state[PSI])


def _flying(k, code, n_steps: int):
    """The trajectory has not ended: no event yet and time left."""
    return (code < 0) & (k < n_steps)


def _step(problem: EntryProblem, dt: float, levels: Array, form: str, k, y, f, peak, env, frozen=None):
    """One RK4 step from step point k; returns the carry after it, the event code of the
    step (-1: none) and the state and rate at the new step point.

    ``frozen``: for the lane-streamed batch, ``(flying, code, y_next, f_next)`` of the
    carry: a lane that is not flying keeps its whole carry (one select per element, in
    place of a second pass over the carry).
    """
    t = k.astype(float) * dt
    # One copy of the vector field in the loop's program: the stages and the new step
    # point's rate are passes of an inner loop. ``peak[3]`` holds the loads at ``y``.
    y_new, (f_new, loads_new) = rk4_step_with_rate(lambda t_, y_: _rhs(t_, y_, problem, form), t, y, dt, (f, peak[3]))
    finite = jnp.all(jnp.isfinite(jnp.stack(y_new))) & jnp.all(jnp.isfinite(jnp.stack(f_new)))
    g_old, g_new = _event_values(y, problem, form), _event_values(y_new, problem, form)
    crossed = (g_new <= 0.0) & (g_old > 0.0)
    frac = jnp.where(crossed, g_old / jnp.where(crossed, g_old - g_new, 1.0), jnp.inf)
    first = jnp.argmin(frac)
    event_codes = jnp.asarray(
        [TrajectoryStatus.altitude_reached, TrajectoryStatus.speed_reached, TrajectoryStatus.skip_out], dtype=jnp.int32
    )
    new_code = jnp.where(~finite, TrajectoryStatus.non_finite, jnp.where(jnp.any(crossed), event_codes[first], -1)).astype(jnp.int32)
    # `hold`: the step does not advance the carry (it ended on an event, or the lane is
    # frozen); `ended` is what the step itself found.
    ended = new_code >= 0
    hold = ended if frozen is None else ended | ~frozen[0]
    # Running maxima: `peak` holds per quantity the max over the step points, the
    # values before and after it, the last value, and the step index of the max.
    best, before, after, last, k_best = peak
    better = (loads_new > best) & ~hold
    after = jnp.where(better, jnp.nan, jnp.where(jnp.isnan(after) & (k_best == k) & ~hold, loads_new, after))
    before = jnp.where(better, last, before)
    best = jnp.where(better, loads_new, best)
    k_best = jnp.where(better, k + 1, k_best)
    last = jnp.where(hold, last, loads_new)
    # Envelope: first downward crossing of each speed level inside this step (one
    # reciprocal per step rather than a division per level).
    env, heading = env
    (h_old, v_old), (h_new, v_new) = _altitude_speed(y, problem, form), _altitude_speed(y_new, problem, form)
    down = (v_old > levels) & (v_new <= levels) & jnp.isnan(env) & ~hold
    dv = v_old - v_new
    inv_dv = 1.0 / jnp.where(dv != 0.0, dv, 1.0)
    env = jnp.where(down, h_old + ((v_old - levels) * inv_dv) * (h_new - h_old), env)
    if form == "cartesian":
        heading = jnp.where(hold, heading, heading_rad(y_new, heading))
    code_out, y_next, f_next = new_code, y_new, f_new
    if frozen is not None:
        flying, code, y_next_old, f_next_old = frozen
        code_out = jnp.where(flying, new_code, code)
        y_next, f_next = _select(flying, y_new, y_next_old), _select(flying, f_new, f_next_old)
    return (
        jnp.where(hold, k, k + 1),
        _select(hold, y, y_new),
        _select(hold, f, f_new),
        (best, before, after, last, k_best),
        code_out,
        (env, heading),
        y_next,
        f_next,
    )


def _finish(problem: EntryProblem, dt: float, form: str, k, y, f, y_next, f_next, code, peak, env) -> FlightOutcome:
    """The result from the end of the loop: the event located inside its step, the peaks
    refined."""
    env, heading = env
    t = k.astype(float) * dt
    # Locate the event inside the step on the cubic Hermite interpolant through
    # (y, f) and (y_next, f_next): its error, O(dt^4) times the fourth derivative, is of
    # the order of the RK4 step's own, and it costs no further evaluation of the vector
    # field (which keeps the compiled program small). Newton on s = tau/dt from the
    # linear guess.
    is_event = ((code == TrajectoryStatus.altitude_reached) | (code == TrajectoryStatus.speed_reached)
                | (code == TrajectoryStatus.skip_out))
    which = jnp.where(code == TrajectoryStatus.speed_reached, 1, jnp.where(code == TrajectoryStatus.skip_out, 2, 0))

    def hermite(s):
        s2, s3 = s * s, s * s * s
        return _combine(((2 * s3 - 3 * s2 + 1), (s3 - 2 * s2 + s) * dt, (-2 * s3 + 3 * s2), (s3 - s2) * dt), (y, f, y_next, f_next))

    def g_of(s):
        return _event_values(hermite(s), problem, form)[which]

    g0, g1 = g_of(jnp.asarray(0.0)), g_of(jnp.asarray(1.0))
    s0 = jnp.clip(g0 / jnp.where(is_event & (g0 != g1), g0 - g1, 1.0), 0.0, 1.0)

    def newton(_, s):
        g, slope = jax.jvp(g_of, (s,), (jnp.ones_like(s),))
        return jnp.clip(s - g / jnp.where(slope != 0.0, slope, 1.0), 0.0, 1.0)

    s_event = jax.lax.fori_loop(0, 4, newton, s0)
    y_event = hermite(s_event)
    non_finite = code == TrajectoryStatus.non_finite
    y_final = _select(is_event, y_event, _select(non_finite, y_next, y))
    t_final = jnp.where(is_event, t + s_event * dt, jnp.where(non_finite, t + dt, t))
    loads_final = _rhs(t_final, y_final, problem, form)[1]
    if form == "cartesian":
        final_state = to_spherical(y_final, problem.planet, heading)
    else:
        final_state = jnp.stack(y_final)

    best, before, after, _last, k_best = peak
    # Parabola vertex through (before, best, after) at unit spacing: the peak value is
    # best + (after - before)^2 / (8 (2 best - before - after)), at (after - before) /
    # (2 (2 best - before - after)) steps from the best point, when the three bracket a
    # concave maximum; otherwise the step value itself.
    curvature = 2.0 * best - before - after
    interior = jnp.isfinite(before) & jnp.isfinite(after) & (curvature > 0.0)
    safe_curvature = jnp.where(interior, curvature, 1.0)
    refined = best + jnp.where(interior, (after - before) ** 2 / (8.0 * safe_curvature), 0.0)
    offset = jnp.where(interior, (after - before) / (2.0 * safe_curvature), 0.0)
    at_end = loads_final > refined
    peaks = jnp.where(at_end, loads_final, refined)
    times = jax.lax.stop_gradient(jnp.where(at_end, t_final, (k_best.astype(float) + offset) * dt))
    status = TrajectoryStatus.at_end(code, final_state)
    return FlightOutcome(
        t_final_s=t_final,
        final_state=final_state,
        status=status,
        num_steps=k,
        heat_load_J_m2=final_state[STATE_SIZE],
        envelope_altitude_m=env,
        **peak_fields(peaks, times),
    )


def simulate_fixed_step(
    problem: EntryProblem, dt_s: float, envelope_speeds_mps: Array | None = None, state_form: str = "auto"
) -> FlightOutcome:
    """Integrate one trajectory with fixed RK4 steps of about ``dt_s`` seconds until its
    first event (the events and statuses of :func:`edla_jax.simulation.simulate`).

    Args:
        problem: the trajectory (its ``settings.dynamics`` selects the equations of motion;
            rtol/atol/save grid are not used).
        dt_s: step, s; reduced so that a whole number of steps spans max_time_s. A number
            is static (one program per step, the step's arithmetic folded into it); a
            traced step (under the caller's ``jit`` or ``vmap``) is an argument of one
            program for every step.
        envelope_speeds_mps: (L,) speed levels for ``envelope_altitude_m``, m/s.
        state_form: the integrated state (static): ``"auto"`` (Cartesian for the models of
            :data:`edla_jax.dynamics.CARTESIAN_MODELS`, spherical otherwise),
            ``"spherical"`` or ``"cartesian"``. The two forms are the same equations; they
            differ by the RK4 truncation error only.
    """
    check_initial_state(problem.initial_state, "simulate_fixed_step: problem.initial_state")
    require_simple_environment(problem, "simulate_fixed_step", winds=True)
    if not is_traced(dt_s):
        dt_s = float(dt_s)  # static: a concrete array step would otherwise be traced
    return _simulate_fixed_step(problem, dt_s, envelope_speeds_mps, state_form)


@jit_when_concrete
def _simulate_fixed_step(problem: EntryProblem, dt_s: float, envelope_speeds_mps: Array | None,
                         state_form: str) -> FlightOutcome:
    form = _form(problem, state_form)
    n_steps, dt, levels = _setup(problem, dt_s, envelope_speeds_mps)
    y0, f0, peak0, env0 = _start(problem, levels, form)

    # carry: step index, y, f(y), peak tracker, event code (-1 while flying), envelope,
    # and the state and rate just past the event (for locating it inside the step).
    def cond(c):
        return _flying(c[0], c[4], n_steps)

    def body(c):
        k, y, f, peak, _code, env, _, _ = c
        return _step(problem, dt, levels, form, k, y, f, peak, env)

    init = (jnp.asarray(0), y0, f0, peak0, jnp.asarray(-1, dtype=jnp.int32), env0, y0, f0)
    k, y, f, peak, code, env, y_next, f_next = jax.lax.while_loop(cond, body, init)
    return _finish(problem, dt, form, k, y, f, y_next, f_next, code, peak, env)


def simulate_fixed_step_lanes(
    problem_of: Callable[[Any], EntryProblem],
    inputs: Any,
    dt_s: float,
    envelope_speeds_mps: Array | None = None,
    state_form: str = "auto",
    lanes: int = 2048,
    refill_every: int = 8,
) -> FlightOutcome:
    """:func:`simulate_fixed_step` of ``problem_of(x)`` for every ``x`` of the batch
    ``inputs`` (a pytree with a leading axis B), with the batch streamed through a fixed
    number of lanes. Not differentiable: it is the throughput path of a dispersion.

    A vmapped ``while_loop`` runs every trajectory until the longest of the batch has
    ended (an Apollo 10 dispersion: 129 steps on average, up to 200): a third of the
    work is done on trajectories already finished. Here ``lanes`` trajectories fly at a
    time; every ``refill_every`` steps the lanes whose trajectory has ended hand its
    loop state to a per-sample buffer and take the next sample of the batch, so the
    lanes stay busy until the queue is empty. The per-sample arithmetic is that of
    :func:`simulate_fixed_step` (the same step function on the same values), so the
    results are the same whatever the lane count; the event location and the peak
    refinement run once per sample on the buffered states after the loop.

    Args:
        problem_of: ``x -> EntryProblem`` for one element of ``inputs`` (traced under
            ``vmap``; e.g. a dispersion model's ``apply``). Every problem must share the
            structure (dynamics, max time, event thresholds of the first are used for
            the step count).
        inputs: the batch, leading axis B.
        dt_s, envelope_speeds_mps, state_form: as :func:`simulate_fixed_step`.
        lanes: trajectories integrated at once (static; at most B).
        refill_every: steps between refills (static): an ended lane idles up to this many
            steps, and each refill gathers a new sample's start state for every lane.
    """
    batch = jax.tree_util.tree_leaves(inputs)[0].shape[0]
    lanes = max(1, min(int(lanes), batch))
    template = jax.eval_shape(problem_of, jax.tree_util.tree_map(lambda a: a[0], inputs))
    require_simple_environment(template, "simulate_fixed_step_lanes", winds=True)
    form = _form(template, state_form)
    # max_time_s is static, so the step count and step are the same for every problem.
    n_steps, dt, levels = _setup(template, dt_s, envelope_speeds_mps)

    def start(x):
        y0, f0, peak0, env0 = _start(problem_of(x), levels, form)
        return (jnp.asarray(0), y0, f0, peak0, jnp.asarray(-1, dtype=jnp.int32), env0, y0, f0)

    def step(x, c):
        k, y, f, peak, code, env, y_next, f_next = c
        frozen = (_flying(k, code, n_steps), code, y_next, f_next)
        return _step(problem_of(x), dt, levels, form, k, y, f, peak, env, frozen=frozen)

    def flying(c):
        return _flying(c[0], c[4], n_steps)

    def take(tree, idx):
        # Every index is in range by construction; "clip" spares each leaf's gather the
        # wrapping of negative indices and the out-of-range fill.
        return jax.tree_util.tree_map(lambda a: jnp.take(a, idx, axis=0, mode="clip"), tree)

    starts = jax.vmap(start)(inputs)  # every sample's loop state at t = 0, (B, ...)
    lane_ids = jnp.arange(lanes)
    # loop carry: the lanes' inputs and loop states, their sample index (B = none), the
    # next sample to start, and the buffer of finished loop states.
    init = (take(inputs, lane_ids), take(starts, lane_ids), lane_ids, jnp.asarray(lanes), starts)

    def refill(carry):
        x, c, ids, nxt, buf = carry
        done = ~jax.vmap(flying)(c) & (ids < batch)
        slot = jnp.where(done, ids, batch)  # out of range: dropped
        buf = jax.tree_util.tree_map(lambda b, a: b.at[slot].set(a, mode="drop"), buf, c)
        new_ids = jnp.where(done, nxt + jnp.cumsum(done) - 1, ids)
        new_ids = jnp.where(done & (new_ids >= batch), batch, new_ids)
        refresh = done & (new_ids < batch)
        fetch = jnp.minimum(new_ids, batch - 1)
        x = jax.tree_util.tree_map(lambda a, b: jnp.where(_bcast(refresh, a), b, a), x, take(inputs, fetch))
        c = jax.tree_util.tree_map(lambda a, b: jnp.where(_bcast(refresh, a), b, a), c, take(starts, fetch))
        return x, c, new_ids, nxt + jnp.sum(done), buf

    def body(carry):
        # refill_every steps of every lane, then the refill (a nested loop rather than a
        # lax.cond inside one loop: a cond made XLA copy the loop state every step).
        x, c, ids, nxt, buf = carry
        c = jax.lax.fori_loop(0, refill_every, lambda _, c: jax.vmap(step)(x, c), c)
        return refill((x, c, ids, nxt, buf))

    def cond(carry):
        x, c, ids, nxt, buf = carry
        return jnp.any(jax.vmap(flying)(c) & (ids < batch)) | (nxt < batch)

    *_, buf = jax.lax.while_loop(cond, body, init)

    def finish(x, c):
        k, y, f, peak, code, env, y_next, f_next = c
        return _finish(problem_of(x), dt, form, k, y, f, y_next, f_next, code, peak, env)

    return jax.vmap(finish)(inputs, buf)


def _bcast(mask: Array, a: Array) -> Array:
    """``mask`` (lanes,) shaped to broadcast against ``a`` (lanes, ...)."""
    return mask.reshape(mask.shape + (1,) * (a.ndim - 1))
