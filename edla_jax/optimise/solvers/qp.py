"""The quadratic programs of the SQP: a dense primal-dual interior-point method.

``min 1/2 d'Bd + q'd`` subject to equalities, inequalities and bounds, with a fixed number
of iterations (static shapes: jittable and vmappable inside the SQP step).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["interior_point_qp", "qp_residual", "relaxed_qp"]

# The relaxed QP's interior point centres on s y = RELAXED_QP_MU_FLOOR once it gets there
# rather than driving the complementarity to zero: past round-off convergence the Newton
# systems' condition number grows without bound (y/s -> inf) and, still iterating to its
# fixed count, the method can break its converged answer.
RELAXED_QP_MU_FLOOR = 1e-10


def interior_point_qp(B, q, E, e, G, h, lo, hi, iterations: int = 40, mu_floor: float = 0.0):
    """min 1/2 d'Bd + q'd  s.t.  E d = e,  G d <= h,  lo <= d <= hi  by an
    infeasible-start primal-dual interior-point method (Nocedal & Wright §16.6) with a
    fixed iteration count (static shape, jittable). B must be positive definite. The
    bounds are rows of the inequality system ``A = [G; I; -I]`` whose products are done
    without forming them. Returns (d, lambda_E, y) with y the multipliers of
    ``[G d <= h, d <= hi, -d <= -lo]``.

    The iteration count is fixed rather than stopped on a residual test: the number of
    SQP iterations of a problem can depend on the last digits of its QP steps, and a
    fixed count makes one SQP iteration a fixed amount of work. ``mu_floor > 0`` keeps
    the centring target ``s y`` at or above it (see :func:`relaxed_qp`).

    Where the constraints have no common point (the linearised rows cannot be met inside
    the box) the method still returns a point, outside the constraints, with multipliers
    that grow without bound: :func:`qp_residual` detects it."""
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
        target = jnp.maximum(0.1 * mu, mu_floor) if mu_floor else 0.1 * mu
        rhs_y = (target - s * y) / s + w * r_p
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


def relaxed_qp(B, q, E, e, G, h, lo, hi, weight: float, iterations: int = 40):
    """The QP of :func:`interior_point_qp` with elastic inequality rows: one slack
    ``t_k >= 0`` per row, ``G d - t <= h``, at the cost ``weight |t|^2 / 2``. ``d = 0,
    t = max(-h, 0)`` is feasible, so it has a solution where the plain QP has none; the
    rows' multipliers are ``weight t``. The equality rows stay as they are. Returns
    (d, lambda_E, y) as :func:`interior_point_qp`, y the multipliers of
    ``[G d <= h, d <= hi, -d <= -lo]``."""
    n, mg = B.shape[0], G.shape[0]
    Bx = jnp.block([[B, jnp.zeros((n, mg))], [jnp.zeros((mg, n)), weight * jnp.eye(mg)]])
    # A slack never needs more than its row's violation at d = 0; the upper bound only
    # keeps the box finite.
    t_hi = jnp.maximum(-h, 0.0) + 1.0
    dx, lam, y = interior_point_qp(
        Bx, jnp.concatenate([q, jnp.zeros(mg)]), jnp.concatenate([E, jnp.zeros((E.shape[0], mg))], axis=1), e,
        jnp.concatenate([G, -jnp.eye(mg)], axis=1), h,
        jnp.concatenate([lo, jnp.zeros(mg)]), jnp.concatenate([hi, t_hi]), iterations, mu_floor=RELAXED_QP_MU_FLOOR)
    m = n + mg
    return dx[:n], lam, jnp.concatenate([y[:mg], y[mg:mg + n], y[mg + m:mg + m + n]])


def qp_residual(d, E, e, G, h, lo, hi):
    """The largest violation of the QP's constraints at ``d``."""
    r = [jnp.max(d - hi), jnp.max(lo - d)]
    if E.shape[0]:
        r.append(jnp.max(jnp.abs(E @ d - e)))
    if G.shape[0]:
        r.append(jnp.max(G @ d - h))
    return jnp.max(jnp.stack(r))
