"""The sine and cosine of an angle in elementwise arithmetic, which XLA vectorises.

XLA's CPU backend evaluates a float64 ``sin`` or ``cos`` as a call into the C library, one
element at a time; the rest of a fused vector field runs four elements per instruction.
In a batch of trajectories the bank angle's sine and cosine are then a large share of an
evaluation of the equations of motion. :func:`sin_cos` computes both from one argument
reduction and two polynomials, all of them additions, multiplications and selections, so
that they vectorise with the arithmetic around them.

The method is fdlibm's (Sun Microsystems, ``e_rem_pio2.c``, ``k_sin.c``, ``k_cos.c``):
``x = k pi/2 + r`` with ``|r| <= pi/4`` by a three-part Cody–Waite reduction (pi/2 split
into 33-bit pieces, so that ``k`` times each piece is exact for ``|k| < 2^20``), then the
minimax polynomials of sin and cos on ``[-pi/4, pi/4]`` and the quadrant's signs and
swap. For ``|x| < 2^20 pi/2`` (about 1.6e6 rad) the error is within 1.2e-16 of the
C library's values (one unit in the last place of 1), and within two units in the last
place of the value itself away from its zeros; the bank and flight angles are within a
few pi.
The derivatives are exact: ``d sin = cos dx``, ``d cos = -sin dx``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

__all__ = ["sin_cos"]

_TWO_OVER_PI = 6.36619772367581382433e-01
# pi/2 = _PIO2_1 + _PIO2_2 + _PIO2_3 (+ 8.5e-32), each of the first two with 33 bits.
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21

# sin(r) = r + r^3 (S1 + z S2 + ... + z^5 S6), z = r^2 (fdlibm k_sin.c).
_S = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
      2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
# cos(r) = 1 - z/2 + z^2 (C1 + z C2 + ... + z^5 C6) (fdlibm k_cos.c).
_C = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
      -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)


def _horner(z: Array, coefficients: tuple[float, ...]) -> Array:
    out = jnp.full_like(z, coefficients[-1])
    for c in reversed(coefficients[:-1]):
        out = c + z * out
    return out


@jax.custom_jvp
def sin_cos(x: ArrayLike) -> tuple[Array, Array]:
    """``(sin(x), cos(x))`` of an angle ``x`` (rad), elementwise.

    Within 1.2e-16 of ``jnp.sin``/``jnp.cos`` for ``|x| < 1.6e6`` (beyond, the reduction
    loses digits in proportion to ``|x|``); NaN for a non-finite ``x``, as theirs.
    """
    x = jnp.asarray(x, dtype=float)
    k = jnp.round(x * _TWO_OVER_PI)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    sin_r = r + r * z * _horner(z, _S)
    half_z = 0.5 * z
    w = 1.0 - half_z
    # 1 - z/2 summed with its rounding error carried (fdlibm's k_cos): under one ulp.
    cos_r = w + (((1.0 - w) - half_z) + z * z * _horner(z, _C))
    quadrant = k - 4.0 * jnp.floor(0.25 * k)  # k mod 4, as 0.0 ... 3.0
    odd = (quadrant == 1.0) | (quadrant == 3.0)
    s = jnp.where(odd, cos_r, sin_r)
    c = jnp.where(odd, sin_r, cos_r)
    s = jnp.where(quadrant >= 2.0, -s, s)
    c = jnp.where((quadrant == 1.0) | (quadrant == 2.0), -c, c)
    return s, c


@sin_cos.defjvp
def _sin_cos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sin_cos(x)
    return (s, c), (c * dx, -s * dx)
