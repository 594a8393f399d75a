"""Control schedules: angle of attack and bank angle as functions of time, energy or speed.

A :class:`Schedule` holds node values evenly spaced over a span of its independent
variable and interpolates them piecewise-linearly (``interpolation="linear"``) or by a
C1 cubic Hermite spline whose node slopes are the centred differences of the node
values (``"cubic"``, Catmull–Rom; one-sided differences at the ends); outside the span
the end values are held. The node values are projected onto the bounds (clipped) before
interpolation and the interpolated value is clipped again (a cubic can overshoot between
nodes), so a flown control never leaves them, whatever an optimiser does to the nodes.

The same objects are what the optimiser tunes: the node values and the span are array
leaves. A time schedule with span ``[0, t_f]`` is a schedule in normalised time
``t/t_f`` whose final time ``t_f`` (the leaf ``end``) can be optimised with the nodes.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ..dynamics import H, V
from ..models import Planet, as_float_array, as_float_vector

INDEPENDENT_VARIABLES = ("time", "energy", "speed")
INTERPOLATIONS = ("linear", "cubic")

#: Largest magnitude, rad, accepted for a node value or a finite bound of a
#: :class:`Schedule`: one full turn. A bank, angle of attack or pitch angle never needs
#: more (a bank beyond +-pi is the same attitude; the bounds of a bank are at most
#: +-180 deg), while an angle written in degrees exceeds it as soon as it is above
#: 6.28 deg, which every bank schedule in use and most trim angles are: a value past
#: it is degrees given where radians were expected, and is refused. A small angle in
#: degrees (an angle of attack of 5) cannot be told from radians and is not caught.
MAX_ANGLE_RAD = 2.0 * math.pi


def _concrete(x) -> np.ndarray | None:
    """The value of ``x`` if it is concrete, None for a tracer (under jit, vmap, grad)."""
    try:
        return np.asarray(x)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def specific_energy_J_kg(state: Array, planet: Planet) -> Array:
    """Specific mechanical energy v^2/2 - mu/r of the relative motion, J/kg."""
    return 0.5 * state[V] ** 2 - planet.mu_m3_s2 / (planet.radius_m + state[H])


class Schedule(eqx.Module):
    """One control, interpolated in time (s), energy (J/kg) or relative speed (m/s).

    The node values and bounds are in radians; :meth:`from_degrees` takes degrees. A
    concrete node value or finite bound of magnitude above :data:`MAX_ANGLE_RAD`
    (2 pi: one full turn, which no bank, angle of attack or pitch angle needs) is
    refused with a ``ValueError``: it is almost surely degrees (``Schedule([55., 65.])``
    meant as 55 deg would otherwise fly 55 rad). Traced values (under ``jit``, ``vmap``,
    ``grad``) are not checked.

    Attributes:
        values_rad: node values, rad; one node is a constant control.
        start, end: first and last node in the independent variable (either order:
            an energy or speed span usually decreases along the flight).
        lower_rad, upper_rad: bounds; nodes are clipped onto them.
        independent: ``"time"``, ``"energy"`` or ``"speed"`` (static).
        interpolation: ``"linear"`` (piecewise-linear) or ``"cubic"`` (C1 cubic
            Hermite with centred-difference slopes) (static).
    """

    values_rad: Array
    start: Array
    end: Array
    lower_rad: Array
    upper_rad: Array
    independent: str = eqx.field(static=True)
    interpolation: str = eqx.field(static=True)

    def __init__(
        self,
        values_rad: ArrayLike,
        start: ArrayLike = 0.0,
        end: ArrayLike = 1.0,
        lower_rad: ArrayLike = -jnp.inf,
        upper_rad: ArrayLike = jnp.inf,
        independent: str = "time",
        interpolation: str = "linear",
    ):
        self.values_rad = as_float_vector(values_rad)
        self.start = as_float_array(start)
        self.end = as_float_array(end)
        self.lower_rad = as_float_array(lower_rad)
        self.upper_rad = as_float_array(upper_rad)
        self.independent = independent
        self.interpolation = interpolation

    def __check_init__(self):
        if self.interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, got {self.interpolation!r}")
        if self.independent not in INDEPENDENT_VARIABLES:
            raise ValueError(f"independent must be one of {INDEPENDENT_VARIABLES}, got {self.independent!r}")
        if self.values_rad.ndim != 1:
            raise ValueError("values_rad must be one-dimensional")
        for name in ("values_rad", "lower_rad", "upper_rad"):
            value = _concrete(getattr(self, name))
            if value is None:
                continue
            finite = value[np.isfinite(value)]
            if finite.size and np.max(np.abs(finite)) > MAX_ANGLE_RAD:
                raise ValueError(
                    f"Schedule: {name} must be in radians (|value| <= 2 pi); got {np.max(np.abs(finite)):g}, "
                    "which looks like degrees: use Schedule.from_degrees(...) or convert with numpy.radians"
                )

    @classmethod
    def from_degrees(
        cls,
        values_deg: ArrayLike,
        start: ArrayLike = 0.0,
        end: ArrayLike = 1.0,
        lower_deg: ArrayLike = -jnp.inf,
        upper_deg: ArrayLike = jnp.inf,
        independent: str = "time",
        interpolation: str = "linear",
    ) -> Schedule:
        """The schedule of node values ``values_deg`` and bounds ``lower_deg``,
        ``upper_deg`` in degrees (stored in radians); the other arguments as for
        :class:`Schedule`."""
        return cls(
            jnp.deg2rad(jnp.asarray(values_deg, dtype=float)), start, end,
            jnp.deg2rad(jnp.asarray(lower_deg, dtype=float)), jnp.deg2rad(jnp.asarray(upper_deg, dtype=float)),
            independent, interpolation,
        )

    @property
    def nodes_rad(self) -> Array:
        """The node values projected onto [lower_rad, upper_rad], rad."""
        return jnp.clip(self.values_rad, self.lower_rad, self.upper_rad)

    def __call__(self, s: ArrayLike) -> Array:
        """Control value at ``s`` of the independent variable, rad."""
        nodes = self.nodes_rad
        n = nodes.shape[0]
        if n == 1:
            return nodes[0] * jnp.ones_like(jnp.asarray(s, dtype=float))
        # Fractional node index; clipping holds the end values outside the span.
        x = jnp.clip((s - self.start) / (self.end - self.start), 0.0, 1.0) * (n - 1)
        i = jnp.clip(jnp.floor(x), 0, n - 2).astype(int)
        frac = x - i.astype(x.dtype)
        if self.interpolation == "linear":
            # The clip only removes rounding (an ulp past a bound at a bound node).
            return jnp.clip(nodes[i] + frac * (nodes[i + 1] - nodes[i]), self.lower_rad, self.upper_rad)
        # Cubic Hermite on the unit node spacing; slopes per node index: centred
        # differences inside, one-sided at the ends (Catmull-Rom). C1 in s.
        slopes = jnp.concatenate(
            [(nodes[1:2] - nodes[0:1]), 0.5 * (nodes[2:] - nodes[:-2]), (nodes[-1:] - nodes[-2:-1])]
        )
        f2, f3 = frac * frac, frac * frac * frac
        value = (
            (2.0 * f3 - 3.0 * f2 + 1.0) * nodes[i]
            + (f3 - 2.0 * f2 + frac) * slopes[i]
            + (-2.0 * f3 + 3.0 * f2) * nodes[i + 1]
            + (f3 - f2) * slopes[i + 1]
        )
        # A cubic can overshoot the nodes: project the flown value onto the bounds too.
        return jnp.clip(value, self.lower_rad, self.upper_rad)

    def independent_value(self, t_s: ArrayLike, state: Array, planet: Planet) -> Array:
        """The schedule's independent variable at time ``t_s`` and ``state``."""
        if self.independent == "time":
            return jnp.asarray(t_s, dtype=float)
        if self.independent == "speed":
            return state[V]
        return specific_energy_J_kg(state, planet)


class ControlSchedules(eqx.Module):
    """Angle of attack and bank angle schedules of a trajectory."""

    alpha: Schedule
    bank: Schedule

    def __call__(self, t_s: ArrayLike, state: Array, planet: Planet) -> tuple[Array, Array]:
        """(alpha_rad, sigma_rad) at time ``t_s`` (s) and ``state``."""
        alpha = self.alpha(self.alpha.independent_value(t_s, state, planet))
        bank = self.bank(self.bank.independent_value(t_s, state, planet))
        return alpha, bank


def constant_controls(alpha_rad: ArrayLike = 0.0, bank_rad: ArrayLike = 0.0) -> ControlSchedules:
    """Constant angle of attack and bank, rad."""
    return ControlSchedules(Schedule(alpha_rad), Schedule(bank_rad))
