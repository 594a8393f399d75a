"""Winds: the velocity of the air relative to the rotating planet's surface.

The state's velocity is relative to the rotating planet (DESIGN.md); the atmosphere is
taken to rotate with it, and a wind is the air's own horizontal motion on top of that, as
East and North components that vary with altitude. The aerodynamic forces, the dynamic
pressure, the Mach number and the heat rate all use the air-relative velocity
``v_air = v - w`` (:func:`edla_jax.simulation.flight_condition`).

:class:`WindProfile` interpolates a table of (altitude, East, North) with the
shape-preserving cubic of :func:`edla_jax.models.aero.pchip` (C1 in altitude for the
integrator, never outside the neighbouring table values, differentiable with respect to
the table), holding the end values outside it; one row is a constant wind.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._fields import real_field
from .aero import _concrete, pchip
from .perturbed_atmosphere import catmull_rom

__all__ = ["AbstractWind", "PerturbedWind", "WindProfile"]


class AbstractWind(eqx.Module):
    """A wind field: ``wind(altitude_m) -> (east_mps, north_mps)``."""

    def __call__(self, altitude_m: ArrayLike) -> tuple[Array, Array]:
        raise NotImplementedError


class WindProfile(AbstractWind):
    """East and North wind against geometric altitude (see the module docstring).

    Attributes:
        altitude_m: (n,) strictly increasing altitudes, m (one row: a constant wind).
        east_mps: (n,) eastward wind, m/s (the direction the air moves towards).
        north_mps: (n,) northward wind, m/s.
    """

    altitude_m: Float[Array, " n"] = real_field(vector=True)
    east_mps: Float[Array, " n"] = real_field(vector=True)
    north_mps: Float[Array, " n"] = real_field(vector=True)

    def __check_init__(self):
        n = self.altitude_m.shape[0] if self.altitude_m.ndim == 1 else 0
        if n < 1 or self.east_mps.shape != (n,) or self.north_mps.shape != (n,):
            raise ValueError(f"WindProfile: altitude_m, east_mps and north_mps must be (n,) arrays of one length n >= 1, "
                             f"got {self.altitude_m.shape}, {self.east_mps.shape}, {self.north_mps.shape}")
        nodes = _concrete(self.altitude_m)
        if nodes is not None and np.any(np.diff(nodes) <= 0.0):
            raise ValueError("WindProfile: altitude_m must be strictly increasing")
        for name in ("altitude_m", "east_mps", "north_mps"):
            values = _concrete(getattr(self, name))
            if values is not None and not np.all(np.isfinite(values)):
                raise ValueError(f"WindProfile: {name} must be finite")

    def __call__(self, altitude_m: ArrayLike) -> tuple[Array, Array]:
        h = jnp.asarray(altitude_m, dtype=float)
        flat = jnp.reshape(h, (-1,))
        east = pchip(self.altitude_m, self.east_mps, flat)
        north = pchip(self.altitude_m, self.north_mps, flat)
        return jnp.reshape(east, h.shape), jnp.reshape(north, h.shape)


class PerturbedWind(AbstractWind):
    """``base`` plus an altitude-correlated random profile (for Monte Carlo dispersions):
    East and North perturbations given at nodes ``start_m + k spacing_m`` and interpolated
    between them by the C1 Catmull-Rom spline of
    :class:`~edla_jax.models.PerturbedAtmosphere` (end values held outside). The nodes'
    statistics belong to the dispersion layer.

    Attributes:
        base: the nominal wind.
        east_nodes_mps, north_nodes_mps: (n,) the perturbation at the nodes, m/s.
        start_m, spacing_m: the first node's altitude and the node spacing, m.
    """

    base: AbstractWind
    east_nodes_mps: Float[Array, " n"] = real_field((0.0, 0.0), vector=True)
    north_nodes_mps: Float[Array, " n"] = real_field((0.0, 0.0), vector=True)
    start_m: Float[Array, ""] = real_field(0.0)
    spacing_m: Float[Array, ""] = real_field(1.0e5)

    def __call__(self, altitude_m: ArrayLike) -> tuple[Array, Array]:
        h = jnp.asarray(altitude_m, dtype=float)
        east, north = self.base(h)
        return (east + catmull_rom(self.east_nodes_mps, self.start_m, self.spacing_m, h),
                north + catmull_rom(self.north_nodes_mps, self.start_m, self.spacing_m, h))
