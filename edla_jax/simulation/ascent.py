"""Staged rocket ascent over a spherical planet and its Δv budget (lecture notes §3.3–3.4).

The vehicle is a stack of stages (first stage first) under a payload. Each stage burns its
usable propellant at a constant thrust and specific impulse (``dm/dt = -T/(g0 Isp)``), may
coast after burnout with the stage still attached, and is then separated: its dry mass is
dropped *without a reaction* (§3.3), and the next stage's thrust, Isp and drag area take
over. The equations of motion are those of :mod:`edla_jax.dynamics` (any of its models:
``nonrotating`` is Eq. 3.1 of the notes, kept three-dimensional; ``rotating`` adds the
planet's rotation), driven by the specific force ``((T cos ε - D)/m, T sin ε/m)`` — the
notes' assumption α ≈ 0, so L = 0 and the thrust angle ε (thrust vector control) is the one
steering control.

Guidance (§3.3, §3.4.2): an optional vertical rise (γ held at 90°, so the flight can start
from rest on the pad), an instantaneous kick of the flight-path angle to ``90° - kick`` at
its end, then a gravity turn (ε = 0), optionally with a pitch program: the thrust angle ε as
a piecewise-linear :class:`~edla_jax.simulation.Schedule` of the time since lift-off.
Acceleration limit (§3.4, Saturn V and Shuttle): a stage may keep ``T/m <= n_max g0`` by
throttling (``T = min(T_max, n_max g0 m)``) or by an engine shut-down (the thrust drops to a
fraction of itself when T/m reaches the limit — the Saturn V's centre-engine cut-off; at
constant thrust that happens at the known mass ``T/(n_max g0)``). The last stage may cut off
when the inertial speed reaches the circular speed at its altitude (``cutoff = "orbit"``),
keeping the rest of its propellant.

Implementation: the flight is a chain of segments (burns, the vertical rise, the part of a
burn after a shut-down, coasts), each one diffrax solve that ends on its own event (the
burnout mass, the orbital speed), the state carried across with the kick and the dropped
mass applied between them. The segments differ only in array parameters (a
:class:`Segments` table), so the chain is one ``lax.scan`` over one compiled solve.

Δv budget (§3.4.3), integrated along the trajectory as extra states:
gravity loss ``∫ g sin γ dt``, drag loss ``∫ D/m dt``, steering loss ``∫ (T/m)(1 - cos ε) dt``
and, for a rotating planet, the work of the apparent forces on the relative speed
``∫ (dv/dt - (T cos ε - D)/m + g sin γ) dt`` (a gain; zero on a non-rotating planet). The
characteristic velocity is Tsiolkovsky's ``Σ g0 Isp_i log(m_ignition/m_burnout)`` from the
masses, independently of the integration; the budget closes when
``characteristic - gravity - drag - steering + rotation = v_final - v_initial``.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from ..dynamics import DYNAMICS_MODELS, GAMMA, LAT, MASS, PSI, STATE_SIZE, H, SpecificForce, V
from ..lazy_imports import lazy_import
from ..models import AbstractAero, AbstractAtmosphere, Planet, dynamic_pressure_Pa, mach_number, real_field
from ..models.constants import G0_STANDARD_MPS2
from .adaptive import event_root_finder
from .controls import Schedule
from .jit_entry import jit_when_concrete
from .status import AscentStatus

diffrax = lazy_import("diffrax")  # imported when a flight is first traced

__all__ = [
    "ASCENT_STATUS_NAMES",
    "LIMIT_MODES",
    "AscentProblem",
    "AscentSettings",
    "AscentForces",
    "AscentStatus",
    "AscentTrajectory",
    "DeltaVBudget",
    "Guidance",
    "Segments",
    "Stage",
    "ascent_forces",
    "delta_v_budget",
    "inertial_speed_mps",
    "segments",
    "simulate_ascent",
]

#: Names of the ascent status codes, in code order.
ASCENT_STATUS_NAMES = AscentStatus.names()
LIMIT_MODES = ("none", "throttle", "shutdown")

# Extra integrated states after the 7 of edla_jax.dynamics.
GRAVITY, DRAG, STEERING, THRUST, ROTATION, Q_EXCESS, ACC_EXCESS = range(STATE_SIZE, STATE_SIZE + 7)
AUGMENTED_SIZE = STATE_SIZE + 7
# Below this the hold of the vertical rise evaluates the equations at a safe speed and
# flight-path angle: they are singular at v = 0 and (for the heading) at gamma = 90 deg.
# The rates they change (dgamma/dt, dpsi/dt) are zeroed by the hold; the others differ by
# O(1e-14) relative (cos of 1e-7 rad).
_SAFE_SPEED_MPS = 1e-3
_SAFE_GAMMA_MARGIN_RAD = 1e-7


class Stage(eqx.Module):
    """One stage of the stack (first stage first).

    Attributes:
        thrust_N: thrust at full throttle, N (constant: the notes' average value, §3.4).
        isp_s: specific impulse, s (mass flow T/(g0 Isp), g0 = 9.80665 m/s^2).
        propellant_kg: usable propellant, kg.
        dry_mass_kg: the mass dropped at separation (structure, engines, residuals), kg.
        reference_area_m2: drag reference area while this stage flies, m^2.
        coast_s: coast after burnout, stage attached, before separation, s.
        max_acceleration_g: limit on T/m in g0 (inf: no limit).
        shutdown_thrust_fraction: thrust after an engine shut-down, over the thrust before
            it (``limit_mode = "shutdown"``; 0.8 is one of the Saturn V's five F-1s out).
        limit_mode: ``"none"``, ``"throttle"`` or ``"shutdown"`` (static).
    """

    thrust_N: Array = real_field()
    isp_s: Array = real_field()
    propellant_kg: Array = real_field()
    dry_mass_kg: Array = real_field()
    reference_area_m2: Array = real_field()
    coast_s: Array = real_field(0.0)
    max_acceleration_g: Array = real_field(math.inf)
    shutdown_thrust_fraction: Array = real_field(0.8)
    limit_mode: str = eqx.field(static=True, default="none")

    def __check_init__(self):
        if self.limit_mode not in LIMIT_MODES:
            raise ValueError(f"limit_mode must be one of {LIMIT_MODES}, got {self.limit_mode!r}")


class Guidance(eqx.Module):
    """Lift-off, kick and pitch program (§3.3, §3.4.2).

    Attributes:
        vertical_rise_s: time of the vertical rise from lift-off (gamma held), s; 0: none.
        kick_rad: at the end of the vertical rise the flight-path angle is set to
            ``pi/2 - kick_rad`` (ignored without a vertical rise), rad.
        pitch: thrust angle epsilon against the time since lift-off (rad; positive turns
            the velocity up), piecewise linear between its nodes, the last value held after
            them; before the first node the flight is a gravity turn (epsilon = 0). A
            single node is a constant angle from lift-off (0: a pure gravity turn).
    """

    vertical_rise_s: Array = real_field(0.0)
    kick_rad: Array = real_field(0.0)
    pitch: Schedule = Schedule(0.0)


class AscentSettings(eqx.Module):
    """Integration settings (static).

    Attributes:
        dynamics: equations of motion, a key of :data:`edla_jax.dynamics.DYNAMICS_MODELS`.
        rtol, atol: step-size controller tolerances.
        max_steps: step budget of each segment.
        points_per_segment: saved points per segment (0: final state only, for optimisers).
        cutoff: ``"burnout"`` (the last stage burns all its propellant) or ``"orbit"``
            (it cuts off at the circular speed of its altitude).
        max_dynamic_pressure_Pa, max_acceleration_g: thresholds of the integrated
            penalty states ``∫ (max(0, q/q_max - 1))^2 dt`` and the same for T/(m g0).
    """

    dynamics: str = eqx.field(static=True, default="nonrotating")
    rtol: float = eqx.field(static=True, default=1e-9)
    atol: float = eqx.field(static=True, default=1e-9)
    max_steps: int = eqx.field(static=True, default=20_000)
    points_per_segment: int = eqx.field(static=True, default=100)
    cutoff: str = eqx.field(static=True, default="burnout")
    max_dynamic_pressure_Pa: float = eqx.field(static=True, default=math.inf)
    max_acceleration_g: float = eqx.field(static=True, default=math.inf)

    def __check_init__(self):
        if self.dynamics not in DYNAMICS_MODELS:
            raise ValueError(f"unknown dynamics model {self.dynamics!r}; expected one of {sorted(DYNAMICS_MODELS)}")
        if self.cutoff not in ("burnout", "orbit"):
            raise ValueError(f"cutoff must be 'burnout' or 'orbit', got {self.cutoff!r}")


class AscentProblem(eqx.Module):
    """A staged ascent: a pytree, so every array in it can be differentiated or vmapped.

    ``initial_state`` is ``[h_m, lon_rad, lat_rad, v_mps, gamma_rad, psi_rad, m_kg]``; its
    mass is replaced by the stack's lift-off mass (payload plus every stage).
    """

    planet: Planet
    atmosphere: AbstractAtmosphere
    aero: AbstractAero
    stages: tuple[Stage, ...]
    payload_kg: Array = real_field()
    guidance: Guidance
    initial_state: Array = real_field()
    settings: AscentSettings = AscentSettings()

    @property
    def liftoff_mass_kg(self) -> Array:
        """Payload plus every stage's propellant and dry mass, kg."""
        return self.payload_kg + sum(s.propellant_kg + s.dry_mass_kg for s in self.stages)


class Segments(eqx.Module):
    """The chain of integration segments, one entry per segment (arrays of shape (K,)).

    Attributes:
        stage: index of the stage flying. thrust_N, isp_s, area_m2: its engine and drag area.
        acceleration_limit_mps2: throttle limit on T/m (inf: none).
        hold: 1 during the vertical rise (gamma and psi held).
        kind: how the segment ends: 0 after ``duration_s`` (the vertical rise, a coast);
            1 a burn at constant thrust down to ``end_mass_kg``, whose length follows from
            the mass at its start, ``(m - end_mass) g0 Isp / T`` (exact, and smooth in the
            parameters); 2 a throttled burn, ended by the event ``m = end_mass_kg``
            (``duration_s`` then bounds it).
        end_mass_kg: the mass at the end of a burn (burnout, shut-down), kg.
        duration_s: the segment's length (kind 0) or a bound on it (kind 2), s.
        drop_kg: mass dropped at the segment's end (separation).
        kick: 1 where the kick is applied at the segment's end.
        cutoff: 1 where the orbital-speed cut-off is armed.
        burning: 1 for burns (they count in the characteristic velocity).
    """

    stage: Array
    thrust_N: Array
    isp_s: Array
    area_m2: Array
    acceleration_limit_mps2: Array
    hold: Array
    kind: Array
    end_mass_kg: Array
    duration_s: Array
    drop_kg: Array
    kick: Array
    cutoff: Array
    burning: Array


def segments(problem: AscentProblem) -> Segments:
    """The segment table of a problem (traced: its entries are functions of the leaves)."""
    rows = []
    g0 = G0_STANDARD_MPS2
    n = len(problem.stages)
    guidance = problem.guidance
    has_rise = True  # a zero-length rise costs nothing and keeps the structure static
    m_ignition = problem.liftoff_mass_kg
    for i, s in enumerate(problem.stages):
        last = i == n - 1
        m_burnout = m_ignition - s.propellant_kg
        flow_time = s.propellant_kg * g0 * s.isp_s / s.thrust_N  # full-thrust burn time
        base = {"stage": float(i), "thrust_N": s.thrust_N, "isp_s": s.isp_s, "area_m2": s.reference_area_m2,
                    "acceleration_limit_mps2": jnp.inf, "hold": 0.0, "kind": 1.0, "drop_kg": 0.0, "kick": 0.0, "cutoff": 0.0, "burning": 1.0}
        burns = []
        if i == 0 and has_rise:
            # A throttled stage is throttled in the rise too (its limit caps T/m there).
            rise_limit = s.max_acceleration_g * g0 if s.limit_mode == "throttle" else jnp.inf
            burns.append(dict(base, hold=1.0, kind=0.0, end_mass_kg=m_burnout, duration_s=guidance.vertical_rise_s, kick=1.0,
                              acceleration_limit_mps2=rise_limit))
        if s.limit_mode == "throttle":
            n_max = s.max_acceleration_g
            # Full thrust, then T = n g0 m: m decays as exp(-n t/Isp) -> an upper bound.
            bound = flow_time + s.isp_s / n_max * jnp.log(m_ignition / m_burnout)
            burns.append(dict(base, acceleration_limit_mps2=n_max * g0, kind=2.0, end_mass_kg=m_burnout, duration_s=bound))
        elif s.limit_mode == "shutdown":
            m_switch = jnp.clip(s.thrust_N / (s.max_acceleration_g * g0), m_burnout, m_ignition)
            burns.append(dict(base, end_mass_kg=m_switch, duration_s=(m_ignition - m_switch) * g0 * s.isp_s / s.thrust_N))
            thrust_after = s.thrust_N * s.shutdown_thrust_fraction
            burns.append(dict(base, thrust_N=thrust_after, end_mass_kg=m_burnout,
                              duration_s=(m_switch - m_burnout) * g0 * s.isp_s / thrust_after))
        else:
            burns.append(dict(base, end_mass_kg=m_burnout, duration_s=flow_time))
        if last and problem.settings.cutoff == "orbit":
            for b in burns:
                b["cutoff"] = 1.0
        if not last:
            # The coast (possibly of zero length) ends with the separation.
            burns.append(dict(base, thrust_N=0.0, kind=0.0, end_mass_kg=-1.0, duration_s=s.coast_s, drop_kg=s.dry_mass_kg, burning=0.0))
        rows.extend(burns)
        m_ignition = m_burnout - s.dry_mass_kg
    fields = Segments.__dataclass_fields__
    return Segments(**{k: jnp.stack([jnp.asarray(r[k], float) for r in rows]) for k in fields})


class AscentForces(eqx.Module):
    """Forces and flow quantities at one state of one segment."""

    thrust_N: Array
    thrust_angle_rad: Array
    drag_N: Array
    dynamic_pressure_Pa: Array
    mach: Array
    gravity_mps2: Array
    force: SpecificForce


def ascent_forces(t: Array, state: Array, problem: AscentProblem, seg: Segments) -> AscentForces:
    """Thrust (throttled to the segment's acceleration limit), thrust angle, drag, dynamic
    pressure, Mach number, gravity and the specific force at time ``t`` (s) and the
    7-element ``state`` of segment ``seg`` (one row of :func:`segments`)."""
    h, v, m = state[H], state[V], state[MASS]
    air = problem.atmosphere(h)
    q = dynamic_pressure_Pa(air.density_kg_m3, v)
    mach = mach_number(v, air.speed_of_sound_mps)
    _, cd = problem.aero(jnp.zeros_like(mach), mach)
    drag = q * seg.area_m2 * cd
    # Double where: inf * m would put inf * 0 = NaN in the derivative of the branch not taken.
    limited = jnp.isfinite(seg.acceleration_limit_mps2)
    limit = jnp.where(limited, seg.acceleration_limit_mps2, 0.0)
    thrust = jnp.where(limited, jnp.minimum(seg.thrust_N, limit * m), seg.thrust_N)
    # Before the pitch program's first node the flight is a gravity turn (epsilon = 0):
    # launchers keep alpha ~ 0 through the dense atmosphere and steer above it.
    pitch = problem.guidance.pitch
    started = (t >= pitch.start) | (pitch.values_rad.shape[0] == 1)
    eps = jnp.where((seg.hold > 0) | jnp.logical_not(started), 0.0, pitch(t))
    force = SpecificForce(
        tangential_mps2=(thrust * jnp.cos(eps) - drag) / m,
        normal_mps2=thrust * jnp.sin(eps) / m,
        bank_rad=jnp.zeros_like(m),
        mass_rate_kg_s=-thrust / (G0_STANDARD_MPS2 * seg.isp_s),
    )
    g = problem.planet.gravity_mps2(problem.planet.radius_m + h)
    return AscentForces(thrust, eps, drag, q, mach, g, force)


def _vector_field(t, y, args):
    problem, seg = args
    state = y[:STATE_SIZE]
    loc = ascent_forces(t, state, problem, seg)
    hold = seg.hold > 0
    safe = state.at[V].set(jnp.where(hold, jnp.maximum(state[V], _SAFE_SPEED_MPS), state[V]))
    safe = safe.at[GAMMA].set(jnp.where(hold, jnp.minimum(state[GAMMA], 0.5 * jnp.pi - _SAFE_GAMMA_MARGIN_RAD), state[GAMMA]))
    d = DYNAMICS_MODELS[problem.settings.dynamics](safe, loc.force, problem.planet)
    d = d.at[GAMMA].set(jnp.where(hold, 0.0, d[GAMMA])).at[PSI].set(jnp.where(hold, 0.0, d[PSI]))
    m = state[MASS]
    accel = loc.thrust_N / m
    sin_gamma = jnp.sin(safe[GAMMA])
    settings = problem.settings
    q_excess = jnp.maximum(0.0, loc.dynamic_pressure_Pa / settings.max_dynamic_pressure_Pa - 1.0)
    a_excess = jnp.maximum(0.0, accel / (settings.max_acceleration_g * G0_STANDARD_MPS2) - 1.0)
    extras = jnp.stack([
        loc.gravity_mps2 * sin_gamma,
        loc.drag_N / m,
        accel * (1.0 - jnp.cos(loc.thrust_angle_rad)),
        accel,
        d[V] - (loc.force.tangential_mps2 - loc.gravity_mps2 * sin_gamma),
        q_excess**2,
        a_excess**2,
    ])
    return jnp.concatenate([d, extras])


def inertial_speed_mps(state: Array, planet: Planet) -> Array:
    """Inertial speed |v + omega x r| (§1.3.2), m/s, with a square root that is safe at
    rest on the pad (v = 0 on a non-rotating planet: zero value, zero gradient)."""
    v, gamma, psi = state[V], state[GAMMA], state[PSI]
    transport = planet.omega_rad_s * (planet.radius_m + state[H]) * jnp.cos(state[LAT])
    east = v * jnp.cos(gamma) * jnp.sin(psi) + transport
    north = v * jnp.cos(gamma) * jnp.cos(psi)
    up = v * jnp.sin(gamma)
    squared = up**2 + east**2 + north**2
    positive = squared > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, squared, 1.0)), 0.0)


def _events() -> diffrax.Event:
    def burnout(t, y, args, **kw):
        # Only throttled burns end on this event; the others end at their exact time.
        seg = args[1]
        return jnp.where(seg.kind == 2, y[MASS] - seg.end_mass_kg, 1.0)

    def orbit(t, y, args, **kw):
        problem, seg = args
        circular = problem.planet.circular_speed_mps(problem.planet.radius_m + y[H])
        return jnp.where(seg.cutoff > 0, circular - inertial_speed_mps(y[:STATE_SIZE], problem.planet), 1.0)

    def crash(t, y, args, **kw):
        # One metre below the start: a vehicle that falls back (T/W < 1, a bad kick).
        return y[H] - (args[0].initial_state[H] - 1.0)

    def non_finite(t, y, args, **kw):
        return jnp.logical_not(jnp.all(jnp.isfinite(y)))

    return diffrax.Event(
        {"burnout": burnout, "orbit": orbit, "crash": crash, "non_finite": non_finite},
        root_finder=event_root_finder(),
        direction={"burnout": False, "orbit": False, "crash": False, "non_finite": None},
    )


class AscentTrajectory(eqx.Module):
    """A staged ascent (SI).

    Attributes:
        t_s, state: (K, P) times and (K, P, 14) augmented states, P points per segment
            (the 7 states, then the integrated gravity, drag, steering losses, ∫T/m dt,
            the rotation term and the two penalty integrals).
        segment_start_s, segment_end_s: (K,) each segment's start and end time, s.
        segment_start_mass_kg, segment_end_mass_kg: (K,) mass at start and end, kg.
        final_state: (14,) the state at the end.
        t_final_s: the end time, s.
        status: code into :data:`ASCENT_STATUS_NAMES`.
        segments: the segment table.
    """

    t_s: Array
    state: Array
    segment_start_s: Array
    segment_end_s: Array
    segment_start_mass_kg: Array
    segment_end_mass_kg: Array
    final_state: Array
    t_final_s: Array
    status: Array
    segments: Segments


@jit_when_concrete
def simulate_ascent(problem: AscentProblem) -> AscentTrajectory:
    """Fly the staged ascent. Pure and jit/vmap/grad compatible; called on concrete inputs
    it compiles itself (:func:`edla_jax.simulation.jit_entry.jit_when_concrete`)."""
    table = segments(problem)
    settings = problem.settings
    n_points = settings.points_per_segment
    y0 = jnp.concatenate([problem.initial_state.at[MASS].set(problem.liftoff_mass_kg), jnp.zeros(AUGMENTED_SIZE - STATE_SIZE)])
    term = diffrax.ODETerm(_vector_field)
    solver = diffrax.Tsit5()
    # The pitch program has kinks at its nodes (and a jump at its start): the step-size
    # controller steps onto them, so the error (and its derivative) stays smooth in the
    # parameters instead of depending on where a step straddles a kink.
    pitch = problem.guidance.pitch
    n_nodes = pitch.values_rad.shape[0]
    jumps = pitch.start + (pitch.end - pitch.start) * jnp.linspace(0.0, 1.0, n_nodes) if n_nodes > 1 else None
    controller = diffrax.PIDController(rtol=settings.rtol, atol=settings.atol, jump_ts=jumps)
    event = _events()
    kick_gamma = 0.5 * jnp.pi - problem.guidance.kick_rad

    def step(carry, seg):
        t0, y, code = carry
        done = code != AscentStatus.burnout
        powered = seg.thrust_N > 0
        thrust_max = jnp.where(powered, seg.thrust_N, 1.0)
        full_time = (y[MASS] - seg.end_mass_kg) * G0_STANDARD_MPS2 * seg.isp_s / thrust_max
        # Throttled (T = min(T_max, a_max m)): full thrust down to m_s = T_max/a_max, then
        # m decays as exp(-a_max t/(g0 Isp)) -- the exact time to the burnout mass.
        limited = jnp.isfinite(seg.acceleration_limit_mps2) & powered
        a_max = jnp.where(limited, seg.acceleration_limit_mps2, 1.0)
        m_end = jnp.where(limited, seg.end_mass_kg, 1.0)
        m_now = jnp.where(limited, jnp.maximum(y[MASS], m_end), 1.0)
        m_s = jnp.clip(thrust_max / a_max, m_end, m_now)
        throttled_time = ((m_now - m_s) * G0_STANDARD_MPS2 * seg.isp_s / thrust_max
                          + G0_STANDARD_MPS2 * seg.isp_s / a_max * jnp.log(m_s / m_end))
        burn_time = jnp.where(limited, throttled_time, full_time)
        # A vertical rise longer than the stage's burn ends at its burnout (throttled or
        # not); a throttled burn it leaves at burnout is then of zero length.
        length = jnp.where(seg.kind == 1, burn_time, seg.duration_s)
        length = jnp.where((seg.kind == 2) & (y[MASS] <= seg.end_mass_kg), 0.0, length)
        length = jnp.where((seg.hold > 0) & powered, jnp.minimum(length, burn_time), length)
        t1 = jnp.where(done, t0, t0 + jnp.maximum(length, 0.0))
        sol = diffrax.diffeqsolve(
            term, solver, t0=t0, t1=t1, dt0=None, y0=y, args=(problem, seg),
            saveat=diffrax.SaveAt(t1=True, dense=n_points > 0),
            stepsize_controller=controller, event=event, max_steps=settings.max_steps, throw=False,
        )
        t_end, y_end = sol.ts[-1], sol.ys[-1]
        mask = sol.event_mask
        new_code = code
        new_code = jnp.where(mask["orbit"], AscentStatus.orbit_cutoff, new_code)
        new_code = jnp.where(mask["crash"], AscentStatus.crashed, new_code)
        new_code = jnp.where(sol.result == diffrax.RESULTS.max_steps_reached, AscentStatus.solver_failure, new_code)
        non_finite = mask["non_finite"] | jnp.logical_not(jnp.all(jnp.isfinite(y_end)))
        new_code = jnp.where(non_finite, AscentStatus.non_finite, new_code)
        new_code = jnp.where(done, code, new_code).astype(jnp.int32)
        if n_points > 0:
            # Uniform points over the flown part (the dense interpolant of the solve); a
            # segment of zero length holds its start state.
            flown = t_end > t0
            ts = t0 + (t_end - t0) * jnp.linspace(0.0, 1.0, n_points)
            ys = jax.vmap(sol.evaluate)(jnp.where(flown, ts, t1))
            ys = jnp.where(flown, ys, y[None, :])
        else:
            ts = jnp.zeros((0,))
            ys = jnp.zeros((0, AUGMENTED_SIZE))
        # Between segments: the kick (end of the vertical rise), the separation.
        going_on = jnp.logical_not(done) & (new_code == AscentStatus.burnout)
        y_next = y_end.at[MASS].add(jnp.where(going_on, -seg.drop_kg, 0.0))
        # The kick ends a vertical rise of non-zero length; without one the initial
        # flight-path angle stands.
        kicked = going_on & (seg.kick > 0) & (seg.duration_s > 0)
        y_next = y_next.at[GAMMA].set(jnp.where(kicked, kick_gamma, y_next[GAMMA]))
        out = (ts, ys, t0, t_end, y[MASS], y_end[MASS])
        return (t_end, y_next, new_code), out

    init = (jnp.zeros(()), y0, jnp.asarray(AscentStatus.burnout, jnp.int32))
    (t_final, final_state, status), (ts, ys, starts, ends, m_start, m_end) = jax.lax.scan(step, init, table)
    return AscentTrajectory(
        t_s=ts, state=ys, segment_start_s=starts, segment_end_s=ends, segment_start_mass_kg=m_start,
        segment_end_mass_kg=m_end, final_state=final_state, t_final_s=t_final, status=status, segments=table,
    )


class DeltaVBudget(eqx.Module):
    """The Δv budget of an ascent (§3.4.3), m/s.

    Attributes:
        characteristic_mps: Σ g0 Isp_i log(m_ignition/m_burnout) over the burns (from the
            masses: Tsiolkovsky, not the integration).
        characteristic_by_stage_mps: (n,) the same per stage.
        thrust_integral_mps: ∫ T/m dt along the trajectory (equal to the characteristic
            velocity at constant Isp: a check of the mass integration).
        gravity_loss_mps: ∫ g sin γ dt.
        drag_loss_mps: ∫ D/m dt.
        steering_loss_mps: ∫ (T/m)(1 - cos ε) dt.
        rotation_mps: ∫ of the apparent-force terms of dv/dt (rotating planet; else 0): a
            gain (centrifugal force on the relative speed).
        gained_mps: v_final - v_initial (relative speed).
        closure_error_mps: characteristic - gravity - drag - steering + rotation - gained.
    """

    characteristic_mps: Array
    characteristic_by_stage_mps: Array
    thrust_integral_mps: Array
    gravity_loss_mps: Array
    drag_loss_mps: Array
    steering_loss_mps: Array
    rotation_mps: Array
    gained_mps: Array
    closure_error_mps: Array


def delta_v_budget(problem: AscentProblem, traj: AscentTrajectory) -> DeltaVBudget:
    """The budget of a flown ascent (works under jit and grad)."""
    seg = traj.segments
    burned = G0_STANDARD_MPS2 * seg.isp_s * jnp.log(traj.segment_start_mass_kg / traj.segment_end_mass_kg)
    burned = jnp.where(seg.burning > 0, burned, 0.0)
    n = len(problem.stages)
    by_stage = jax.ops.segment_sum(burned, seg.stage.astype(jnp.int32), num_segments=n)
    y = traj.final_state
    characteristic = jnp.sum(burned)
    gained = y[V] - problem.initial_state[V]
    losses = y[GRAVITY] + y[DRAG] + y[STEERING]
    return DeltaVBudget(
        characteristic_mps=characteristic,
        characteristic_by_stage_mps=by_stage,
        thrust_integral_mps=y[THRUST],
        gravity_loss_mps=y[GRAVITY],
        drag_loss_mps=y[DRAG],
        steering_loss_mps=y[STEERING],
        rotation_mps=y[ROTATION],
        gained_mps=gained,
        closure_error_mps=characteristic - losses + y[ROTATION] - gained,
    )
