"""Aerodynamic coefficients: lift and drag coefficients as functions of (alpha, Mach).

Forces follow as L = q S CL, D = q S CD with q = rho v^2 / 2 (lecture notes §1.3.3,
"Aerodynamic forces"). Every model takes the angle of attack in radians (the project's
internal unit) and the Mach number, both of any (broadcastable) shape, and returns
``(lift_coefficient, drag_coefficient)`` of the broadcast shape.

Models:

- :class:`ConstantAero` — fixed CL, CD (capsules flown at trim, e.g. Apollo, MSL).
- :class:`PolynomialAero` — polynomials in the angle of attack in *degrees*, e.g. the
  Space Shuttle of Betts, *Practical Methods for Optimal Control*, Example 6.1:
  CL = a0 + a1 alpha_hat, CD = b0 + b1 alpha_hat + b2 alpha_hat^2.
- :class:`TableAero` — a table over (alpha in degrees, Mach), interpolated separably
  by a shape-preserving C1 cubic (PCHIP, Fritsch & Carlson, SIAM J. Numer. Anal. 17(2),
  1980: it never leaves the range of the two data points around it), or by name by the
  finite-difference C1 cubic Hermite interpolant (exact for quadratics, but it
  overshoots next to a steep change: a drag rise); a table with a single alpha (or a
  single Mach) is a 1-D interpolation in the other variable (Stardust: CD vs Mach).
- :class:`ScaledAero` — any model with its coefficients multiplied by constant factors
  (aerodynamic uncertainty, the dispersible factors of a Monte Carlo).
"""

from __future__ import annotations

import abc

import equinox as eqx
import interpax
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..names import TABLE_INTERPOLATIONS  # the configs check it without JAX
from ._fields import real_field
from .constants import RAD_DEG

__all__ = ["TABLE_INTERPOLATIONS", "AbstractAero", "ConstantAero", "PolynomialAero", "ScaledAero", "TableAero",
           "hermite_weights", "pchip"]



class AbstractAero(eqx.Module):
    """Interface of the aerodynamic models."""

    @abc.abstractmethod
    def __call__(self, alpha_rad: ArrayLike, mach: ArrayLike) -> tuple[Array, Array]:
        """Lift and drag coefficients (dimensionless).

        Args:
            alpha_rad: angle of attack, rad (any shape).
            mach: Mach number, dimensionless (shape broadcastable with ``alpha_rad``).

        Returns:
            ``(lift_coefficient, drag_coefficient)``, arrays of the broadcast shape.
        """


def _broadcast_shape(alpha_rad: ArrayLike, mach: ArrayLike) -> tuple[int, ...]:
    return jnp.broadcast_shapes(jnp.shape(alpha_rad), jnp.shape(mach))


class ConstantAero(AbstractAero):
    """Constant lift and drag coefficients, independent of alpha and Mach.

    Attributes:
        lift_coefficient: CL, dimensionless.
        drag_coefficient: CD, dimensionless.
    """

    lift_coefficient: Float[Array, ""] = real_field()
    drag_coefficient: Float[Array, ""] = real_field()

    def __check_init__(self):
        if self.lift_coefficient.shape != () or self.drag_coefficient.shape != ():
            raise ValueError("ConstantAero: lift_coefficient and drag_coefficient must be scalars")

    def __call__(self, alpha_rad: ArrayLike, mach: ArrayLike) -> tuple[Array, Array]:
        shape = _broadcast_shape(alpha_rad, mach)
        return (
            jnp.broadcast_to(self.lift_coefficient, shape),
            jnp.broadcast_to(self.drag_coefficient, shape),
        )


def _polyval_low_first(coefficients: Array, x: Array) -> Array:
    """sum_k c_k x^k by Horner's rule, coefficients lowest power first."""
    result = jnp.zeros_like(x) + coefficients[-1]
    for c in coefficients[-2::-1]:
        result = result * x + c
    return result


class PolynomialAero(AbstractAero):
    """Coefficients polynomial in the angle of attack in degrees, independent of Mach.

    ``CL = sum_k lift_coefficients[k] * alpha_deg**k`` (lowest power first), likewise CD.
    Degrees because the published fits (Betts Example 6.1, the Shuttle) are in degrees:
    the Shuttle is ``PolynomialAero([-0.20704, 0.029244], [0.07854, -0.61592e-2, 0.621408e-3])``.

    Attributes:
        lift_coefficients: (n_lift,) coefficients of alpha_deg^k in CL, per degree^k.
        drag_coefficients: (n_drag,) coefficients of alpha_deg^k in CD, per degree^k.
    """

    lift_coefficients: Float[Array, " n_lift"] = real_field(vector=True)
    drag_coefficients: Float[Array, " n_drag"] = real_field(vector=True)

    def __check_init__(self):
        for name in ("lift_coefficients", "drag_coefficients"):
            c = getattr(self, name)
            if c.ndim != 1 or c.shape[0] == 0:
                raise ValueError(f"PolynomialAero: {name} must be a non-empty 1-D sequence, got shape {c.shape}")

    def __call__(self, alpha_rad: ArrayLike, mach: ArrayLike) -> tuple[Array, Array]:
        shape = _broadcast_shape(alpha_rad, mach)
        alpha_deg = jnp.broadcast_to(jnp.asarray(alpha_rad, dtype=float) * RAD_DEG, shape)
        return (
            _polyval_low_first(self.lift_coefficients, alpha_deg),
            _polyval_low_first(self.drag_coefficients, alpha_deg),
        )


def _tangent_matrix(x: Array) -> Array:
    """Matrix D with ``tangents = D @ y`` for the finite-difference cubic Hermite interpolant.

    Interior node i: the slope at x_i of the parabola through nodes i-1, i, i+1,
    ``m_i = (h_i d_{i-1} + h_{i-1} d_i) / (h_{i-1} + h_i)`` with h_i = x_{i+1} - x_i and
    d_i = (y_{i+1} - y_i)/h_i (the Catmull-Rom tangent generalised to non-uniform grids).
    End nodes: the slope of the parabola through the first (last) three nodes,
    ``m_0 = ((2 h_0 + h_1) d_0 - h_0 d_1) / (h_0 + h_1)``. The tangents are then exact for
    quadratics, so the interpolant reproduces any quadratic exactly and a cubic to
    O(h^3). Two nodes: both tangents are the chord slope (linear interpolation).
    The tangents are linear in y, which makes the whole interpolant linear in the table.
    """
    n = x.shape[0]
    h = jnp.diff(x)  # (n-1,)
    # Divided differences as a matrix: d = Dd @ y, shape (n-1, n).
    eye = jnp.eye(n, dtype=x.dtype)
    dd = (eye[1:] - eye[:-1]) / h[:, None]
    if n == 2:
        return jnp.stack([dd[0], dd[0]])
    first = ((2 * h[0] + h[1]) * dd[0] - h[0] * dd[1]) / (h[0] + h[1])
    hl, hr = h[:-1], h[1:]  # left and right interval of interior nodes 1..n-2
    interior = (hr[:, None] * dd[:-1] + hl[:, None] * dd[1:]) / (hl + hr)[:, None]
    last = ((2 * h[-1] + h[-2]) * dd[-1] - h[-1] * dd[-2]) / (h[-1] + h[-2])
    return jnp.concatenate([first[None], interior, last[None]], axis=0)


def hermite_weights(x_nodes: ArrayLike, x: ArrayLike) -> Array:
    """Weights w(x), shape ``x.shape + (n,)``, with interpolant ``p(x) = w(x) @ y``.

    The C1 piecewise-cubic Hermite interpolant of nodes (x_nodes, y) with the tangents
    of :func:`_tangent_matrix`; ``x`` outside [x_0, x_{n-1}] is clamped, i.e. the edge
    value is held (zero slope outside). ``n = 1`` gives the weight 1 (a constant).
    Differentiable with respect to ``x`` and ``x_nodes``.
    """
    x_nodes = jnp.asarray(x_nodes, dtype=float)
    x = jnp.asarray(x, dtype=float)
    n = x_nodes.shape[0]
    if n == 1:
        return jnp.ones(x.shape + (1,), dtype=x_nodes.dtype)
    xc = _held(x_nodes, x)
    i = jnp.clip(jnp.searchsorted(x_nodes, xc, side="right") - 1, 0, n - 2)
    x0, x1 = x_nodes[i], x_nodes[i + 1]
    h = x1 - x0
    t = (xc - x0) / h
    t2, t3 = t * t, t * t * t
    h00 = 2 * t3 - 3 * t2 + 1
    h10 = t3 - 2 * t2 + t
    h01 = -2 * t3 + 3 * t2
    h11 = t3 - t2
    tangents = _tangent_matrix(x_nodes)  # (n, n)
    eye = jnp.eye(n, dtype=x_nodes.dtype)
    return (
        h00[..., None] * eye[i]
        + h01[..., None] * eye[i + 1]
        + (h * h10)[..., None] * tangents[i]
        + (h * h11)[..., None] * tangents[i + 1]
    )


def _held(x_nodes: Array, x: Array) -> Array:
    """``x`` clamped to the nodes' range with ``where`` (not clip), so that exactly at an
    end node the slope is the interpolant's own rather than halved by the tie rule of
    min/max."""
    return jnp.where(x < x_nodes[0], x_nodes[0], jnp.where(x > x_nodes[-1], x_nodes[-1], x))


def pchip(x_nodes: ArrayLike, values: ArrayLike, x: ArrayLike) -> Array:
    """The shape-preserving piecewise-cubic Hermite interpolant (PCHIP) at ``x``.

    Fritsch & Carlson (1980) tangents as in Fritsch & Butland (1984) and SciPy's
    ``PchipInterpolator`` (here by :func:`interpax.interp1d`, ``method="monotonic"``):
    zero at a local extremum of the data, else a weighted harmonic mean of the two
    secants, so that on every interval the interpolant stays within the two data values
    and is monotone where they are; C1. Outside the nodes the edge value is held.

    Args:
        x_nodes: (n,) strictly increasing nodes.
        values: (n,) data.
        x: (q,) query points.

    Returns:
        (q,) interpolated values. ``n = 1`` gives the one value everywhere.
    """
    x_nodes = jnp.asarray(x_nodes, dtype=float)
    values = jnp.asarray(values, dtype=float)
    x = jnp.asarray(x, dtype=float)
    if x_nodes.shape[0] == 1:
        return jnp.broadcast_to(values[0], x.shape)
    # interpax broadcasts arrays of unequal rank and mixes integer and float arrays
    # inside; allow both there whatever the caller's promotion settings.
    with jax.numpy_rank_promotion("allow"), jax.numpy_dtype_promotion("standard"):
        return interpax.interp1d(_held(x_nodes, x), x_nodes, values, method="monotonic", extrap=True)


def _concrete(a: Array) -> np.ndarray | None:
    """The value of ``a`` if it is concrete (not traced), else None."""
    try:
        return np.asarray(a)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


class TableAero(AbstractAero):
    """Lift and drag coefficients tabulated over (alpha in degrees, Mach).

    Interpolation is separable, first along Mach in every alpha row, then along alpha:

    * ``"pchip"`` (default): the shape-preserving cubic of :func:`pchip` in each
      direction. Within a cell of the table a coefficient stays within the range of the
      cell's four corners (each 1-D pass stays within its two data values), and is
      monotone along a row or column where the data are; it is C1 in alpha and Mach
      and piecewise smooth in the table data.
    * ``"hermite"``: ``C(alpha, M) = w_alpha(alpha_deg) @ table @ w_mach(M)`` with the
      weights of :func:`hermite_weights` (finite-difference tangents on a non-uniform
      grid: exact for quadratics, O(h^3) for smooth data), C1 and linear in the table
      data; next to a steep change it overshoots (the Saturn V drag table, 0.30 at
      Mach 0 and 0.35 at Mach 0.8 before the transonic rise, gives 0.175 at Mach 0.4).

    A table with one alpha row (``n_alpha = 1``) is independent of alpha (1-D
    interpolation in Mach, e.g. the Stardust capsule's CD vs Mach); likewise
    ``n_mach = 1``.

    Outside the table the value at the nearest edge is held (constant extrapolation,
    zero slope), separately in each variable: extrapolating a cubic would be
    unbounded, and holding the edge is what entry codes usually do with aero tables.

    Attributes:
        alpha_deg: (n_alpha,) strictly increasing angles of attack, deg.
        mach: (n_mach,) strictly increasing Mach numbers.
        lift: (n_alpha, n_mach) lift coefficients, dimensionless.
        drag: (n_alpha, n_mach) drag coefficients, dimensionless.
        interpolation: one of :data:`TABLE_INTERPOLATIONS` (static).
    """

    alpha_deg: Float[Array, " n_alpha"] = real_field(vector=True)
    mach: Float[Array, " n_mach"] = real_field(vector=True)
    lift: Float[Array, "n_alpha n_mach"] = real_field()
    drag: Float[Array, "n_alpha n_mach"] = real_field()
    interpolation: str = eqx.field(static=True, default="pchip")

    def __check_init__(self):
        if self.interpolation not in TABLE_INTERPOLATIONS:
            raise ValueError(f"TableAero: interpolation must be one of {TABLE_INTERPOLATIONS}, got {self.interpolation!r}")
        for name in ("alpha_deg", "mach"):
            grid = getattr(self, name)
            if grid.ndim != 1 or grid.shape[0] == 0:
                raise ValueError(f"TableAero: {name} must be a non-empty 1-D sequence, got shape {grid.shape}")
            values = _concrete(grid)
            if values is not None and not np.all(np.diff(values) > 0):
                raise ValueError(f"TableAero: {name} must be strictly increasing, got {values}")
        expected = (self.alpha_deg.shape[0], self.mach.shape[0])
        for name in ("lift", "drag"):
            shape = getattr(self, name).shape
            if shape != expected:
                raise ValueError(
                    f"TableAero: {name} must have shape (n_alpha, n_mach) = {expected}, got {shape}"
                )

    def __call__(self, alpha_rad: ArrayLike, mach: ArrayLike) -> tuple[Array, Array]:
        shape = _broadcast_shape(alpha_rad, mach)
        alpha_deg = jnp.broadcast_to(jnp.asarray(alpha_rad, dtype=float) * RAD_DEG, shape)
        mach = jnp.broadcast_to(jnp.asarray(mach, dtype=float), shape)
        if self.interpolation == "pchip":
            rows = jnp.concatenate([self.lift, self.drag])  # (2 n_alpha, n_mach): CL rows, then CD rows
            along_mach = jax.vmap(lambda row: pchip(self.mach, row, mach.reshape(-1)))(rows)  # (2 n_alpha, q)
            n = self.alpha_deg.shape[0]
            along_alpha = jax.vmap(lambda column, a: pchip(self.alpha_deg, column, a[None])[0])
            cl = along_alpha(along_mach[:n].T, alpha_deg.reshape(-1))
            cd = along_alpha(along_mach[n:].T, alpha_deg.reshape(-1))
            return cl.reshape(shape), cd.reshape(shape)
        wa = hermite_weights(self.alpha_deg, alpha_deg)  # shape + (n_alpha,)
        wm = hermite_weights(self.mach, mach)  # shape + (n_mach,)
        cl = jnp.einsum("...a,am,...m->...", wa, self.lift, wm)
        cd = jnp.einsum("...a,am,...m->...", wa, self.drag, wm)
        return cl, cd


class ScaledAero(AbstractAero):
    """``base`` with its lift and drag coefficients multiplied by constant factors.

    Attributes:
        base: the nominal model.
        lift_scale, drag_scale: dimensionless factors on CL and CD (1: nominal).
    """

    base: AbstractAero
    lift_scale: Float[Array, ""] = real_field(1.0)
    drag_scale: Float[Array, ""] = real_field(1.0)

    def __call__(self, alpha_rad: ArrayLike, mach: ArrayLike) -> tuple[Array, Array]:
        cl, cd = self.base(alpha_rad, mach)
        return cl * self.lift_scale, cd * self.drag_scale
