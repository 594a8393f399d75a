"""Multi-phase flight to the ground: entry, parachutes, jettisons and touchdown as one
differentiable program.

A :class:`PhasedProblem` is an :class:`~edla_jax.simulation.EntryProblem` (the first,
hypersonic phase: its vehicle and controls, the initial state, the ground and time limits)
followed by a sequence of :class:`Phase` objects. Each phase begins when its
:class:`Trigger` fires during the phase before it (a downward crossing of a Mach number,
dynamic pressure, altitude or speed, or a time elapsed in the previous phase), optionally
after a delay flown with the previous phase's configuration; at its start the mass drops
by the phase's jettisoned mass (a heat shield, a backshell) and the vehicle, controls and
aerodynamics switch to the phase's own. :class:`Parachute` objects open with the phase
that names them and stay open until the phase that releases them; their drag area
``C_D S`` ramps in linearly over the inflation time, and the flight condition when they
open is checked against their deployment window (Mach and dynamic pressure).

Every segment is an adaptive diffrax integration ending on an exact event (a Newton root
find on the dense interpolant, differentiated implicitly), and each segment starts from
the exact end of the one before: the times at which the phases begin are differentiable
functions of every parameter (a deploy Mach number, the entry state), and so is the
landing point. The number of phases is static; a flight that lands (or fails) early flies
its later phases over an empty time span, so the program has the same shape whatever
happens.

The ground is the entry problem's ``termination.altitude_m`` (the terrain altitude at the
landing site); the other terminating events are those of
:func:`~edla_jax.simulation.simulate`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ..dynamics import DYNAMICS_MODELS, LAT, MASS, STATE_SIZE, H, V
from ..lazy_imports import lazy_import
from ..models import Vehicle, dynamic_pressure_Pa, mach_number
from .adaptive import (
    Trajectory,
    _control_kinks_s,
    _refined_peaks,
    _status,
    event_root_finder,
    terminal_event_functions,
)
from .controls import ControlSchedules, constant_controls
from .forces import FlightCondition, flight_condition
from .jit_entry import jit_when_concrete
from .outcome import peak_fields
from .problem import HEAT_LOAD, EntryProblem, check_initial_state
from .status import TrajectoryStatus

diffrax = lazy_import("diffrax")  # imported when a flight is first traced

__all__ = [
    "TRIGGER_QUANTITIES",
    "DeployWindow",
    "Parachute",
    "Phase",
    "PhasedProblem",
    "PhasedTrajectory",
    "Trigger",
    "simulate_phases",
]

#: What a trigger can watch: the Mach number, the dynamic pressure (Pa), the altitude
#: (m), the relative speed (m/s), and the time elapsed since the previous phase began (s).
TRIGGER_QUANTITIES = ("mach", "dynamic_pressure", "altitude", "speed", "time")
# Quantities that only decrease along a descent leg: a trigger on them that is already
# past when the previous phase begins fires at once. A dynamic-pressure trigger is not
# among them: q rises from zero before it falls, so its trigger waits for the crossing.
_FIRE_AT_ONCE = ("mach", "altitude", "speed", "time")


class Trigger(eqx.Module):
    """When a phase begins: the first crossing of ``value`` by ``quantity`` during the
    phase before it, then ``delay_s`` seconds more.

    Attributes:
        quantity: one of :data:`TRIGGER_QUANTITIES` (static).
        value: the threshold, in the quantity's unit (Mach, Pa, m, m/s, s).
        delay_s: time from the crossing to the phase's start, s (flown with the previous
            phase's configuration: a mortar's firing delay, a timer).
        rising: fire on an upward crossing (``time`` always rises; the others fall by
            default) (static).
    """

    value: Array
    delay_s: Array
    quantity: str = eqx.field(static=True)
    rising: bool = eqx.field(static=True)

    def __init__(self, quantity: str, value: ArrayLike, delay_s: ArrayLike = 0.0, rising: bool | None = None):
        if quantity not in TRIGGER_QUANTITIES:
            raise ValueError(f"Trigger: unknown quantity {quantity!r}; expected one of {TRIGGER_QUANTITIES}")
        self.quantity = quantity
        self.value = jnp.asarray(value, dtype=float)
        self.delay_s = jnp.asarray(delay_s, dtype=float)
        self.rising = (quantity == "time") if rising is None else bool(rising)
        if quantity == "time" and not self.rising:
            raise ValueError("Trigger: a time trigger fires when the elapsed time rises past its value")

    def measure(self, t_s: Array, state: Array, phase_start_s: Array, problem: EntryProblem) -> Array:
        """The watched quantity at ``(t_s, state)``, with ``phase_start_s`` the start of
        the phase in which it is watched."""
        if self.quantity == "time":
            return t_s - phase_start_s
        altitude = problem.planet.surface_altitude_m(state[H], state[LAT])
        if self.quantity == "altitude":
            return altitude
        if self.quantity == "speed":
            return state[V]
        air = problem.atmosphere(altitude)
        if self.quantity == "mach":
            return mach_number(state[V], air.speed_of_sound_mps)
        return dynamic_pressure_Pa(air.density_kg_m3, state[V])

    def margin(self, t_s: Array, state: Array, phase_start_s: Array, problem: EntryProblem) -> Array:
        """Positive before the trigger, zero at it, negative past it (the event function)."""
        excess = self.measure(t_s, state, phase_start_s, problem) - self.value
        return -excess if self.rising else excess


class DeployWindow(eqx.Module):
    """The flight conditions a parachute may open in (inclusive bounds; the defaults
    admit everything).

    Attributes:
        mach_min, mach_max: Mach number range.
        dynamic_pressure_min_Pa, dynamic_pressure_max_Pa: dynamic pressure range, Pa.
    """

    mach_min: Array
    mach_max: Array
    dynamic_pressure_min_Pa: Array
    dynamic_pressure_max_Pa: Array

    def __init__(self, mach_min: ArrayLike = 0.0, mach_max: ArrayLike = jnp.inf,
                 dynamic_pressure_min_Pa: ArrayLike = 0.0, dynamic_pressure_max_Pa: ArrayLike = jnp.inf):
        self.mach_min = jnp.asarray(mach_min, dtype=float)
        self.mach_max = jnp.asarray(mach_max, dtype=float)
        self.dynamic_pressure_min_Pa = jnp.asarray(dynamic_pressure_min_Pa, dtype=float)
        self.dynamic_pressure_max_Pa = jnp.asarray(dynamic_pressure_max_Pa, dtype=float)

    def mach_excess(self, mach: Array) -> Array:
        """How far ``mach`` lies outside the window (0 inside)."""
        return jnp.maximum(jnp.maximum(mach - self.mach_max, self.mach_min - mach), 0.0)

    def dynamic_pressure_excess_Pa(self, q_Pa: Array) -> Array:
        """How far ``q_Pa`` lies outside the window, Pa (0 inside)."""
        return jnp.maximum(jnp.maximum(q_Pa - self.dynamic_pressure_max_Pa, self.dynamic_pressure_min_Pa - q_Pa), 0.0)


class Parachute(eqx.Module):
    """A parachute (or a cluster of them, as one drag area).

    Its drag ``q C_D S(t)`` acts along the relative velocity, added to the vehicle's own;
    ``C_D S`` ramps linearly from 0 at opening to ``drag_area_m2`` after
    ``inflation_time_s`` (the usual first model of inflation: the canopy's projected area
    grows at a roughly constant rate).

    Attributes:
        drag_area_m2: the inflated drag area C_D S, m^2.
        inflation_time_s: time from opening to full inflation, s (0: at once).
        window: the deployment window, checked at opening.
        opens: index of the phase it opens with (1 is the first :class:`Phase`) (static).
        released: index of the phase that releases it (it acts before that one), or
            ``None``: it stays to the ground (static).
        name: for reports (static).
    """

    drag_area_m2: Array
    inflation_time_s: Array
    window: DeployWindow
    opens: int = eqx.field(static=True)
    released: int | None = eqx.field(static=True)
    name: str = eqx.field(static=True)

    def __init__(self, drag_area_m2: ArrayLike, opens: int, inflation_time_s: ArrayLike = 0.0,
                 window: DeployWindow | None = None, released: int | None = None, name: str = "parachute"):
        if opens < 1:
            raise ValueError(f"Parachute {name!r}: opens with phase {opens}; expected 1 or later (0 is the entry)")
        if released is not None and released <= opens:
            raise ValueError(f"Parachute {name!r}: released with phase {released}, expected after it opens ({opens})")
        self.drag_area_m2 = jnp.asarray(drag_area_m2, dtype=float)
        self.inflation_time_s = jnp.asarray(inflation_time_s, dtype=float)
        self.window = DeployWindow() if window is None else window
        self.opens = int(opens)
        self.released = None if released is None else int(released)
        self.name = name

    def acts_in(self, phase: int) -> bool:
        """Whether it is open during phase ``phase``."""
        return self.opens <= phase and (self.released is None or phase < self.released)

    def drag_area_at(self, time_since_opening_s: Array) -> Array:
        """C_D S at a time after opening, m^2 (the linear inflation ramp)."""
        duration = self.inflation_time_s
        fraction = jnp.where(duration > 0.0, time_since_opening_s / jnp.where(duration > 0.0, duration, 1.0), 1.0)
        return self.drag_area_m2 * jnp.clip(fraction, 0.0, 1.0)


class Phase(eqx.Module):
    """One phase after the entry: when it begins, what is dropped, what flies.

    Attributes:
        trigger: when it begins (watched during the phase before).
        vehicle: the vehicle flown in it (aerodynamics, reference area, heating); its
            ``mass_kg`` is not used: the mass is the state's, less ``jettison_kg``.
        controls: angle of attack and bank in it (default: both zero).
        jettison_kg: mass dropped at its start, kg.
        name: for reports and figures (static).
    """

    trigger: Trigger
    vehicle: Vehicle
    controls: ControlSchedules
    jettison_kg: Array
    name: str = eqx.field(static=True)

    def __init__(self, trigger: Trigger, vehicle: Vehicle, controls: ControlSchedules | None = None,
                 jettison_kg: ArrayLike = 0.0, name: str = "phase"):
        self.trigger = trigger
        self.vehicle = vehicle
        self.controls = constant_controls(0.0, 0.0) if controls is None else controls
        self.jettison_kg = jnp.asarray(jettison_kg, dtype=float)
        self.name = name


class PhasedProblem(eqx.Module):
    """A flight of several phases: the entry problem, then ``phases`` in order, with the
    ``parachutes`` that open and close with them.

    Attributes:
        entry: phase 0 (its vehicle, controls, initial state, termination: the ground is
            ``entry.termination.altitude_m``, and settings, used by every phase).
        phases: phases 1, 2, ... in the order they begin.
        parachutes: the parachutes, each naming the phases it opens and is released with.
        entry_name: the name of phase 0 (static).
    """

    entry: EntryProblem
    phases: tuple[Phase, ...]
    parachutes: tuple[Parachute, ...] = ()
    entry_name: str = eqx.field(static=True, default="entry")

    def __check_init__(self):
        for chute in self.parachutes:
            if chute.opens > len(self.phases) or (chute.released is not None and chute.released > len(self.phases)):
                raise ValueError(f"Parachute {chute.name!r} names phase {max(chute.opens, chute.released or 0)}; "
                                 f"the flight has phases 0..{len(self.phases)}")

    @property
    def phase_names(self) -> tuple[str, ...]:
        return (self.entry_name,) + tuple(p.name for p in self.phases)


class _Segment(eqx.Module):
    """The arguments of one phase's vector field: the entry problem with the phase's
    vehicle and controls, its open parachutes with their opening times, and the time the
    phase began (a time trigger's origin)."""

    problem: EntryProblem
    parachutes: tuple[Parachute, ...]
    opened_s: tuple[Array, ...]
    phase_start_s: Array


def _segment(problem: PhasedProblem, index: int, starts: Array) -> _Segment:
    """Phase ``index``'s segment, with ``starts`` (P+1,) the phases' start times."""
    base = problem.entry
    if index > 0:
        phase = problem.phases[index - 1]
        base = eqx.tree_at(lambda p: (p.vehicle, p.controls), base, (phase.vehicle, phase.controls))
    chutes = tuple(c for c in problem.parachutes if c.acts_in(index))
    return _Segment(problem=base, parachutes=chutes, opened_s=tuple(starts[c.opens] for c in chutes),
                    phase_start_s=starts[index])


def _segment_condition(t_s: Array, state: Array, segment: _Segment) -> tuple:
    """Specific force and loads of a segment: :func:`flight_condition` with the drag area
    of the open parachutes added to the vehicle's (their drag acts along the air-relative
    velocity with the vehicle's, and counts in the load factor)."""
    p = segment.problem
    drag_area = None
    if segment.parachutes:
        drag_area = sum(c.drag_area_at(t_s - t0) for c, t0 in zip(segment.parachutes, segment.opened_s, strict=True))
    return flight_condition(t_s, state, p.vehicle, p.controls, p.atmosphere, p.planet, p.wind, drag_area)


class _LegArgs(eqx.Module):
    """The arguments of the vector field and events of one leg of the flight."""

    problem: PhasedProblem
    starts: Array        # (P+1,) phase start times, s (inf: not begun)
    phase: Array         # the phase flown
    watch: Array         # whether the leg ends on the next phase's trigger


def _by_phase(problem: PhasedProblem, fn):
    """``f(phase, ...)`` that calls ``fn(segment_of_that_phase, ...)`` through
    :func:`jax.lax.switch` (one branch per phase: the phases differ in structure)."""
    count = len(problem.phases) + 1

    def call(args: _LegArgs, *operands):
        branches = [lambda a, *ops, i=i: fn(_segment(a.problem, i, a.starts), *ops) for i in range(count)]
        return jax.lax.switch(jnp.clip(args.phase, 0, count - 1), branches, args, *operands)

    return call


def _field(problem: PhasedProblem):
    def one(segment: _Segment, t_s, y):
        state = y[:STATE_SIZE]
        force, condition = _segment_condition(t_s, state, segment)
        d_state = DYNAMICS_MODELS[segment.problem.settings.dynamics](state, force, segment.problem.planet)
        return jnp.concatenate([d_state, condition.heat_rate_W_m2[None]])

    call = _by_phase(problem, one)
    return lambda t_s, y, args: call(args, t_s, y)


def _condition(problem: PhasedProblem):
    call = _by_phase(problem, lambda segment, t_s, y: _segment_condition(t_s, y[:STATE_SIZE], segment)[1])
    return lambda t_s, y, args: call(args, t_s, y)


def _trigger_margin(problem: PhasedProblem):
    """The margin of the trigger watched in each phase (+1: none, the last phase)."""
    count = len(problem.phases) + 1

    def margin(t_s, y, args: _LegArgs):
        def branch(a, t_, y_, i):
            if i == count - 1:
                return jnp.asarray(1.0)
            segment = _segment(a.problem, i, a.starts)
            return a.problem.phases[i].trigger.margin(t_, y_[:STATE_SIZE], segment.phase_start_s, segment.problem)

        branches = [lambda a, t_, y_, i=i: branch(a, t_, y_, i) for i in range(count)]
        value = jax.lax.switch(jnp.clip(args.phase, 0, count - 1), branches, args, t_s, y)
        return jnp.where(args.watch, value, 1.0)

    return margin


def _jump_times_s(problem: PhasedProblem, starts: Array, max_time_s: float) -> Array | None:
    """Where the vector field has kinks: the time-scheduled controls' nodes of every phase
    and the parachutes' full inflation."""
    kinks = []
    for controls in (problem.entry.controls,) + tuple(p.controls for p in problem.phases):
        k = _control_kinks_s(controls, max_time_s)
        if k is not None:
            kinks.append(k)
    kinks += [(starts[c.opens] + c.inflation_time_s)[None] for c in problem.parachutes]
    if not kinks:
        return None
    times = jnp.concatenate(kinks)
    return jax.lax.stop_gradient(jnp.clip(jnp.where(jnp.isfinite(times), times, max_time_s), 0.0, max_time_s))


class PhasedTrajectory(Trajectory):
    """A multi-phase flight: the :class:`~edla_jax.simulation.Trajectory` of the whole
    flight (its grid spans every phase; ``final_state`` is the landing state) and

    Attributes:
        phase_names: the phases' names, entry first (static).
        phase_start_s: (P+1,) when each phase began, s (NaN for one never reached).
        phase_start_state: (P+1, 8) the state when it began (after its jettison).
        phase_end_state: (P+1, 8) the state when it ended (before the next phase's
            jettison; NaN for a phase never reached).
        phase_start_mach, phase_start_dynamic_pressure_Pa: (P+1,) the flight condition
            then (NaN for a phase never reached).
        phase: (N,) the phase flown at each grid point (-1 past the end).
        final_phase: the phase in which the flight ended.
        parachute_names: static.
        parachute_open_s: (C,) when each parachute opened, s (NaN: never).
        parachute_open_mach, parachute_open_dynamic_pressure_Pa: (C,) at opening.
        parachute_window_violated: (C,) bool, opened outside its deployment window.
    """

    phase_start_s: Array
    phase_start_state: Array
    phase_end_state: Array
    phase_start_mach: Array
    phase_start_dynamic_pressure_Pa: Array
    phase: Array
    final_phase: Array
    parachute_open_s: Array
    parachute_open_mach: Array
    parachute_open_dynamic_pressure_Pa: Array
    parachute_window_violated: Array
    phase_names: tuple[str, ...] = eqx.field(static=True)
    parachute_names: tuple[str, ...] = eqx.field(static=True)


def _peak_quantities(c: FlightCondition) -> Array:
    return jnp.stack([c.heat_rate_W_m2, c.load_factor_g, c.dynamic_pressure_Pa], axis=-1)


def simulate_phases(problem: PhasedProblem, throw: bool = False) -> PhasedTrajectory:
    """Fly a multi-phase flight from the entry state to the ground (or its first other
    terminating event).

    The flight is a sequence of legs: phase 0 until the trigger of phase 1, the trigger's
    delay (flown with phase 0's configuration), phase 1 until the trigger of phase 2, and
    so on to the last phase, which ends on a terminating event. The legs are one
    :func:`jax.lax.scan` over a single adaptive integration whose vector field, events and
    loads select the phase's model by :func:`jax.lax.switch`, so the program holds one
    integration whatever the number of phases.

    Pure and jit/vmap/grad compatible, compiled by itself on concrete inputs
    (:func:`edla_jax.simulation.jit_entry.jit_when_concrete`); the
    phases' start times and the landing state are differentiable through the events.

    Args:
        problem: the flight.
        throw: raise when the flight fails (a non-finite state, the step budget) instead
            of returning the status.

    Returns:
        The :class:`PhasedTrajectory`.

    Raises:
        ValueError: a concrete ``problem.entry.initial_state`` that is not a finite (7,)
            state with positive speed and mass.
    """
    check_initial_state(problem.entry.initial_state, "simulate_phases: problem.entry.initial_state")
    return _simulate_phases(problem, throw)


@jit_when_concrete
def _simulate_phases(problem: PhasedProblem, throw: bool) -> PhasedTrajectory:
    entry = problem.entry
    settings = entry.settings
    max_time = entry.termination.max_time_s
    grid = settings.save_grid_s(max_time)
    n = grid.shape[0]
    count = len(problem.phases) + 1
    legs = 2 * count - 1

    field, condition_at, margin = _field(problem), _condition(problem), _trigger_margin(problem)
    # Per leg: its phase, whether it is a trigger's delay, the delay and the mass
    # dropped when it hands over to the next phase.
    leg_phase = jnp.arange(legs, dtype=jnp.int32) // 2
    is_delay = (jnp.arange(legs) % 2) == 1
    delays = jnp.stack([p.trigger.delay_s for p in problem.phases]) if problem.phases else jnp.zeros((0,))
    jettisons = jnp.stack([p.jettison_kg for p in problem.phases]) if problem.phases else jnp.zeros((0,))
    at_once = jnp.asarray([p.trigger.quantity in _FIRE_AT_ONCE for p in problem.phases] + [False])
    leg_delay = jnp.where(is_delay, jnp.concatenate([delays, jnp.zeros(1)])[leg_phase], 0.0)
    leg_jettison = jnp.where(is_delay, jnp.concatenate([jettisons, jnp.zeros(1)])[leg_phase], 0.0)
    watches = ~is_delay & (leg_phase < count - 1)

    cond_fns, directions = terminal_event_functions(lambda args: args.problem.entry)
    cond_fns["trigger"] = lambda t, y, args, **kw: margin(t, y, args)
    directions["trigger"] = False
    event = diffrax.Event(cond_fns, root_finder=event_root_finder(), direction=directions)

    y0 = jnp.concatenate([entry.initial_state, jnp.zeros(1)])
    start_condition = condition_at(0.0, y0, _LegArgs(problem, jnp.zeros(count), jnp.asarray(0, dtype=jnp.int32),
                                                        jnp.asarray(False)))
    empty_conditions = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), start_condition)
    carry0 = dict(
        t=jnp.asarray(0.0), y=y0, ended=jnp.asarray(False),
        status=jnp.asarray(TrajectoryStatus.max_time, dtype=jnp.int32), final_phase=jnp.asarray(0, dtype=jnp.int32),
        starts=jnp.full((count,), jnp.inf).at[0].set(0.0), start_states=jnp.broadcast_to(y0, (count, y0.shape[0])),
        end_states=jnp.full((count, y0.shape[0]), jnp.nan),
        ys=jnp.broadcast_to(y0, (n, y0.shape[0])), phase=jnp.full((n,), -1, dtype=jnp.int32),
        conditions=empty_conditions, final_condition=start_condition,
        peaks=_peak_quantities(start_condition), peak_times=jnp.zeros(3), num_steps=jnp.asarray(0, dtype=jnp.int32),
    )

    def leg(carry, xs):
        phase, delay_leg, delay_s, jettison_kg, watch = xs
        t, y, ended = carry["t"], carry["y"], carry["ended"]
        args = _LegArgs(problem, carry["starts"], phase, watch)
        past = watch & at_once[phase] & (margin(t, y, args) <= 0.0)
        t1 = jnp.where(delay_leg, jnp.minimum(t + delay_s, max_time), jnp.where(past, t, max_time))
        t1 = jnp.where(ended, t, t1)
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field), diffrax.Tsit5(), t0=t, t1=t1, dt0=None, y0=y, args=args,
            saveat=diffrax.SaveAt(subs=[diffrax.SubSaveAt(ts=jnp.clip(grid, t, t1)), diffrax.SubSaveAt(t1=True)]),
            stepsize_controller=diffrax.PIDController(rtol=settings.rtol, atol=settings.atol,
                                                      jump_ts=_jump_times_s(problem, carry["starts"], max_time)),
            event=event, max_steps=settings.max_steps, throw=False,
        )
        mask = sol.event_mask
        t_end, y_end = sol.ts[1][0], sol.ys[1][0]
        # A leg that runs out of time, or ends on its trigger, reads as max_time: only a
        # terminating event (or a failure) stops the flight here.
        code = _status(sol, y_end)
        stopped = ~ended & (code != TrajectoryStatus.max_time)
        handed_over = jnp.where(delay_leg, t_end < max_time, watch & (mask["trigger"] | past))
        goes_on = ~ended & ~stopped & handed_over

        # The leg on the save grid.
        flown = ~ended & (t_end > t)
        inside = flown & (grid >= t) & (grid <= t_end)
        leg_ys = jnp.where(inside[:, None], sol.ys[0], y_end[None, :])
        leg_ts = jnp.where(inside, grid, t_end)
        leg_conditions = jax.vmap(lambda t_, y_: condition_at(t_, y_, args))(leg_ts, leg_ys)
        end_condition = condition_at(t_end, y_end, args)
        peaks, times = _refined_peaks(
            lambda t_, y_, a: _peak_quantities(condition_at(t_, y_, a)), args, leg_ts, leg_ys,
            _peak_quantities(leg_conditions), inside, _peak_quantities(end_condition), t_end, settings.save_dt_s,
            field=field,
        )
        higher = flown & (peaks > carry["peaks"])

        # Hand over to the next phase at the end of a delay leg.
        next_phase = jnp.clip(phase + 1, 0, count - 1)
        starting = goes_on & delay_leg
        y_next = y_end.at[MASS].add(-jnp.where(starting, jettison_kg, 0.0))
        new = dict(
            t=jnp.where(ended, t, t_end), y=jnp.where(ended, y, y_next),
            ended=ended | ~goes_on,
            status=jnp.where(stopped, code, carry["status"]).astype(jnp.int32),
            final_phase=jnp.where(ended, carry["final_phase"], phase),
            starts=jnp.where(starting, carry["starts"].at[next_phase].set(t_end), carry["starts"]),
            start_states=jnp.where(starting, carry["start_states"].at[next_phase].set(y_next), carry["start_states"]),
            end_states=jnp.where(starting | (stopped | ~goes_on) & ~ended, carry["end_states"].at[phase].set(y_end),
                                 carry["end_states"]),
            ys=jnp.where(inside[:, None], leg_ys, carry["ys"]),
            phase=jnp.where(inside, phase, carry["phase"]).astype(jnp.int32),
            conditions=jax.tree.map(lambda a, b: jnp.where(inside, a, b), leg_conditions, carry["conditions"]),
            final_condition=jax.tree.map(lambda a, b: jnp.where(flown, a, b), end_condition, carry["final_condition"]),
            peaks=jnp.where(higher, peaks, carry["peaks"]),
            peak_times=jnp.where(higher, times, carry["peak_times"]),
            num_steps=carry["num_steps"] + sol.stats["num_steps"].astype(jnp.int32),
        )
        return new, None

    out, _ = jax.lax.scan(leg, carry0, (leg_phase, is_delay, leg_delay, leg_jettison, watches))

    t_final, y_final = out["t"], out["y"]
    valid = (grid <= t_final) & (out["phase"] >= 0)
    starts = out["starts"]
    reached = jnp.isfinite(starts)
    nan = jnp.asarray(jnp.nan)
    start_states = out["start_states"]
    air = jax.vmap(lambda y: entry.atmosphere(entry.planet.surface_altitude_m(y[H], y[LAT])))(start_states)
    start_mach = jnp.where(reached, mach_number(start_states[:, V], air.speed_of_sound_mps), nan)
    start_q = jnp.where(reached, dynamic_pressure_Pa(air.density_kg_m3, start_states[:, V]), nan)
    if problem.parachutes:
        opens = jnp.asarray([c.opens for c in problem.parachutes])
        open_mach, open_q = start_mach[opens], start_q[opens]
        violated = jnp.stack([
            (c.window.mach_excess(open_mach[i]) > 0.0) | (c.window.dynamic_pressure_excess_Pa(open_q[i]) > 0.0)
            for i, c in enumerate(problem.parachutes)
        ]) & reached[opens]
        open_s = jnp.where(reached[opens], starts[opens], nan)
    else:
        open_mach = open_q = open_s = jnp.zeros((0,))
        violated = jnp.zeros((0,), dtype=bool)

    trajectory = PhasedTrajectory(
        t_s=grid,
        state=out["ys"],
        valid=valid,
        condition=out["conditions"],
        t_final_s=t_final,
        final_state=y_final,
        final_condition=out["final_condition"],
        status=out["status"],
        num_steps=out["num_steps"],
        heat_load_J_m2=y_final[HEAT_LOAD],
        **peak_fields(out["peaks"], jax.lax.stop_gradient(out["peak_times"])),
        phase_start_s=jnp.where(reached, starts, nan),
        phase_start_state=start_states,
        phase_end_state=out["end_states"],
        phase_start_mach=start_mach,
        phase_start_dynamic_pressure_Pa=start_q,
        phase=jnp.where(valid, out["phase"], -1),
        final_phase=out["final_phase"].astype(jnp.int32),
        parachute_open_s=open_s,
        parachute_open_mach=open_mach,
        parachute_open_dynamic_pressure_Pa=open_q,
        parachute_window_violated=violated,
        phase_names=problem.phase_names,
        parachute_names=tuple(c.name for c in problem.parachutes),
    )
    return TrajectoryStatus.error_if(trajectory, out["status"]) if throw else trajectory
