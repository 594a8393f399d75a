"""Sequential quadratic programming (Nocedal & Wright, *Numerical Optimization*, Algorithm 18.3).

Each iteration takes the problem's rows and their Jacobian
(:meth:`AbstractConstrainedProblem.rows_and_jacobian`), updates a damped-BFGS approximation
of the Hessian of the Lagrangian (Powell), solves the QP subproblem in a step box
``|d| <= trust_radius`` (within the problem's bounds) by interior point, and backtracks on
an augmented-Lagrangian merit function, with a second-order correction when the full step
is rejected. It stops when the point is feasible and either the KKT residual is below
``gradient_tolerance``, the step is negligible, or three accepted iterations in a row changed
the objective by less than ``objective_tolerance`` (relative).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from .base import (
    AbstractConstrainedProblem,
    AbstractSolver,
    OptimiserStatus,
    StepReport,
    freeze_finished,
    strongly_typed,
    worst_violation,
)
from .qp import interior_point_qp, qp_residual, relaxed_qp

__all__ = ["SQP", "SQPState"]


class SQPState(eqx.Module):
    """State of the SQP iteration (a pytree; checkpointed leaf by leaf)."""

    z: Array
    hessian: Array  # damped-BFGS approximation of the Hessian of the Lagrangian
    lam: Array  # multipliers of the equalities
    nu: Array  # multipliers of the inequalities (>= 0)
    rho: Array  # weight of the merit function
    prev_z: Array
    prev_jacobian: Array  # dF/dz at prev_z
    prev_valid: Array  # prev_z was an accepted step (its curvature pair is usable)
    iteration: Array
    status: Array
    last_objective: Array
    quiet: Array  # consecutive accepted iterations that changed the objective by < tolerance


class SQP(AbstractSolver):
    """The SQP solver's options (static: they shape the compiled step).

    Attributes:
        constraint_tolerance: largest scaled violation that counts as feasible.
        gradient_tolerance: KKT residual (max norm) of a converged point.
        objective_tolerance: relative objective change of three quiet accepted iterations.
        trust_radius: the step box ``|d_i| <= trust_radius`` in the decision vector's
            units (rad for control nodes).
        qp_iterations: interior-point iterations per QP.
        line_search_halvings: most step halvings of the line search.
        relaxation_weight: where the QP's linearised constraints cannot be met inside the
            step box (its answer violates its own rows), solve the relaxed QP with
            elastic rows at this weight instead (:func:`relaxed_qp`); 0 keeps the plain
            QP's answer.
    """

    constraint_tolerance: float = eqx.field(static=True, default=1e-4)
    gradient_tolerance: float = eqx.field(static=True, default=1e-7)
    objective_tolerance: float = eqx.field(static=True, default=1e-12)
    trust_radius: float = eqx.field(static=True, default=1.0)
    qp_iterations: int = eqx.field(static=True, default=40)
    line_search_halvings: int = eqx.field(static=True, default=20)
    relaxation_weight: float = eqx.field(static=True, default=0.0)

    def history_columns(self, problem: AbstractConstrainedProblem) -> list[str]:
        head = ["iteration", "line_search_halvings", "objective", "merit", "merit_weight", "worst_violation", "grad_norm"]
        return [*head, *[f"violation_{n}" for n in problem.constraint_names()]]

    def init(self, problem: AbstractConstrainedProblem, z0: Array | None = None) -> SQPState:
        z = problem.initial_z() if z0 is None else jnp.asarray(z0, dtype=float)
        ev = jax.eval_shape(problem.evaluate, z)
        n, m = z.shape[0], 1 + ev.equalities.shape[0] + ev.inequalities.shape[0]
        state = SQPState(
            z=z, hessian=jnp.eye(n), lam=jnp.zeros(ev.equalities.shape), nu=jnp.zeros(ev.inequalities.shape),
            rho=jnp.asarray(1.0, float), prev_z=z, prev_jacobian=jnp.zeros((m, n)), prev_valid=jnp.asarray(False),
            iteration=jnp.asarray(0), status=jnp.asarray(OptimiserStatus.running, dtype=jnp.int32),
            last_objective=jnp.asarray(jnp.inf, float), quiet=jnp.asarray(0),
        )
        return strongly_typed(state)

    def step(self, problem: AbstractConstrainedProblem, st: SQPState) -> tuple[SQPState, StepReport]:
        tol = self.constraint_tolerance
        me = problem.num_equalities()

        def split(F):
            return F[0], F[1:1 + me], F[1 + me:]

        F, jac, ev = problem.rows_and_jacobian(st.z)
        finite = jnp.all(jnp.isfinite(F)) & jnp.all(jnp.isfinite(jac)) & ev.ok
        jac = jnp.where(finite, jac, 0.0)
        F = jnp.where(finite, F, 0.0)
        f, c, g = split(F)
        gf, J, G = split(jac)
        n = st.z.shape[0]

        # Damped BFGS with the latest multipliers: y = grad L(z) - grad L(z_prev).
        mult = jnp.concatenate([jnp.ones(1), st.lam, st.nu])
        y = (jac - st.prev_jacobian).T @ mult
        sk = st.z - st.prev_z
        B = st.hessian
        sy = jnp.dot(sk, y)
        Bs = B @ sk
        sBs = jnp.dot(sk, Bs)
        theta = jnp.where(sy >= 0.2 * sBs, 1.0, 0.8 * sBs / jnp.where(sBs - sy != 0, sBs - sy, 1.0))
        r = theta * y + (1.0 - theta) * Bs
        sr = jnp.dot(sk, r)
        update = st.prev_valid & (sBs > 1e-16) & (sr > 1e-16)
        B_new = B - jnp.outer(Bs, Bs) / jnp.where(update, sBs, 1.0) + jnp.outer(r, r) / jnp.where(update, sr, 1.0)
        B = jnp.where(update & jnp.all(jnp.isfinite(B_new)), B_new, B)

        evaluation = eqx.tree_at(lambda e: (e.objective, e.equalities, e.inequalities), ev, (f, c, g))
        viol = problem.violations(evaluation)
        worst = worst_violation(viol)
        grad_lagr = gf + J.T @ st.lam + G.T @ st.nu
        kkt = jnp.max(jnp.abs(grad_lagr))

        # The step box |d| <= trust, within the bounds on z (the iterate stays inside
        # them, so bounded unknowns are never clipped by the problem).
        z_lo, z_hi = problem.z_bounds()
        trust = self.trust_radius
        box_lo = jnp.minimum(jnp.maximum(-trust, z_lo - st.z), 0.0)
        box_hi = jnp.maximum(jnp.minimum(trust, z_hi - st.z), 0.0)
        d, lam_qp, y_qp = interior_point_qp(B, gf, J, -c, G, -g, box_lo, box_hi, self.qp_iterations)
        if self.relaxation_weight > 0:
            # The plain QP's answer where the box cannot meet the linearised rows lies
            # outside them, with multipliers that grow without bound; the SQP's path
            # would then follow the last digits of that answer.
            inconsistent = jnp.logical_not(qp_residual(d, J, -c, G, -g, box_lo, box_hi) <= 1e-8)
            d, lam_qp, y_qp = jax.lax.cond(
                inconsistent,
                lambda: relaxed_qp(B, gf, J, -c, G, -g, box_lo, box_hi, self.relaxation_weight, self.qp_iterations),
                lambda: (d, lam_qp, y_qp))
        nu_qp = y_qp[:g.shape[0]]
        # Augmented-Lagrangian merit (Schittkowski's NLPQL; Nocedal & Wright eq. 18.51) with
        # the QP's multipliers: smooth, so the curvature of the terminal constraints does not
        # reject unit steps as the l1 merit does (the Maratos effect). rho is raised until d
        # descends: slope = a - rho |c|^2 <= -dBd/2.
        dBd = jnp.dot(d, B @ d)
        a = jnp.dot(gf, d) + jnp.dot(lam_qp, J @ d) + jnp.dot(jnp.maximum(0.0, nu_qp + st.rho * g), G @ d)
        cc = jnp.dot(c, c)
        need = jnp.where(cc > 1e-30, (a + 0.5 * dBd) / jnp.where(cc > 1e-30, cc, 1.0), 0.0)
        # A failed QP (non-finite d) must not poison the weight for the rest of the run.
        qp_ok = jnp.all(jnp.isfinite(d)) & jnp.all(jnp.isfinite(lam_qp)) & jnp.all(jnp.isfinite(nu_qp))
        need = jnp.where(qp_ok & jnp.isfinite(need), need, 0.0)
        rho = jnp.maximum(st.rho, jnp.minimum(2.0 * need, 1e12))

        def merit_at(f_, c_, g_):
            return (f_ + jnp.dot(lam_qp, c_) + 0.5 * rho * jnp.dot(c_, c_)
                    + jnp.sum(jnp.maximum(0.0, nu_qp + rho * g_) ** 2 - nu_qp ** 2) / (2.0 * rho))

        phi0 = merit_at(f, c, g)
        slope = jnp.dot(gf + J.T @ (lam_qp + rho * c) + G.T @ jnp.maximum(0.0, nu_qp + rho * g), d)

        def accept(phi, alpha):
            return phi <= phi0 + 1e-4 * alpha * jnp.minimum(slope, 0.0)

        # Second-order correction (Nocedal & Wright §18.3): when the full step is rejected
        # (the Maratos effect of curved terminal constraints), add the least-norm step back
        # onto the linearised equalities and active inequalities evaluated at z + d.
        active = (g + G @ d) >= -1e-8

        def soc_direction(F1):
            # The least-norm d_soc with R d_soc = -res (R: the equality rows and the active
            # inequality rows), regularised: d_soc = -(R'R + eps I)^-1 R' res, which equals
            # -R'(RR' + eps I)^-1 res but needs a factorisation of the unknowns' size (n)
            # rather than of the rows' (a path-constrained problem has hundreds of rows).
            _, c1, g1 = split(F1)
            Ga = jnp.where(active[:, None], G, 0.0)
            res_c = jnp.where(jnp.isfinite(c1), c1, 0.0)
            res_g = jnp.where(active & jnp.isfinite(g1), g1, 0.0)
            M = J.T @ J + Ga.T @ Ga
            eps = 1e-10 * jnp.maximum(jnp.max(jnp.diag(M)), 1e-300)
            chol = jax.scipy.linalg.cho_factor(M + eps * jnp.eye(n))
            d_soc = -jax.scipy.linalg.cho_solve(chol, J.T @ res_c + Ga.T @ res_g)
            return jnp.where(jnp.all(jnp.isfinite(d_soc)) & (jnp.max(jnp.abs(d_soc)) <= jnp.max(jnp.abs(d))), d_soc, 0.0)

        # One loop, one flight per pass (one copy of the flight in the compiled step):
        # phase 0 tries the full step z + d; when it is rejected, phase 1 tries the
        # corrected step z + d + d_soc; then phase 2 halves alpha.
        halvings = self.line_search_halvings

        def ls_body(carry):
            phase, alpha, k, d_soc, _, _ = carry
            trial_step = jnp.where(phase == 1, jnp.clip(d + d_soc, box_lo, box_hi), alpha * d)
            trial = problem.evaluate(st.z + trial_step)
            Ft = trial.rows()
            ft, ct, gt = split(Ft)
            phi_t = merit_at(ft, ct, gt)
            phi_t = jnp.where(trial.ok & jnp.isfinite(phi_t), phi_t, jnp.inf)
            ok_t = accept(phi_t, jnp.where(phase == 1, 1.0, alpha))
            d_soc = jax.lax.cond((phase == 0) & jnp.logical_not(ok_t), soc_direction, lambda _: d_soc, Ft)
            has_soc = jnp.any(d_soc != 0.0)
            k = jnp.where(phase == 2, k + 1, k)
            done = ok_t | (k >= halvings)
            next_phase = jnp.where((phase == 0) & has_soc, 1, 2)
            next_alpha = jnp.where((phase == 0) & has_soc, 1.0, 0.5 * jnp.where(phase == 2, alpha, 1.0))
            flags = jnp.stack([ok_t, done])  # (accepted, finished)
            return jnp.where(done, phase, next_phase), jnp.where(done, alpha, next_alpha), k, d_soc, flags, phi_t

        init = (jnp.asarray(0), jnp.asarray(1.0, float), jnp.asarray(0), jnp.zeros_like(d), jnp.zeros(2, bool),
                jnp.asarray(jnp.inf, float))
        phase, alpha, k, d_soc, flags, _ = jax.lax.while_loop(lambda cr: jnp.logical_not(cr[4][1]), ls_body, init)
        soc_ok = (phase == 1) & flags[0]
        accepted = flags[0] & qp_ok
        d = jnp.where(soc_ok, jnp.clip(d + d_soc, box_lo, box_hi), d)
        alpha = jnp.where(soc_ok, 1.0, alpha)
        step_norm = jnp.max(jnp.abs(d))

        feasible = worst <= tol
        small_change = jnp.abs(f - st.last_objective) <= self.objective_tolerance * (1.0 + jnp.abs(f))
        # Only accepted steps count: a rejected step leaves f unchanged without progress.
        quiet = jnp.where(small_change & feasible & st.prev_valid, st.quiet + 1, 0)
        converged = feasible & ((jnp.max(jnp.abs(gf + J.T @ lam_qp + G.T @ nu_qp)) <= self.gradient_tolerance)
                                | (step_norm <= 1e-10) | (quiet >= 3))
        record = jnp.concatenate([
            jnp.stack([st.iteration.astype(float), k.astype(float), f, phi0, rho, worst, kkt]), viol,
        ])
        z_new = jnp.where(accepted, st.z + alpha * d, st.z)
        status = jnp.where(converged, OptimiserStatus.converged, OptimiserStatus.running)
        status = jnp.where(finite, status, OptimiserStatus.non_finite).astype(st.status.dtype)
        new = SQPState(
            z=jnp.where(status == OptimiserStatus.running, z_new, st.z),
            # A failed line search restarts the curvature model from the identity.
            hessian=jnp.where(accepted, B, jnp.eye(n)),
            lam=jnp.where(qp_ok, lam_qp, st.lam), nu=jnp.where(qp_ok, nu_qp, st.nu), rho=rho,
            prev_z=st.z, prev_jacobian=jac, prev_valid=accepted, iteration=st.iteration + 1,
            status=status, last_objective=f, quiet=quiet,
        )
        report = StepReport(z=st.z, objective=f, worst_violation=worst, finite=finite, record=record)
        return freeze_finished(st, new, st.status), report
