"""Stagnation-point convective heat rate models (lecture notes §2.3, §2.7).

Every model maps ``(density_kg_m3, speed_mps, alpha_rad, circular_speed_mps)`` (any
broadcastable shapes) to the stagnation-point heat rate in W/m^2; the heat load is
its time integral, Q = ∫ q dt (J/m^2), accumulated by the simulation.

All models are finite, with finite gradients, in vacuum (density 0) and at rest
(speed 0): fractional powers of zero use a "double where" so that their derivative
at 0 is 0 instead of inf/NaN (the heat rate there is 0 and is flat to first order
whenever the exponent exceeds 1; for the density exponent 1/2 the one-sided slope is
infinite, and 0 is the only finite choice that keeps gradients of a trajectory that
starts in vacuum usable).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._fields import real_field
from .constants import BTU_FT2_S_TO_W_M2, FT_M, RAD_DEG, SLUG_FT3_KG_M3

__all__ = [
    "AbstractHeating",
    "SuttonGraves",
    "Chapman",
    "PolynomialAlpha",
    "NoHeating",
    "ScaledHeating",
    "SUTTON_GRAVES_K_EARTH",
    "SUTTON_GRAVES_K_MARS",
    "safe_power",
    "safe_sqrt",
]

# Sutton & Graves (1971) constants for the stagnation-point heat rate
# q = k sqrt(rho/Rn) v^3 in SI (q in W/m^2, rho in kg/m^3, Rn in m, v in m/s), so
# k is in kg^0.5/m (W/m^2 / ((kg/m^3 / m)^0.5 (m/s)^3) = kg^0.5 m^-1).
SUTTON_GRAVES_K_EARTH = 1.7415e-4  # air
SUTTON_GRAVES_K_MARS = 1.9027e-4  # CO2-N2 Mars atmosphere


def safe_power(x: ArrayLike, p: ArrayLike) -> Array:
    """x**p for x > 0, and 0 for x <= 0, with zero (not NaN/inf) gradients at x <= 0.

    The inner where keeps the primal of the unused branch finite (1**p = 1), so the
    outer where's zero cotangent is not multiplied by inf (p x^(p-1) or log x at 0).
    Meant for p > 0 (then x**p -> 0 as x -> 0+).
    """
    x = jnp.asarray(x, dtype=float)
    positive = x > 0
    x_safe = jnp.where(positive, x, 1.0)
    return jnp.where(positive, x_safe**p, 0.0)


def safe_sqrt(x: ArrayLike) -> Array:
    """sqrt(x) for x > 0, 0 otherwise, with gradient 0 (not inf) at x = 0."""
    x = jnp.asarray(x, dtype=float)
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


class AbstractHeating(eqx.Module):
    """Interface of the heat rate models."""

    @abc.abstractmethod
    def __call__(
        self,
        density_kg_m3: ArrayLike,
        speed_mps: ArrayLike,
        alpha_rad: ArrayLike,
        circular_speed_mps: ArrayLike,
    ) -> Array:
        """Stagnation-point convective heat rate, W/m^2.

        Args:
            density_kg_m3: free-stream density, kg/m^3 (>= 0; 0 in vacuum).
            speed_mps: speed relative to the atmosphere, m/s.
            alpha_rad: angle of attack, rad (used by alpha-dependent fits).
            circular_speed_mps: local circular speed sqrt(g r), m/s (the reference
                speed of the Chapman form, §2.3).

        Returns:
            heat rate, W/m^2, of the broadcast shape of the inputs.
        """


def _broadcast(*args: ArrayLike) -> tuple[int, ...]:
    return jnp.broadcast_shapes(*(jnp.shape(a) for a in args))


class SuttonGraves(AbstractHeating):
    """Sutton–Graves stagnation-point heat rate q = k sqrt(rho / Rn) v^3.

    Sutton, K. & Graves, R. A., NASA TR R-376 (1971); DESIGN.md "Conventions".

    Attributes:
        k: Sutton–Graves constant, kg^0.5/m (``SUTTON_GRAVES_K_EARTH`` = 1.7415e-4,
            ``SUTTON_GRAVES_K_MARS`` = 1.9027e-4).
        nose_radius_m: nose (stagnation-point) radius of curvature Rn, m.
    """

    k: Float[Array, ""] = real_field(SUTTON_GRAVES_K_EARTH)
    nose_radius_m: Float[Array, ""] = real_field(1.0)

    def __call__(self, density_kg_m3, speed_mps, alpha_rad, circular_speed_mps) -> Array:
        shape = _broadcast(density_kg_m3, speed_mps, alpha_rad, circular_speed_mps)
        v = jnp.asarray(speed_mps, dtype=float)
        q = self.k * safe_sqrt(jnp.asarray(density_kg_m3, dtype=float) / self.nose_radius_m) * v**3
        return jnp.broadcast_to(q, shape)


class Chapman(AbstractHeating):
    """Chapman's stagnation-point heat rate in the form of lecture notes §2.3.

    ``q = K / sqrt(Rn) * (rho / rho_ref)^n * (v / v_c)^m``, with v_c = sqrt(g r) the
    local circular speed (§2.3, "Heat flux and heat absorbed"; laminar boundary layer:
    n = 1/2, m = 3).

    Unit of K: (rho/rho_ref)^n and (v/v_c)^m are dimensionless, so
    [K] = [q] [Rn]^(1/2) = W m^-2 m^(1/2) = W m^-3/2 (= kg m^1/2 s^-3). K is the heat
    rate of a 1 m nose radius at density rho_ref and circular speed. With n = 1/2,
    m = 3 the model equals Sutton–Graves with ``K = k sqrt(rho_ref) v_c^3`` (for a
    fixed v_c).

    Attributes:
        K: heat rate coefficient, W m^-3/2.
        n: density exponent (1/2 laminar).
        m: speed exponent (3).
        nose_radius_m: nose radius Rn, m.
        rho_ref_kg_m3: reference density rho_ref (the notes' rho_0, e.g. sea level), kg/m^3.
    """

    K: Float[Array, ""] = real_field()
    n: Float[Array, ""] = real_field(0.5)
    m: Float[Array, ""] = real_field(3.0)
    nose_radius_m: Float[Array, ""] = real_field(1.0)
    rho_ref_kg_m3: Float[Array, ""] = real_field(1.225)

    def __call__(self, density_kg_m3, speed_mps, alpha_rad, circular_speed_mps) -> Array:
        shape = _broadcast(density_kg_m3, speed_mps, alpha_rad, circular_speed_mps)
        density_ratio = jnp.asarray(density_kg_m3, dtype=float) / self.rho_ref_kg_m3
        speed_ratio = jnp.asarray(speed_mps, dtype=float) / jnp.asarray(circular_speed_mps, dtype=float)
        q = (
            self.K
            / jnp.sqrt(self.nose_radius_m)
            * safe_power(density_ratio, self.n)
            * safe_power(speed_ratio, self.m)
        )
        return jnp.broadcast_to(q, shape)


class PolynomialAlpha(AbstractHeating):
    """Space Shuttle heat rate of Betts, *Practical Methods for Optimal Control*, Example 6.1.

    In English units (q in BTU/ft^2/s, rho in slug/ft^3, v in ft/s, alpha_hat in deg):
    ``q = (c0 + c1 a + c2 a^2 + c3 a^3) * coefficient * rho^density_exponent
    * (speed_scale_fps * v)^speed_exponent``, with the default constants of that
    example. The SI inputs are converted to
    English units inside and the result is returned in W/m^2
    (1 BTU/ft^2/s = ``BTU_FT2_S_TO_W_M2`` = 11356.53 W/m^2).

    Attributes:
        alpha_coefficients: (n,) c_k of alpha_hat^k (alpha in degrees), lowest first.
        coefficient: 17700, BTU ft^-2 s^-1 (slug/ft^3)^-density_exponent.
        density_exponent: 0.5.
        speed_exponent: 3.07.
        speed_scale_fps: 1e-4, (ft/s)^-1: the speed enters as 1e-4 v[ft/s].
    """

    alpha_coefficients: Float[Array, " n"] = real_field((1.0672181, -0.19213774e-1, 0.21286289e-3, -0.10117249e-5), vector=True)
    coefficient: Float[Array, ""] = real_field(17700.0)
    density_exponent: Float[Array, ""] = real_field(0.5)
    speed_exponent: Float[Array, ""] = real_field(3.07)
    speed_scale_fps: Float[Array, ""] = real_field(1e-4)

    def __check_init__(self):
        if self.alpha_coefficients.ndim != 1 or self.alpha_coefficients.shape[0] == 0:
            raise ValueError("PolynomialAlpha: alpha_coefficients must be a non-empty 1-D sequence")

    def __call__(self, density_kg_m3, speed_mps, alpha_rad, circular_speed_mps) -> Array:
        shape = _broadcast(density_kg_m3, speed_mps, alpha_rad, circular_speed_mps)
        rho_slug_ft3 = jnp.asarray(density_kg_m3, dtype=float) / SLUG_FT3_KG_M3
        v_fps = jnp.asarray(speed_mps, dtype=float) / FT_M
        alpha_hat = jnp.asarray(alpha_rad, dtype=float) * RAD_DEG
        q_alpha = jnp.zeros_like(alpha_hat) + self.alpha_coefficients[-1]
        for c in self.alpha_coefficients[-2::-1]:
            q_alpha = q_alpha * alpha_hat + c
        q_rho_v = (
            self.coefficient
            * safe_power(rho_slug_ft3, self.density_exponent)
            * safe_power(self.speed_scale_fps * v_fps, self.speed_exponent)
        )
        return jnp.broadcast_to(q_alpha * q_rho_v * BTU_FT2_S_TO_W_M2, shape)


class NoHeating(AbstractHeating):
    """No heating model: the heat rate is identically 0 W/m^2."""

    def __call__(self, density_kg_m3, speed_mps, alpha_rad, circular_speed_mps) -> Array:
        shape = _broadcast(density_kg_m3, speed_mps, alpha_rad, circular_speed_mps)
        return jnp.zeros(shape, dtype=jnp.result_type(float))


class ScaledHeating(AbstractHeating):
    """``base`` with its heat rate multiplied by a constant factor (model uncertainty).

    Attributes:
        base: the nominal model.
        scale: dimensionless factor on the heat rate (1: nominal).
    """

    base: AbstractHeating
    scale: Float[Array, ""] = real_field(1.0)

    def __call__(self, density_kg_m3, speed_mps, alpha_rad, circular_speed_mps) -> Array:
        return self.scale * self.base(density_kg_m3, speed_mps, alpha_rad, circular_speed_mps)
