"""Trajectory simulation: adaptive diffrax integration that ends on events.

One trajectory is integrated with an explicit Runge–Kutta solver (Tsit5) under a PID
step-size controller, with the heat load ``Q = integral of q dt`` carried as an extra
state so that it is exact (not a quadrature of saved points) and differentiable.

Termination (the first reached ends the run):
    * altitude at or below ``Termination.altitude_m``  -> ``altitude_reached``
    * speed at or below ``Termination.speed_mps``       -> ``speed_reached``
    * altitude climbing above ``skip_altitude_m``      -> ``skip_out``
    * a non-finite state                               -> ``non_finite``
    * ``max_time_s`` with none of the above            -> ``max_time``
    * the step budget exhausted                        -> ``solver_failure``

The event time is located by a Newton root find on the solver's dense interpolant of the
last step, so the final state is the state *at* the event, not at the next step. Its
derivative includes the event time's own sensitivity: the root find is differentiated
implicitly (optimistix), ``dt_e/dp = -(dg/dp)/(dg/dt)`` for the event function g, which
freezing the state at the first step past the event would miss.

Errors are values: ``Trajectory.status`` is a :class:`TrajectoryStatus` code per
trajectory; nothing raises inside traced code unless ``throw=True`` asks for it.
"""

from __future__ import annotations

import functools
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from ..dynamics import LAT, STATE_SIZE, H, V
from ..lazy_imports import lazy_import
from .controls import ControlSchedules
from .forces import FlightCondition, flight_condition
from .jit_entry import jit_when_concrete
from .outcome import AbstractOutcome, peak_fields
from .problem import HEAT_LOAD, EntryProblem, check_initial_state, vector_field
from .rk4 import rk4_steps
from .status import TrajectoryStatus

diffrax = lazy_import("diffrax")  # imported when a flight is first traced
optx = lazy_import("optimistix")  # imported when a flight is first traced

__all__ = ["Trajectory", "simulate"]


class Trajectory(AbstractOutcome):
    """A simulated trajectory (SI; the suffix is the unit): the outcome of
    :class:`~edla_jax.simulation.AbstractOutcome` and its time history.

    The ``(N,)`` arrays are on the uniform grid ``t_s = k save_dt_s`` up to ``max_time_s``;
    ``valid`` marks the points flown (before the end). ``final_*`` is the exact state at
    the end (at the event). ``state`` columns are the 7 states of
    :mod:`edla_jax.dynamics` followed by the heat load in J/m^2. The peaks are located
    between the save points; their times carry no gradient (their values do, by the
    envelope theorem).
    """

    t_s: Array
    state: Array
    valid: Array
    condition: FlightCondition
    t_final_s: Array
    final_state: Array
    final_condition: FlightCondition
    status: Array
    num_steps: Array
    heat_load_J_m2: Array
    peak_heat_rate_W_m2: Array
    peak_heat_rate_time_s: Array
    peak_load_factor_g: Array
    peak_load_factor_time_s: Array
    peak_dynamic_pressure_Pa: Array
    peak_dynamic_pressure_time_s: Array


def terminal_event_functions(problem_of) -> tuple[dict, dict]:
    """The event functions that end a flight, and their crossing directions, for
    :class:`diffrax.Event`: the ground and the skip-out (heights above the planet's
    surface), the final speed and a non-finite state. ``problem_of(args)`` is the
    :class:`EntryProblem` whose termination and planet they read from the solve's
    ``args``, so the thresholds stay differentiable."""
    def altitude(y, args):
        return problem_of(args).planet.surface_altitude_m(y[H], y[LAT])

    cond_fns = {
        "altitude": lambda t, y, args, **kw: altitude(y, args) - problem_of(args).termination.altitude_m,
        "speed": lambda t, y, args, **kw: y[V] - problem_of(args).termination.speed_mps,
        "skip": lambda t, y, args, **kw: altitude(y, args) - problem_of(args).termination.skip_altitude_m,
        "non_finite": lambda t, y, args, **kw: jnp.logical_not(jnp.all(jnp.isfinite(y))),
    }
    directions = {"altitude": False, "speed": False, "skip": True, "non_finite": None}
    return cond_fns, directions


def event_root_finder():
    """The root finder that locates a terminal event inside its step, for every adaptive
    integration: Newton's method to 1e-12, so that the event time (and its derivative, by
    the implicit function theorem) is that of the dense solution's crossing, not of a
    loose iterate (:func:`_scalar_newton`)."""
    return _scalar_newton()(rtol=1e-12, atol=1e-12)


@functools.cache
def _scalar_newton():
    """Newton's method for diffrax's event root find, written for its shape: one scalar
    time, and one value per event function, all zero but the triggered event's (or all
    the same distance to the step's end when none triggered). Their sum has the root of
    the triggered one, so each iteration is one forward-mode derivative of a scalar
    function: :class:`optimistix.Newton` treats the values as a vector and solves a
    least-squares system through lineax, whose program is several times larger. The
    iterate is clipped to the step, and the iteration stops when both the step in time
    and the value are within the tolerances (as Newton's Cauchy termination does).
    Built on first use, as optimistix is imported then."""

    class ScalarNewton(optx.AbstractRootFinder):
        rtol: float
        atol: float
        norm: Callable = jnp.abs

        def init(self, fn, y, args, options, f_struct, aux_struct, tags):
            return jnp.full_like(y, jnp.inf), jnp.full_like(y, jnp.inf), jnp.asarray(0)

        def step(self, fn, y, args, options, state, tags):
            def total(t):
                value, aux = fn(t, args)
                return sum(jax.tree_util.tree_leaves(value)), aux

            f, slope, aux = jax.jvp(total, (y,), (jnp.ones_like(y),), has_aux=True)
            usable = jnp.isfinite(slope) & (slope != 0.0)
            new_y = y - jnp.where(usable, f / jnp.where(usable, slope, 1.0), 0.0)
            new_y = jnp.clip(new_y, options["lower"], options["upper"])
            return new_y, (new_y - y, f, state[2] + 1), aux

        def terminate(self, fn, y, args, options, state, tags):
            diff, f, _ = state
            small = (jnp.abs(diff) < self.atol + self.rtol * jnp.abs(y)) & (jnp.abs(f) < self.atol)
            return small, optx.RESULTS.successful

        def postprocess(self, fn, y, aux, args, options, state, tags, result):
            return y, aux, {}

    return ScalarNewton


def _events() -> diffrax.Event:
    cond_fns, directions = terminal_event_functions(lambda args: args)
    return diffrax.Event(cond_fns, root_finder=event_root_finder(), direction=directions)


def _rk4_propagate(field, args, t0: Array, y0: Array, tau: Array, substeps: int = 8) -> Array:
    """State at ``t0 + tau`` by ``substeps`` classical RK4 steps of ``field(t, y, args)``
    from ``(t0, y0)``; ``tau`` may be negative. Used over at most one save interval, where
    its error (~(tau/substeps)^4 of the dynamics' time scale) is far below the solver
    tolerance."""
    return rk4_steps(lambda t, y: field(t, y, args), t0, y0, tau / substeps, substeps)


@eqx.filter_custom_jvp
def _value_at_offset(t_k, state_k, t_j, state_j, tau, value, problem, i, *, quantities, field, dt):
    """``value``, quantity ``i`` of ``quantities(t, y, problem)`` at ``t_k + tau`` with the
    state propagated there from the grid point ``(t_k, state_k)`` (computed, without its
    derivative, by the peak search), with the derivative of that quantity with respect to
    the grid points and the problem; ``(t_j, state_j)`` is the neighbouring grid point on
    ``tau``'s side (``tau`` is not differentiated).

    The derivative is that of the cubic Hermite interpolant between the two grid points
    (their states and rates, both differentiable), whose error, ~ (dt / T)^4 / 384 of a
    time scale T of the flight, is far below the solver tolerance. Differentiating the
    propagation instead would trace and transpose a loop of RK4 steps, the larger part of
    a gradient program's peak refinement; this way a forward flight carries none of it."""
    return value


@_value_at_offset.def_jvp
def _value_at_offset_jvp(primals, tangents, *, quantities, field, dt):
    t_k, state_k, t_j, state_j, tau, value, problem, i = primals

    def interpolated(t_k, state_k, t_j, state_j, problem):
        span = t_j - t_k
        s = tau / jnp.where(span == 0.0, dt, span)
        h00, h10 = (1.0 + 2.0 * s) * (1.0 - s) ** 2, s * (1.0 - s) ** 2
        h01, h11 = s * s * (3.0 - 2.0 * s), s * s * (s - 1.0)
        y = (h00 * state_k + h10 * span * field(t_k, state_k, problem)
             + h01 * state_j + h11 * span * field(t_j, state_j, problem))
        return quantities(t_k + tau, y, problem)[i]

    args = (t_k, state_k, t_j, state_j, problem)
    diff, static = eqx.partition(args, eqx.is_inexact_array)
    t_diff = jax.tree_util.tree_map(
        lambda p, t: None if p is None else (jnp.zeros_like(p) if t is None else t),
        diff, tangents[:4] + (tangents[6],), is_leaf=lambda x: x is None)
    _, t_out = jax.jvp(lambda d: interpolated(*eqx.combine(d, static)), (diff,), (t_diff,))
    return value, t_out


def _refined_peaks(quantities, problem, ts, ys, values, valid, final_values, t_end, dt,
                   field=vector_field) -> tuple[Array, Array]:
    """Peaks of the quantities ``quantities(t, y, problem) -> (Q,)`` along the trajectory
    of ``field(t, y, problem)`` (the entry problem's :func:`vector_field` by default),
    located between the save points.

    Each quantity's largest grid value is refined by Newton's method on ``phi(tau)``, the
    quantity ``tau`` seconds from that grid point (the state propagated there by RK4), its
    derivatives by central differences, started from the vertex of the parabola through
    the grid point and its neighbours.
    The value returned is ``phi(stop_gradient(tau*))``: at a maximum ``dphi/dtau = 0``, so
    its derivative with respect to any parameter is the partial one at fixed time (the
    envelope theorem), and it does not jump when the largest grid point moves to a
    neighbour. Peaks at the ends of the trajectory keep the end value. The quantities
    are refined together (vmapped over the quantity index), which traces the refinement
    once.

    Args:
        values: (N, Q) the quantities at the save points; final_values: (Q,) at the end
            (time ``t_end``).

    Returns:
        (peaks (Q,), their times (Q,), s).
    """
    n = values.shape[0]

    def one(i, values_i, final_i):
        def quantity(t, y, prob):
            return quantities(t, y, prob)[i]

        masked = jnp.where(valid, values_i, -jnp.inf)
        k = jnp.argmax(masked)
        km, kp = jnp.clip(k - 1, 0, n - 1), jnp.clip(k + 1, 0, n - 1)
        y0, y1, y2 = values_i[km], values_i[k], values_i[kp]
        curvature = y0 - 2.0 * y1 + y2
        interior = (k > 0) & (k < n - 1) & valid[km] & valid[kp] & (curvature < 0.0)
        safe_curvature = jnp.where(interior, curvature, -1.0)
        t_k, state_k = ts[k], ys[k]

        # The Newton iterations only locate tau*: run them on gradient-stopped inputs so
        # no derivative of them is ever traced. d phi/d tau and d2 phi/d tau2 are central
        # differences over delta = dt/16 (phi at the three points in one vmapped pass:
        # one copy of the propagation and the quantity in the program, where forward-mode
        # derivatives would trace the quantity's second derivative). Their error
        # O(delta^2 phi''') moves tau* by ~ delta^2 phi''' / (6 phi''), 1e-4 s for a peak
        # of time scale 10 s, and the value at a maximum by the square of that: ~1e-12 of
        # it.
        t_c, state_c, problem_c = jax.lax.stop_gradient((t_k, state_k, problem))
        delta = dt / 16.0

        def phi(tau):
            return quantity(t_c + tau, _rk4_propagate(field, problem_c, t_c, state_c, tau), problem_c)

        def newton_step(_, carry):
            tau = carry[0]
            below, at, above = jax.vmap(phi)(tau + jnp.asarray([-delta, 0.0, delta]))
            slope = (above - below) / (2.0 * delta)
            bend = (above - 2.0 * at + below) / delta**2
            concave = bend < 0.0
            step = jnp.where(concave, jnp.clip(tau - slope / jnp.where(concave, bend, -1.0), -dt, dt), tau)
            return step, tau, at

        tau0 = jax.lax.stop_gradient(jnp.clip(-0.5 * dt * (y2 - y0) / safe_curvature, -dt, dt))
        # Three Newton steps from tau0, and phi at the third's result (the fourth pass's
        # step is not taken).
        _, tau, phi_tau = jax.lax.fori_loop(0, 4, newton_step, (tau0, tau0, jnp.zeros_like(y1)))
        tau = jax.lax.stop_gradient(jnp.where(interior, tau, 0.0))
        j = jnp.where(tau >= 0.0, kp, km)
        refined = _value_at_offset(t_k, state_k, ts[j], ys[j], tau, jnp.where(interior, phi_tau, y1), problem, i,
                                   quantities=quantities, field=field, dt=dt)
        moved = interior & (refined > y1)
        peak = jnp.where(moved, refined, y1)
        time = jnp.where(moved, t_k + tau, t_k)
        at_end = final_i > peak
        return jnp.where(at_end, final_i, peak), jax.lax.stop_gradient(jnp.where(at_end, t_end, time))

    return jax.vmap(one, in_axes=(0, 1, 0))(jnp.arange(values.shape[1]), values, final_values)


def _status(sol: diffrax.Solution, final_state: Array) -> Array:
    mask = sol.event_mask
    code = jnp.asarray(TrajectoryStatus.max_time)
    # Later assignments win: a non-finite state overrides everything.
    for name, status in (("skip", TrajectoryStatus.skip_out), ("speed", TrajectoryStatus.speed_reached),
                         ("altitude", TrajectoryStatus.altitude_reached)):
        code = jnp.where(mask[name], status, code)
    failed = sol.result == diffrax.RESULTS.max_steps_reached
    code = jnp.where(failed, TrajectoryStatus.solver_failure, code)
    non_finite = mask["non_finite"] | jnp.logical_not(jnp.all(jnp.isfinite(final_state)))
    return jnp.where(non_finite, TrajectoryStatus.non_finite, code).astype(jnp.int32)


def _control_kinks_s(controls: ControlSchedules, max_time_s: float) -> Array | None:
    """Node times of the time-scheduled controls: the vector field has a kink there, so
    the step-size controller is told to step onto them (an adaptive step straddling a
    kink loses an order of accuracy and makes the error depend non-smoothly on the
    parameters)."""
    times = []
    for schedule in (controls.alpha, controls.bank):
        n = schedule.values_rad.shape[0]
        if schedule.independent == "time" and n > 1:
            times.append(schedule.start + (schedule.end - schedule.start) * jnp.linspace(0.0, 1.0, n))
    if not times:
        return None
    # Where the steps are placed does not change the solution (beyond the tolerance), so
    # its derivative with respect to the placement is zero; differentiating through the
    # clipped step instead gives a spurious term (1 % in d gamma_f / d t_f for a schedule
    # whose span end t_f is optimised).
    return jax.lax.stop_gradient(jnp.clip(jnp.concatenate(times), 0.0, max_time_s))


def simulate(problem: EntryProblem, throw: bool = False, guidance=None):
    """Integrate one trajectory until its first terminating event.

    Pure and jit/vmap/grad compatible. Called on concrete inputs it compiles itself and
    keeps the program for the next call of the same structure
    (:func:`edla_jax.simulation.jit_entry.jit_when_concrete`); under a transformation it
    is traced into the caller's program. Gradients use diffrax's recursive checkpointing
    adjoint.

    Args:
        problem: the trajectory.
        throw: raise (a runtime error, under ``jit`` too) when the flight fails
            (:meth:`TrajectoryStatus.failures`: a non-finite state, the step budget) instead
            of returning the status.
        guidance: a guidance law's loop (:class:`edla_jax.guidance.GuidedSimulation`) to
            fly instead of the bank schedule: the flight is then the closed loop's
            fixed-step integration, returned as its
            :class:`edla_jax.guidance.GuidedFlight` with the per-cycle history (this layer
            does not import the guidance layer; it calls the object it is given).

    Returns:
        The :class:`Trajectory` (a :class:`edla_jax.guidance.GuidedFlight` with ``guidance``).

    Raises:
        ValueError: a concrete ``problem.initial_state`` that is not a finite (7,) state
            with positive speed and mass (:func:`check_initial_state`).
    """
    check_initial_state(problem.initial_state, "simulate: problem.initial_state")
    return _simulate(problem, throw, guidance)


@jit_when_concrete
def _simulate(problem: EntryProblem, throw: bool, guidance):
    if guidance is not None:
        flight = guidance(problem, history=True)
        return TrajectoryStatus.error_if(flight, flight.status) if throw else flight
    settings = problem.settings
    max_time = problem.termination.max_time_s
    grid = settings.save_grid_s(max_time)
    y0 = jnp.concatenate([problem.initial_state, jnp.zeros(1)])
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(vector_field),
        diffrax.Tsit5(),
        t0=0.0,
        t1=max_time,
        dt0=None,
        y0=y0,
        args=problem,
        saveat=diffrax.SaveAt(subs=[diffrax.SubSaveAt(ts=grid), diffrax.SubSaveAt(t1=True)]),
        stepsize_controller=diffrax.PIDController(
            rtol=settings.rtol, atol=settings.atol, jump_ts=_control_kinks_s(problem.controls, max_time)
        ),
        event=_events(),
        max_steps=settings.max_steps,
        throw=False,
    )
    (ts, ys), (t_end, y_end) = (sol.ts[0], sol.ys[0]), (sol.ts[1][0], sol.ys[1][0])
    valid = jnp.isfinite(ts) & (ts <= t_end)
    # Points past the end hold inf: replace them by the final state so the derived
    # quantities stay finite (and their gradients zero) before masking.
    ys = jnp.where(valid[:, None], ys, y_end[None, :])
    ts = jnp.where(valid, ts, grid)

    def condition_at(t, y, prob=problem):
        return flight_condition(t, y[:STATE_SIZE], prob.vehicle, prob.controls, prob.atmosphere, prob.planet,
                                prob.wind)[1]

    conditions = jax.vmap(condition_at)(ts, ys)
    final_condition = condition_at(t_end, y_end)

    def peak_quantities(c: FlightCondition) -> Array:
        return jnp.stack([c.heat_rate_W_m2, c.load_factor_g, c.dynamic_pressure_Pa], axis=-1)

    peaks, times = _refined_peaks(
        lambda t, y, prob: peak_quantities(condition_at(t, y, prob)),
        problem, ts, ys, peak_quantities(conditions), valid, peak_quantities(final_condition), t_end, settings.save_dt_s,
    )
    status = _status(sol, y_end)
    trajectory = Trajectory(
        t_s=grid,
        state=ys,
        valid=valid,
        condition=conditions,
        t_final_s=t_end,
        final_state=y_end,
        final_condition=final_condition,
        status=status,
        num_steps=sol.stats["num_steps"],
        heat_load_J_m2=y_end[HEAT_LOAD],
        **peak_fields(peaks, times),
    )
    # The check guards every field, so it survives jit's dead-code elimination whichever
    # field the caller reads.
    return TrajectoryStatus.error_if(trajectory, status) if throw else trajectory
