"""The classical fourth-order Runge–Kutta method: one tableau, used by every fixed-step loop.

The fixed-step integrators of the project (the batch integrator of a dispersion, the
optimiser's single-shooting transcription, the short propagations that locate peaks
between save points) all take their steps from :data:`RK4`, as every explicit method of
diffrax is one Butcher tableau on one base class. The coefficients are kept as fractions
``(numerator, denominator)``: a weight is applied as ``dt * numerator / denominator``, so
``dt/6`` is one correctly rounded division and not ``dt`` times a rounded ``1/6``.

:func:`rk4_step` works on any pytree state (an array, or a tuple of scalars: the batch
integrator carries its state as scalars so that a vmapped batch vectorises per
component). :func:`stage_coefficients` gives the same tableau as per-stage arrays for
loops that take one stage per pass (the optimiser's transcription, the batch integrator's
step and the peak propagation, whose loop bodies then hold one copy of the equations of
motion).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["RK4", "ButcherTableau", "rk4_step", "rk4_step_with_rate", "rk4_steps", "stage_coefficients"]

Fraction = tuple[int, int]


class ButcherTableau(NamedTuple):
    """An explicit Runge–Kutta method: ``k_i = f(t + c_i dt, y + dt sum_j a_ij k_j)``,
    ``y_next = y + dt sum_i b_i k_i``; every coefficient a fraction ``(num, den)``."""

    c: tuple[Fraction, ...]
    a: tuple[tuple[Fraction, ...], ...]
    b: tuple[Fraction, ...]
    order: int


#: Kutta's classical fourth-order method (Hairer, Nørsett & Wanner, *Solving Ordinary
#: Differential Equations I*, Table 1.2).
RK4 = ButcherTableau(
    c=((0, 1), (1, 2), (1, 2), (1, 1)),
    a=((), ((1, 2),), ((0, 1), (1, 2)), ((0, 1), (0, 1), (1, 1))),
    b=((1, 6), (1, 3), (1, 3), (1, 6)),
    order=4,
)


def _scaled(dt, fraction: Fraction):
    num, den = fraction
    if num == 0:
        return None
    if den == 1:
        return dt * num if num != 1 else dt
    return dt * num / den if num != 1 else dt / den


def _combine(y, terms):
    """``y + sum_j w_j k_j`` leaf by leaf (``terms``: (w_j, k_j) with w_j not None)."""
    if not terms:
        return y
    weights = [w for w, _ in terms]
    slopes = [k for _, k in terms]

    def leaf(y_leaf, *k_leaves):
        out = y_leaf
        for w, k in zip(weights, k_leaves):
            out = out + w * k
        return out

    return jax.tree.map(leaf, y, *slopes)


def rk4_step(vector_field: Callable[[Any, Any], Any], t, y, dt, k1=None, tableau: ButcherTableau = RK4):
    """One step of ``dy/dt = vector_field(t, y)`` from ``(t, y)`` over ``dt``.

    Args:
        vector_field: ``f(t, y) -> dy/dt`` with the pytree structure of ``y``.
        t: time at the start of the step (any unit, consistent with ``dt``).
        y: state, any pytree of arrays.
        dt: step (may be negative, to step backwards).
        k1: ``f(t, y)`` if the caller has it already (the first-same-as-last reuse of a
            loop that evaluates the rate at every step point anyway).

    Returns:
        The state at ``t + dt``.
    """
    slopes = [vector_field(t, y) if k1 is None else k1]
    for i in range(1, len(tableau.c)):
        terms = [(_scaled(dt, a), slopes[j]) for j, a in enumerate(tableau.a[i])]
        y_i = _combine(y, [(w, k) for w, k in terms if w is not None])
        c = _scaled(dt, tableau.c[i])
        slopes.append(vector_field(t if c is None else t + c, y_i))
    terms = [(_scaled(dt, b), k) for b, k in zip(tableau.b, slopes)]
    return _combine(y, [(w, k) for w, k in terms if w is not None])


class StageCoefficients(NamedTuple):
    """A tableau whose stage i reads only stage i-1, as per-stage numbers.

    Stage i is evaluated at ``y + input_fraction[i] dt k_{i-1}`` (time
    ``t + input_fraction[i] dt``); the step is ``y + dt sum_i weight[i] k_i`` with
    ``weight[i] = weight_numerator[i] / weight_denominator``.
    """

    input_fraction: np.ndarray
    weight_numerator: np.ndarray
    weight_denominator: float


def stage_coefficients(tableau: ButcherTableau = RK4) -> StageCoefficients:
    """The per-stage form of a tableau whose ``a`` has only its sub-diagonal (RK4's
    does): what a loop taking one stage per pass needs."""
    stages = len(tableau.c)
    fractions = [0.0]
    for i in range(1, stages):
        row = tableau.a[i]
        if any(num != 0 for num, _ in row[:-1]) or row[-1][0] * tableau.c[i][1] * 1.0 != tableau.c[i][0] * row[-1][1]:
            raise ValueError("stage_coefficients needs a tableau whose stage i reads stage i-1 only (a_ij = 0, j < i-1; c_i = a_i,i-1)")
        num, den = row[-1]
        fractions.append(num / den)
    denominator = int(np.lcm.reduce([den for _, den in tableau.b]))
    numerators = np.asarray([num * denominator // den for num, den in tableau.b], dtype=float)
    return StageCoefficients(np.asarray(fractions, dtype=float), numerators, float(denominator))


def rk4_steps(vector_field: Callable[[Any, Any], Any], t0, y0, dt, steps: int):
    """The state after ``steps`` classical RK4 steps of ``dy/dt = vector_field(t, y)`` from
    ``(t0, y0)`` (``y0`` an array; ``dt`` may be negative or traced), as a loop taking one
    stage per pass (:func:`stage_coefficients`): the program holds one copy of the vector
    field, where :func:`rk4_step` in a loop holds four. The same steps as
    :func:`rk4_step`'s, to rounding (the stage weights are summed before they are scaled
    by ``dt / 6``). For short propagations inside a larger program (a peak's neighbourhood,
    a save interval), where the program's size matters more than the loop's overhead."""
    stages = stage_coefficients()
    fractions = jnp.asarray(stages.input_fraction)
    weights = jnp.asarray(stages.weight_numerator)
    count = len(stages.input_fraction)

    def stage(i, carry):
        y, acc, k = carry
        s = i % count
        c = fractions[s] * dt
        k = vector_field(t0 + (i // count) * dt + c, y + c * k)
        acc = acc + weights[s] * k
        last = s == count - 1
        return jnp.where(last, y + (dt / stages.weight_denominator) * acc, y), jnp.where(last, 0.0, acc), k

    zero = jnp.zeros_like(y0)
    return jax.lax.fori_loop(0, count * steps, stage, (y0, zero, zero))[0]


def rk4_step_with_rate(vector_field: Callable[[Any, Any], tuple[Any, Any]], t, y, dt, at_start: tuple[Any, Any]):
    """One classical RK4 step from ``(t, y)`` over ``dt`` and the vector field at its end,
    as a loop of four passes with one evaluation of ``vector_field`` each: stages 2 to 4,
    then the end point (the next step's first stage, first same as last). The program
    holds one copy of the vector field, where :func:`rk4_step` followed by the end point's
    evaluation holds four. The step is :func:`rk4_step`'s to rounding (the stage weights
    are summed before they are scaled by ``dt / 6``).

    Args:
        vector_field: ``f(t, y) -> (dy/dt, aux)``: the rate, with the pytree structure of
            ``y`` (any pytree of arrays), and any pytree of quantities computed with it.
        t, y, dt: the step's start and length (``dt`` may be negative).
        at_start: ``vector_field(t, y)``, which the caller has from the previous step.
            Only its rate enters the step; its ``aux`` sets the structure the loop
            carries.

    Returns:
        ``(y_next, vector_field(t + dt, y_next))``.
    """
    stages = stage_coefficients()
    count = len(stages.input_fraction)
    # Pass p evaluates stage p + 2 (p < count - 1) from y + c dt k_prev, then the end
    # point, y + dt / denominator * sum_i weight_i k_i.
    fractions = jnp.asarray(np.append(stages.input_fraction[1:], 1.0))
    weights = jnp.asarray(np.append(stages.weight_numerator[1:], 0.0))
    scale = dt / stages.weight_denominator
    k1, aux1 = at_start

    def one_pass(p, carry):
        k, acc, _ = carry
        c = fractions[p] * dt
        end = p == count - 1
        y_p = jax.tree.map(lambda y_, k_, a_: jnp.where(end, y_ + scale * a_, y_ + c * k_), y, k, acc)
        k, aux = vector_field(t + c, y_p)
        acc = jax.tree.map(lambda a_, k_: a_ + weights[p] * k_, acc, k)
        return k, acc, (y_p, aux)

    acc1 = jax.tree.map(lambda k_: stages.weight_numerator[0] * k_, k1)
    k_end, _, (y_end, aux_end) = jax.lax.fori_loop(0, count, one_pass, (k1, acc1, (y, aux1)))
    return y_end, (k_end, aux_end)
