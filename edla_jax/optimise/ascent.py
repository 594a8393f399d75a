"""Ascent optimisation (§3.4, §3.5): tune the kick and the pitch program with gradients.

The last stage must cut off at a target altitude with γ = γ_target (0: a circular orbit)
and the circular speed of that altitude (the ``cutoff = "orbit"`` event of
:mod:`edla_jax.ascent` stops the burn when the inertial speed reaches it, so the speed
condition becomes "reach it before the propellant runs out"). Among the trajectories that
do, the optimiser keeps the most mass at cut-off: the least propellant, i.e. the largest
payload the same vehicle could carry (the propellant left can be traded for payload).

Method: the project's augmented Lagrangian
(:class:`~edla_jax.optimise.AugmentedLagrangian`, as staging uses for its Δv constraint) on
:class:`AscentTargetProblem`, over the scaled terminal conditions

    c = [(h_f - h*)/10 km, (γ_f - γ*)/1 deg, max(0, v_circ - v_f)/100 m/s],

minimising ``-m_f/m_ref + w_q ∫ (q/q_max - 1)_+^2 dt + w_a ∫ (a/a_max - 1)_+^2 dt`` (the
penalty integrals of :class:`~edla_jax.ascent.AscentSettings`: a dynamic-pressure and an
acceleration limit), with a fixed penalty weight and a fixed number of multiplier updates.
The inner minimisations are Levenberg–Marquardt (optimistix; the default: the augmented
Lagrangian is then written as a sum of squares, the mass term as ``(1 - m_f/m_ub)^2``
with ``m_ub`` the last stage's mass with no propellant burnt, which also decreases as m_f
grows) or optax's L-BFGS or Adam on the form above, keeping only steps that do not raise
it. The gradients are exact: reverse mode through the diffrax segments, their events
included.

The free parameters are the kick (rad), the pitch program's node values (rad) and,
optionally, each stage's coast time (s); each is scaled (``kick/1 deg``, ``ε/10 deg``,
``coast/10 s``) so that the optimiser sees O(1) numbers.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from ..dynamics import GAMMA, MASS, H
from ..simulation import AscentProblem, inertial_speed_mps, simulate_ascent
from ..simulation.ascent import ACC_EXCESS, Q_EXCESS
from .solvers import AbstractConstrainedProblem, AugmentedLagrangian, Evaluation, scan_steps

__all__ = [
    "ASCENT_METHODS",
    "FREE_PARAMETERS",
    "AscentOptimisation",
    "AscentTarget",
    "AscentTargetProblem",
    "optimise_ascent",
    "terminal_residuals",
]

FREE_PARAMETERS = ("kick", "pitch", "coast")
ASCENT_METHODS = ("levenberg_marquardt", "lbfgs", "adam")
_KICK_SCALE = math.radians(1.0)
_PITCH_SCALE = math.radians(10.0)
_COAST_SCALE = 10.0
_H_SCALE, _GAMMA_SCALE, _V_SCALE = 10_000.0, math.radians(1.0), 100.0


class AscentTarget(eqx.Module):
    """Where the last stage must cut off.

    Attributes:
        altitude_m: target altitude, m.
        flight_path_rad: target flight-path angle, rad (0: circular).
        dynamic_pressure_weight, acceleration_weight: weights of the penalty integrals.
    """

    altitude_m: Array
    flight_path_rad: Array = eqx.field(default_factory=lambda: jnp.zeros(()))
    dynamic_pressure_weight: float = eqx.field(static=True, default=1.0)
    acceleration_weight: float = eqx.field(static=True, default=1.0)


class AscentOptimisation(NamedTuple):
    """Result of :func:`optimise_ascent`.

    Attributes:
        problem: the problem with the optimised kick, pitch program (and coasts).
        objective: the augmented objective at every step of the solver, (steps,).
        residuals: the scaled terminal residuals' magnitudes at every multiplier update,
            (outer, 3).
        multipliers: final multiplier estimates of the three terminal conditions.
    """

    problem: AscentProblem
    objective: Array
    residuals: Array
    multipliers: Array


def _get(problem: AscentProblem, free: tuple[str, ...]) -> dict[str, Array]:
    params = {}
    if "kick" in free:
        params["kick"] = problem.guidance.kick_rad / _KICK_SCALE
    if "pitch" in free:
        params["pitch"] = problem.guidance.pitch.values_rad / _PITCH_SCALE
    if "coast" in free:
        params["coast"] = jnp.stack([s.coast_s for s in problem.stages[:-1]]) / _COAST_SCALE
    return params


def _set(problem: AscentProblem, params: dict[str, Array]) -> AscentProblem:
    if "kick" in params:
        problem = eqx.tree_at(lambda p: p.guidance.kick_rad, problem, params["kick"] * _KICK_SCALE)
    if "pitch" in params:
        problem = eqx.tree_at(lambda p: p.guidance.pitch.values_rad, problem, params["pitch"] * _PITCH_SCALE)
    if "coast" in params:
        coasts = jnp.maximum(params["coast"] * _COAST_SCALE, 0.0)
        problem = eqx.tree_at(lambda p: tuple(s.coast_s for s in p.stages[:-1]), problem, tuple(coasts))
    return problem


def terminal_residuals(problem: AscentProblem, target: AscentTarget) -> tuple[Array, Array, Array]:
    """(scaled residuals c (3,), final mass kg, penalty integral) of one flown ascent."""
    problem = eqx.tree_at(lambda p: p.settings, problem, _final_only(problem.settings))
    traj = simulate_ascent(problem)
    y = traj.final_state
    planet = problem.planet
    circular = planet.circular_speed_mps(planet.radius_m + y[H])
    deficit = jnp.maximum(0.0, circular - inertial_speed_mps(y, planet))
    residuals = jnp.stack([
        (y[H] - target.altitude_m) / _H_SCALE,
        (y[GAMMA] - target.flight_path_rad) / _GAMMA_SCALE,
        deficit / _V_SCALE,
    ])
    penalty = target.dynamic_pressure_weight * y[Q_EXCESS] + target.acceleration_weight * y[ACC_EXCESS]
    return residuals, y[MASS], penalty


def _final_only(settings):
    # The optimiser needs only the final state: no dense output to differentiate.
    fields = {f: getattr(settings, f) for f in settings.__dataclass_fields__}
    return type(settings)(**{**fields, "points_per_segment": 0})


def _pack(params: dict[str, Array], free: tuple[str, ...]) -> Array:
    return jnp.concatenate([jnp.atleast_1d(params[name]) for name in FREE_PARAMETERS if name in free])


def _unpack(z: Array, template: dict[str, Array], free: tuple[str, ...]) -> dict[str, Array]:
    out, i = {}, 0
    for name in FREE_PARAMETERS:
        if name in free:
            size = int(jnp.size(template[name]))
            part = z[i:i + size]
            out[name] = part.reshape(jnp.shape(template[name]))
            i += size
    return out


class AscentTargetProblem(AbstractConstrainedProblem):
    """The ascent to a target orbit as a constrained problem: the decision vector is the
    scaled free parameters; the objective ``-m_f/m_ref + penalties`` (and its sum-of-squares
    form ``[1 - m_f/m_ub, sqrt(penalties)]``); the equalities the scaled residuals of
    :func:`terminal_residuals`."""

    problem: AscentProblem
    target: AscentTarget
    start: dict
    mass_reference_kg: Array
    mass_bound_kg: Array
    free: tuple[str, ...] = eqx.field(static=True)

    def initial_z(self) -> Array:
        return _pack(self.start, self.free)

    def num_equalities(self) -> int:
        return 3

    def flown(self, z: Array) -> AscentProblem:
        """The ascent problem with the parameters of ``z``."""
        return _set(self.problem, _unpack(z, self.start, self.free))

    def evaluate(self, z: Array) -> Evaluation:
        c, mass, penalty = terminal_residuals(self.flown(z), self.target)
        positive = penalty > 0
        root = jnp.where(positive, jnp.sqrt(jnp.where(positive, penalty, 1.0)), 0.0)
        ok = jnp.isfinite(mass) & jnp.isfinite(penalty) & jnp.all(jnp.isfinite(c))
        return Evaluation(
            objective=-mass / self.mass_reference_kg + penalty, equalities=c, inequalities=jnp.zeros(0), ok=ok,
            info=None, objective_residuals=jnp.stack([1.0 - mass / self.mass_bound_kg, root]),
        )

    def constraint_names(self) -> list[str]:
        return ["final_altitude", "final_flight_path", "speed_deficit"]


def optimise_ascent(
    problem: AscentProblem,
    target: AscentTarget,
    free: tuple[str, ...] = ("kick", "pitch"),
    method: str = "levenberg_marquardt",
    outer_iterations: int = 8,
    inner_iterations: int = 40,
    penalty_weight: float = 10.0,
    learning_rate: float = 0.02,
) -> AscentOptimisation:
    """Tune ``free`` (a subset of :data:`FREE_PARAMETERS`) so the ascent ends on ``target``
    with the most mass left. See the module docstring for the method; the settings'
    ``cutoff`` should be ``"orbit"``.

    Args:
        method: one of :data:`ASCENT_METHODS` (the inner solver).
        outer_iterations: multiplier updates.
        inner_iterations: inner steps between them (Levenberg–Marquardt: the steps of the
            one least-squares solve between them).
        penalty_weight: the fixed penalty weight.
        learning_rate: Adam's step.
    """
    for name in free:
        if name not in FREE_PARAMETERS:
            raise ValueError(f"free: unknown free parameter {name!r}; expected some of {FREE_PARAMETERS}")
    if method not in ASCENT_METHODS:
        raise ValueError(f"method: expected one of {ASCENT_METHODS}, got {method!r}")
    if problem.settings.cutoff != "orbit":
        raise ValueError("problem.settings.cutoff: optimise_ascent needs 'orbit' (the speed condition is the cut-off event)")
    free = tuple(name for name in FREE_PARAMETERS if name in free)
    last = problem.stages[-1]
    target_problem = AscentTargetProblem(
        problem=problem, target=target, start=_get(problem, free),
        # The mass reference: the last stage's propellant, so the objective is the fraction
        # of it left at cut-off, O(0.1-1); the bound: the most the last stage can keep.
        mass_reference_kg=last.propellant_kg,
        mass_bound_kg=problem.payload_kg + last.dry_mass_kg + last.propellant_kg,
        free=free,
    )
    lm = method == "levenberg_marquardt"
    solver = AugmentedLagrangian(
        method=method, inner_iterations=1 if lm else inner_iterations, least_squares_steps=inner_iterations,
        outer_iterations=outer_iterations, penalty_initial=penalty_weight, penalty_growth=1.0, monotone=True,
        learning_rate=learning_rate, max_linesearch_steps=20, constraint_tolerance=1e-12,
    )
    steps = outer_iterations * (solver.inner_iterations + 1)
    state, records = _run(target_problem, solver, steps)
    columns = solver.history_columns(target_problem)
    lagrangian = records[:, columns.index("lagrangian")]
    outer = records[:, columns.index("outer")]
    # The residuals at each multiplier update: the rows whose next row starts a new outer
    # iteration (and the last row).
    updates = jnp.concatenate([outer[1:] > outer[:-1], jnp.ones(1, bool)])
    violation_columns = [columns.index(f"violation_{n}") for n in target_problem.constraint_names()]
    residuals = records[:, violation_columns][jnp.asarray(updates)]
    return AscentOptimisation(target_problem.flown(state.z), lagrangian, residuals, state.lam)


@eqx.filter_jit
def _run(problem, solver, steps):
    with jax.numpy_dtype_promotion("standard"):  # optax's L-BFGS mixes int32/int64
        return scan_steps(problem, solver, steps)
