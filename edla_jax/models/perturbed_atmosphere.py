"""Random, altitude-correlated density perturbations (for Monte Carlo dispersions).

A real atmosphere departs from its model by a few to tens of per cent, and the departure
is correlated over a vertical distance of a few kilometres (density "waves"); a constant
factor misses that a vehicle can meet a dense layer at one altitude and a thin one
below. :class:`PerturbedAtmosphere` multiplies the density (and pressure) of any model by

    rho(h) = rho_model(h) * scale * exp(delta(h)),

where ``delta`` is a smooth random profile: its values on an altitude grid are a
zero-mean Gaussian vector with covariance ``sigma^2 exp(-(h_i - h_j)^2 / (2 L^2))`` (a
squared-exponential kernel of correlation length L), interpolated between the nodes by
a cubic Hermite (Catmull–Rom) spline, so ``delta`` is C^1 in altitude and differentiable
with respect to its node values. ``delta`` is log-normal in the density: the median
density is the model's, the standard deviation of ``log rho`` is ``sigma`` at every node.
Outside the grid the end values are held.

Temperature and speed of sound are the model's (a density perturbation at constant T;
the pressure follows p = rho R T, i.e. scales with the density). The statistics of the
node values (their covariance and how samples are drawn) belong to the dispersion layer
(:class:`edla_jax.dispersion.DensityProfileModel`).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._fields import real_field
from .atmosphere import AbstractAtmosphere, AtmosphereState

__all__ = ["PerturbedAtmosphere", "catmull_rom"]


def catmull_rom(nodes: Array, x0: Array, dx: Array, x: Array) -> Array:
    """C^1 cubic Hermite interpolation of ``nodes`` (values at ``x0 + k dx``) at ``x``.

    Tangents by central differences (one-sided at the ends); end values held outside.
    """
    n = nodes.shape[0]
    s = jnp.clip((x - x0) / dx, 0.0, n - 1.0)
    i = jnp.clip(jnp.floor(s), 0, n - 2).astype(int)
    u = s - i.astype(s.dtype)
    p0 = nodes[jnp.maximum(i - 1, 0)]
    p1 = nodes[i]
    p2 = nodes[i + 1]
    p3 = nodes[jnp.minimum(i + 2, n - 1)]
    # Central-difference slopes in units of one node spacing; at the ends the one-sided
    # difference (i-1 or i+2 clamped) halves the slope, which keeps it C^1 and bounded.
    m1 = 0.5 * (p2 - p0)
    m2 = 0.5 * (p3 - p1)
    u2, u3 = u * u, u * u * u
    return (2 * u3 - 3 * u2 + 1) * p1 + (u3 - 2 * u2 + u) * m1 + (-2 * u3 + 3 * u2) * p2 + (u3 - u2) * m2


class PerturbedAtmosphere(AbstractAtmosphere):
    """``base`` with its density multiplied by ``scale * exp(delta(h))``.

    Attributes:
        base: the nominal atmosphere model.
        scale: constant density factor (dimensionless, > 0); 1 is nominal.
        log_density_nodes: ``delta`` at altitudes ``start_m + k spacing_m``
            (dimensionless; natural log of the density ratio).
        start_m, spacing_m: first node altitude and node spacing, m.
    """

    base: AbstractAtmosphere
    scale: Float[Array, ""] = real_field(1.0)
    log_density_nodes: Float[Array, " n"] = real_field((0.0, 0.0), vector=True)
    start_m: Float[Array, ""] = real_field(0.0)
    spacing_m: Float[Array, ""] = real_field(1.0e5)

    def log_density_ratio(self, altitude_m: ArrayLike) -> Array:
        """``delta(h)``: the natural log of the density ratio at ``altitude_m`` (m)."""
        h = jnp.asarray(altitude_m, dtype=float)
        return catmull_rom(self.log_density_nodes, self.start_m, self.spacing_m, h)

    def log_density_kg_m3(self, altitude_m: ArrayLike) -> Array:
        return self.base.log_density_kg_m3(altitude_m) + jnp.log(self.scale) + self.log_density_ratio(altitude_m)

    def __call__(self, altitude_m: ArrayLike) -> AtmosphereState:
        air = self.base(altitude_m)
        # The density through the logarithms (one exp for the base model's and the
        # perturbation's factors together); the pressure scales with it at the base's T.
        density = jnp.exp(self.log_density_kg_m3(altitude_m))
        return AtmosphereState(
            temperature_K=air.temperature_K,
            pressure_Pa=air.pressure_Pa * (density / air.density_kg_m3),
            density_kg_m3=density,
            speed_of_sound_mps=air.speed_of_sound_mps,
        )
