"""The quadratic programs of the SQP: a dense primal-dual interior-point method.

``min 1/2 d'Bd + q'd`` subject to equalities, inequalities and bounds, with a fixed number
of iterations (static shapes: jittable and vmappable inside the SQP step).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["interior_point_qp"]


def interior_point_qp(B, q, E, e, G, h, lo, hi, iterations: int = 40):
    """min 1/2 d'Bd + q'd  s.t.  E d = e,  G d <= h,  lo <= d <= hi  by an
    infeasible-start primal-dual interior-point method (Nocedal & Wright §16.6) with a
    fixed iteration count (static shape, jittable). B must be positive definite. The
    bounds are rows of the inequality system ``A = [G; I; -I]`` whose products are done
    without forming them. Returns (d, lambda_E, y) with y the multipliers of
    ``[G d <= h, d <= hi, -d <= -lo]``.

    The iteration count is fixed rather than stopped on a residual test: the number of
    SQP iterations of a problem can depend on the last digits of its QP steps, and a
    fixed count makes one SQP iteration a fixed amount of work."""
    n, me, mg = B.shape[0], E.shape[0], G.shape[0]
    b = jnp.concatenate([h, hi, -lo])
    mi = b.shape[0]

    def A_mul(v):
        return jnp.concatenate([G @ v, v, -v])

    def AT_mul(y):
        return G.T @ y[:mg] + y[mg:mg + n] - y[mg + n:]

    def residuals(d, s, y, lam):
        r_d = B @ d + q + E.T @ lam + AT_mul(y)
        r_e = E @ d - e
        r_p = A_mul(d) + s - b
        return r_d, r_e, r_p

    def max_step(v, dv):
        # Largest step in (0, 1] keeping v + step dv >= 0.
        ratio = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
        return jnp.minimum(1.0, jnp.min(ratio, initial=jnp.inf))

    def body(_, carry):
        d, s, y, lam = carry
        r_d, r_e, r_p = residuals(d, s, y, lam)
        mu = jnp.dot(s, y) / mi
        # Newton step towards the centred complementarity s y = mu / 10. Eliminating
        # ds = -r_p - A dd and dy = rhs_y + w A dd (w = y/s) leaves
        # [[B + A'WA, E'], [E, 0]] [dd; dlam] = [-(r_d + A' rhs_y); -r_e].
        w = y / s
        rhs_y = (0.1 * mu - s * y) / s + w * r_p
        BW = B + G.T @ (w[:mg, None] * G) + jnp.diag(w[mg:mg + n] + w[mg + n:])
        K = jnp.block([[BW, E.T], [E, jnp.zeros((me, me))]]) + 1e-12 * jnp.eye(n + me)
        sol = jnp.linalg.solve(K, jnp.concatenate([-(r_d + AT_mul(rhs_y)), -r_e]))
        dd, dlam = sol[:n], sol[n:]
        Add = A_mul(dd)
        ds = -r_p - Add
        dy = rhs_y + w * Add
        # Fraction to the boundary: keep s, y > 0.
        alpha = 0.99 * jnp.minimum(max_step(s, ds), max_step(y, dy))
        new = (d + alpha * dd, s + alpha * ds, y + alpha * dy, lam + alpha * dlam)
        # Converged to round-off, the complementarity pairs can underflow (s y -> 0,
        # w = y/s = 0/0) before the fixed iteration count is reached: keep the last
        # finite iterate.
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in new]))
        return tuple(jnp.where(finite, a, b) for a, b in zip(new, carry))

    start = (jnp.zeros(n), jnp.maximum(b, 1.0), jnp.ones(mi), jnp.zeros(me))
    d, s, y, lam = jax.lax.fori_loop(0, iterations, body, start)
    return d, lam, y
