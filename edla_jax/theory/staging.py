"""Optimal staging (lecture notes §3.5): the lightest n-stage launcher for a required Δv.

Notation of §3.5. Stage i (first stage first) has specific impulse ``Isp_i`` (exhaust
velocity ``c_i = g0 Isp_i``) and structural ratio ``β_i = (W_i - W_f,i)/W_i`` (gross minus
usable propellant, over gross). Weights are made non-dimensional by the payload's:
``w_i = W_i/W_pl``, ``w_tot,i = 1 + Σ_{j>=i} w_j`` (the stack at ignition of stage i),
``w_tot,n+1 = 1``. The mass ratio of stage i (stack before its burn over stack after it,
before separation) is ``μ_i = (w_i + w_tot,i+1)/(β_i w_i + w_tot,i+1)`` and

    w_tot,i / w_tot,i+1 = μ_i (1 - β_i)/(1 - β_i μ_i),   w_tot,1 = Π_i μ_i(1 - β_i)/(1 - β_i μ_i).

Problem: minimise ``J(μ) = log w_tot,1`` subject to ``φ(μ) = Σ c_i log μ_i - Δv = 0``.

Lagrange solution. With ``J* = J + λ φ``, ``∂J*/∂μ_i = 1/μ_i + β_i/(1 - β_i μ_i) + λ c_i/μ_i = 0``
gives ``μ_i = (1 + λ c_i)/(λ β_i c_i)``. (The OCR'd notes garble the two-stage form; from
the expression above, ``1/λ = -c_i (1 - β_i μ_i)``, so ``c_1(1 - β_1 μ_1) = c_2(1 - β_2 μ_2)``
— the notes' linear relation — holds for any pair of stages.) Writing ``κ = -1/λ`` > 0,

    μ_i(κ) = (1 - κ/c_i)/β_i,    Σ c_i log μ_i(κ) = Δv,

whose left side decreases strictly in κ on (0, min c_i), from ``Σ c_i log(1/β_i)`` (the most
Δv any staging of these stages can give) down: one root, found here by bisection
(optimistix, differentiable through the implicit function theorem). The solution is
feasible when every ``μ_i > 1`` (every stage has positive mass); ``1 - β_i μ_i = κ/c_i > 0``
holds by construction.

Closed forms: equal ``Isp`` and ``β`` give ``μ̄ = exp(Δv/(n g0 Isp))`` and the stage ratio
``w_tot,i/w_tot,i+1 = μ̄(1 - β)/(1 - μ̄ β)`` (a geometric series); two stages solve the linear
relation with the Δv constraint (one scalar root; explicit when the Isp are equal).

Design limits (beyond §3.5, whose ideal-Δv model knows neither thrust nor gravity loss):
:class:`StagingConstraints` bounds each stage's thrust-to-weight ratio at its ignition,
``T_i/(g0 m_pl w_tot,i)`` (the stage's thrust over the weight of the stack it lifts: the
stage, everything above it and the payload), and each stage's gross mass ``m_pl w_i``.
They need the payload mass, since the non-dimensional problem knows only ratios. A stage of
zero mass (``μ_i = 1``) keeps its thrust in these ratios: a lower bound on the first
stage's ratio alone does not keep the first stage; a lower bound on the next stage's ratio
(its engines cannot lift the whole vehicle) or on the first stage's mass does.

The gradient-based optimiser of the same problem (``J`` minimised under the Δv constraint
and these limits by the project's augmented Lagrangian) is
:func:`edla_jax.optimise.gradient_staging`.
"""

from __future__ import annotations


import equinox as eqx
import jax
import numpy as np
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, ArrayLike

from ..models.constants import G0_STANDARD_MPS2

__all__ = [
    "StagingConstraints",
    "StagingSolution",
    "augmented_index",
    "bounded_lagrange_staging",
    "delta_v_of_mass_ratios_mps",
    "equal_stage_staging",
    "lagrange_staging",
    "log_total_to_payload",
    "max_delta_v_mps",
    "stage_weights",
    "staging_solution",
    "thrust_to_weight_at_ignition",
    "total_to_payload",
    "two_stage_staging",
]


class StagingSolution(eqx.Module):
    """A staging of n stages (first stage first) for a payload of unit weight.

    Attributes:
        mass_ratios: μ_i, (n,).
        stage_to_payload: w_i = W_i/W_pl, (n,).
        stack_to_payload: w_tot,i (stack at ignition of stage i over payload), (n,).
        total_to_payload: w_tot,1, the lift-off weight over the payload weight.
        lagrange_multiplier_s_m: λ of J* = J + λ φ, s/m (φ in m/s); negative.
        delta_v_mps: Σ g0 Isp_i log μ_i of this staging, m/s.
        feasible: no stage has negative mass (μ_i >= 1; 1 is a stage of zero mass) and
            1 - β_i μ_i > 0.
    """

    mass_ratios: Array
    stage_to_payload: Array
    stack_to_payload: Array
    total_to_payload: Array
    lagrange_multiplier_s_m: Array
    delta_v_mps: Array
    feasible: Array


def _c(isp_s: ArrayLike, g0_mps2: float) -> Array:
    return g0_mps2 * jnp.asarray(isp_s, float)


def delta_v_of_mass_ratios_mps(mass_ratios: ArrayLike, isp_s: ArrayLike, g0_mps2: float = G0_STANDARD_MPS2) -> Array:
    """Σ g0 Isp_i log μ_i, m/s (§3.5): the ideal velocity increment of the stack."""
    return jnp.sum(_c(isp_s, g0_mps2) * jnp.log(jnp.asarray(mass_ratios, float)))


def log_total_to_payload(mass_ratios: ArrayLike, structural_ratio: ArrayLike) -> Array:
    """J(μ) = log w_tot,1 = Σ [log(μ_i(1 - β_i)) - log(1 - β_i μ_i)] (§3.5)."""
    mu = jnp.asarray(mass_ratios, float)
    beta = jnp.asarray(structural_ratio, float)
    return jnp.sum(jnp.log(mu * (1.0 - beta)) - jnp.log1p(-beta * mu))


def total_to_payload(mass_ratios: ArrayLike, structural_ratio: ArrayLike) -> Array:
    """w_tot,1 = Π μ_i(1 - β_i)/(1 - β_i μ_i): lift-off weight over payload weight (§3.5)."""
    return jnp.exp(log_total_to_payload(mass_ratios, structural_ratio))


def augmented_index(
    mass_ratios: ArrayLike,
    multiplier_s_m: ArrayLike,
    delta_v_mps: ArrayLike,
    isp_s: ArrayLike,
    structural_ratio: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
) -> Array:
    """J* = J(μ) + λ φ(μ), φ = Σ g0 Isp_i log μ_i - Δv (§3.5); its gradient vanishes at the optimum."""
    phi = delta_v_of_mass_ratios_mps(mass_ratios, isp_s, g0_mps2) - jnp.asarray(delta_v_mps, float)
    return log_total_to_payload(mass_ratios, structural_ratio) + jnp.asarray(multiplier_s_m, float) * phi


def max_delta_v_mps(isp_s: ArrayLike, structural_ratio: ArrayLike, g0_mps2: float = G0_STANDARD_MPS2) -> Array:
    """Σ g0 Isp_i log(1/β_i), m/s: the Δv of these stages with zero payload (the supremum)."""
    return -jnp.sum(_c(isp_s, g0_mps2) * jnp.log(jnp.asarray(structural_ratio, float)))


def stage_weights(mass_ratios: ArrayLike, structural_ratio: ArrayLike) -> tuple[Array, Array]:
    """(w_i, w_tot,i) of a staging, first stage first: the stack ratios multiplied from the top.

    ``w_tot,n+1 = 1`` (the payload), ``w_tot,i = w_tot,i+1 μ_i(1 - β_i)/(1 - β_i μ_i)``,
    ``w_i = w_tot,i - w_tot,i+1``.
    """
    mu = jnp.asarray(mass_ratios, float)
    beta = jnp.asarray(structural_ratio, float)
    ratios = mu * (1.0 - beta) / (1.0 - beta * mu)
    # Cumulative product from the top stage down.
    stack = jnp.cumprod(ratios[::-1])[::-1]
    above = jnp.concatenate([stack[1:], jnp.ones(1)])
    return stack - above, stack


def staging_solution(mu: Array, beta: Array, isp: Array, multiplier: Array, g0_mps2: float = G0_STANDARD_MPS2) -> StagingSolution:
    """The :class:`StagingSolution` of mass ratios ``mu`` (n,) for stages of structural
    ratios ``beta`` and specific impulses ``isp`` (s), with the multiplier ``multiplier``
    (s/m) of the optimiser that found them."""
    w, stack = stage_weights(mu, beta)
    # mu_i = 1 is a stage of zero mass (dropped): the bounded optimum of the gradient
    # method can put a stage there; below 1 a stage would have negative mass.
    feasible = jnp.all(mu >= 1.0) & jnp.all(beta * mu < 1.0) & jnp.all(jnp.isfinite(mu))
    return StagingSolution(
        mass_ratios=mu,
        stage_to_payload=w,
        stack_to_payload=stack,
        total_to_payload=stack[0],
        lagrange_multiplier_s_m=jnp.asarray(multiplier, float),
        delta_v_mps=delta_v_of_mass_ratios_mps(mu, isp, g0_mps2),
        feasible=feasible,
    )


def _kappa_residual(kappa: Array, args) -> Array:
    c, beta, dv = args
    return jnp.sum(c * jnp.log((1.0 - kappa / c) / beta)) - dv


@jax.jit
def _lagrange(delta_v: Array, isp: Array, beta: Array, g0_mps2: Array):
    c = g0_mps2 * isp
    upper = jnp.min(c)
    # Root of a strictly decreasing function on (0, min c): bisection cannot leave the
    # domain. atol 1e-13 min(c) puts kappa (and so each mu_i) at double precision.
    solver = optx.Bisection(rtol=1e-14, atol=1e-13 * upper, flip=True)
    kappa0 = 0.5 * upper
    sol = optx.root_find(
        _kappa_residual, solver, kappa0, args=(c, beta, delta_v),
        options={"lower": 1e-12 * upper, "upper": upper * (1.0 - 1e-12)}, max_steps=256, throw=False,
    )
    kappa = sol.value
    mu = (1.0 - kappa / c) / beta
    return mu, -1.0 / kappa


def lagrange_staging(
    delta_v_mps: ArrayLike,
    isp_s: ArrayLike,
    structural_ratio: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
) -> StagingSolution:
    """The exact Lagrange-multiplier optimum of §3.5 for n stages of any Isp_i and β_i.

    Args:
        delta_v_mps: required total ideal velocity increment Δv_tot, m/s.
        isp_s: (n,) specific impulse of each stage, s, first stage first.
        structural_ratio: (n,) β_i of each stage.
        g0_mps2: the g0 of the specific impulse, m/s^2.

    Returns:
        The optimum; ``feasible`` is False when the Δv exceeds :func:`max_delta_v_mps` or
        a stage comes out with non-positive mass (μ_i <= 1).
    """
    isp = jnp.atleast_1d(jnp.asarray(isp_s, float))
    beta = jnp.atleast_1d(jnp.asarray(structural_ratio, float))
    dv = jnp.asarray(delta_v_mps, float)
    mu, lam = _lagrange(dv, isp, beta, jnp.asarray(g0_mps2, float))
    sol = staging_solution(mu, beta, isp, lam, g0_mps2)
    reachable = dv < max_delta_v_mps(isp, beta, g0_mps2)
    return eqx.tree_at(lambda s: s.feasible, sol, sol.feasible & reachable)


def bounded_lagrange_staging(
    delta_v_mps: ArrayLike,
    isp_s: ArrayLike,
    structural_ratio: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
) -> StagingSolution:
    """The exact optimum of §3.5 in the box ``μ_i >= 1`` (a stage may be dropped), without limits.

    At a bounded optimum each stage is either dropped (``μ_i = 1``: a factor 1 in w_tot,1 and
    no Δv) or free, and the free stages satisfy the Lagrange conditions of the problem on
    them alone; so the optimum is the lightest feasible :func:`lagrange_staging` over the
    non-empty subsets of kept stages (2^n - 1 of them, n being a handful). Where no subset is
    feasible (Δv beyond :func:`max_delta_v_mps`) it returns the unconstrained optimum,
    flagged infeasible.
    """
    isp = np.atleast_1d(np.asarray(isp_s, float))
    beta = np.atleast_1d(np.asarray(structural_ratio, float))
    dv = float(delta_v_mps)
    n = isp.shape[0]
    best = None
    for mask in range(1, 2 ** n):
        kept = np.array([i for i in range(n) if mask >> i & 1])
        b, c = beta[kept], g0_mps2 * isp[kept]
        if dv >= -np.sum(c * np.log(b)):  # beyond these stages' max_delta_v_mps
            continue
        mu, lam = (np.asarray(x) for x in _lagrange(jnp.asarray(dv), jnp.asarray(isp[kept]), jnp.asarray(b),
                                                     jnp.asarray(g0_mps2, float)))
        if not (np.all(mu >= 1.0) and np.all(b * mu < 1.0)):
            continue
        total = float(np.prod(mu * (1.0 - b) / (1.0 - b * mu)))
        if best is None or total < best[0]:
            best = (total, kept, mu, lam)
    if best is None:
        return lagrange_staging(delta_v_mps, isp, beta, g0_mps2)
    _, kept, mu_kept, lam = best
    mu = np.ones(n)
    mu[kept] = mu_kept
    return staging_solution(jnp.asarray(mu), jnp.asarray(beta), jnp.asarray(isp), jnp.asarray(lam), g0_mps2)


def equal_stage_staging(
    delta_v_mps: ArrayLike, n_stages: int, isp_s: ArrayLike, structural_ratio: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
) -> StagingSolution:
    """Closed form for n stages of equal Isp and β (§3.5): μ̄ = exp(Δv/(n g0 Isp)).

    The stage ratio w_tot,i/w_tot,i+1 = μ̄(1 - β)/(1 - μ̄β) is the same for every stage, so
    w_tot,1 is its n-th power; λ = 1/(c(μ̄β - 1)).
    """
    isp = jnp.asarray(isp_s, float)
    beta = jnp.asarray(structural_ratio, float)
    c = g0_mps2 * isp
    mu_bar = jnp.exp(jnp.asarray(delta_v_mps, float) / (n_stages * c))
    mu = jnp.full((n_stages,), mu_bar)
    return staging_solution(mu, jnp.full((n_stages,), beta), jnp.full((n_stages,), isp), 1.0 / (c * (mu_bar * beta - 1.0)), g0_mps2)


def two_stage_staging(
    delta_v_mps: ArrayLike, isp_s: ArrayLike, structural_ratio: ArrayLike, g0_mps2: float = G0_STANDARD_MPS2,
) -> StagingSolution:
    """Two stages (§3.5): the linear relation c_1(1 - β_1 μ_1) = c_2(1 - β_2 μ_2) with Δv.

    The relation gives μ_2 = (1 - (c_1/c_2)(1 - β_1 μ_1))/β_2; the Δv constraint
    ``c_1 log μ_1 + c_2 log μ_2(μ_1) = Δv`` is then one increasing function of μ_1, solved by
    bisection between μ_2 = 0 and μ_1 = 1/β_1. With c_1 = c_2 = c the relation is
    β_1 μ_1 = β_2 μ_2 and the solution is explicit: μ_1 = sqrt(exp(Δv/c) β_2/β_1).
    """
    isp = jnp.asarray(isp_s, float)
    beta = jnp.asarray(structural_ratio, float)
    if isp.shape != (2,) or beta.shape != (2,):
        raise ValueError("two_stage_staging takes two stages")
    c1, c2 = g0_mps2 * isp[0], g0_mps2 * isp[1]
    b1, b2 = beta[0], beta[1]
    dv = jnp.asarray(delta_v_mps, float)

    def mu2_of(mu1):
        return (1.0 - c1 / c2 * (1.0 - b1 * mu1)) / b2

    def residual(mu1, _):
        return c1 * jnp.log(mu1) + c2 * jnp.log(mu2_of(mu1)) - dv

    # Start from the equal-Isp closed form with the mean exhaust velocity; the residual
    # increases in mu1 on (mu1 where mu2 = 0, 1/b1), a bracket bisection cannot leave.
    c_mean = 0.5 * (c1 + c2)
    mu1_0 = jnp.sqrt(jnp.exp(dv / c_mean) * b2 / b1)
    lower = jnp.maximum(1e-12, (1.0 - c2 / c1) / b1 + 1e-12)
    upper = (1.0 - 1e-15) / b1
    solver = optx.Bisection(rtol=1e-15, atol=1e-14, flip=False)
    mu1 = optx.root_find(
        residual, solver, jnp.clip(mu1_0, lower, upper), options={"lower": lower, "upper": upper},
        max_steps=256, throw=False,
    ).value
    mu = jnp.stack([mu1, mu2_of(mu1)])
    lam = 1.0 / (c1 * (b1 * mu1 - 1.0))
    sol = staging_solution(mu, beta, isp, lam, g0_mps2)
    return eqx.tree_at(lambda s: s.feasible, sol, sol.feasible & (dv < max_delta_v_mps(isp, beta, g0_mps2)))


def thrust_to_weight_at_ignition(
    mass_ratios: ArrayLike, structural_ratio: ArrayLike, thrust_N: ArrayLike, payload_kg: ArrayLike,
    g0_mps2: float = G0_STANDARD_MPS2,
) -> Array:
    """(T/W)_i = T_i/(g0 m_pl w_tot,i) at the ignition of each stage (§3.2's (T/W)_0 per stage).

    Args:
        mass_ratios, structural_ratio: (n,) μ_i and β_i, first stage first.
        thrust_N: (n,) each stage's thrust, N.
        payload_kg: payload mass m_pl, kg.
        g0_mps2: standard gravity of the weight, m/s^2.
    """
    _, stack = stage_weights(mass_ratios, structural_ratio)
    return jnp.asarray(thrust_N, float) / (g0_mps2 * jnp.asarray(payload_kg, float) * stack)


class StagingConstraints(eqx.Module):
    """Limits on a staging: thrust-to-weight at each stage's ignition and each stage's gross mass.

    Each bound is an (n,) array, first stage first; an absent bound is 0 (lower) or +inf
    (upper). The rows of :meth:`rows` are ``g <= 0`` where met, scaled so that a row is a
    relative excess: ``log(n_min/(T/W))`` and ``log((T/W)/n_max)`` for the thrust-to-weight
    bounds, ``(m_min - m)/m_min`` and ``(m - m_max)/m_max`` for the masses; an absent
    bound's row is -1 (always met, so its multiplier stays zero).

    Attributes:
        payload_kg: payload mass m_pl, kg.
        thrust_N: (n,) stage thrusts, N (any positive value where no thrust-to-weight bound).
        min_thrust_to_weight, max_thrust_to_weight: (n,) bounds on T_i/(g0 m_pl w_tot,i).
        min_stage_mass_kg, max_stage_mass_kg: (n,) bounds on the gross stage mass m_pl w_i, kg.
        g0_mps2: standard gravity of the weight, m/s^2.
    """

    payload_kg: Array
    thrust_N: Array
    min_thrust_to_weight: Array
    max_thrust_to_weight: Array
    min_stage_mass_kg: Array
    max_stage_mass_kg: Array
    g0_mps2: float = eqx.field(static=True, default=G0_STANDARD_MPS2)

    def __init__(self, payload_kg, n_stages: int | None = None, thrust_N=None, min_thrust_to_weight=None,
                 max_thrust_to_weight=None, min_stage_mass_kg=None, max_stage_mass_kg=None,
                 g0_mps2: float = G0_STANDARD_MPS2):
        """Any bound may be None (absent for every stage) or an (n,) sequence; ``n_stages``
        is needed only when every per-stage argument is None."""
        given = [x for x in (thrust_N, min_thrust_to_weight, max_thrust_to_weight, min_stage_mass_kg,
                             max_stage_mass_kg) if x is not None]
        n = n_stages if n_stages is not None else (np.shape(given[0])[0] if given else None)
        if n is None:
            raise ValueError("StagingConstraints: give n_stages or one per-stage array")

        def per_stage(x, absent):
            return jnp.full((n,), absent, float) if x is None else jnp.broadcast_to(jnp.asarray(x, float), (n,))

        self.payload_kg = jnp.asarray(payload_kg, float)
        self.thrust_N = per_stage(thrust_N, 1.0)
        self.min_thrust_to_weight = per_stage(min_thrust_to_weight, 0.0)
        self.max_thrust_to_weight = per_stage(max_thrust_to_weight, jnp.inf)
        self.min_stage_mass_kg = per_stage(min_stage_mass_kg, 0.0)
        self.max_stage_mass_kg = per_stage(max_stage_mass_kg, jnp.inf)
        self.g0_mps2 = g0_mps2

    def row_names(self) -> list[str]:
        """Names of the rows of :meth:`rows` (kind, then stage: ``stage_1``...)."""
        n = self.thrust_N.shape[0]
        kinds = ("min_thrust_to_weight", "max_thrust_to_weight", "min_stage_mass_kg", "max_stage_mass_kg")
        return [f"{k}.stage_{i + 1}" for k in kinds for i in range(n)]

    def rows(self, mass_ratios: ArrayLike, structural_ratio: ArrayLike) -> Array:
        """(4n,) scaled rows ``g <= 0`` (the order of :meth:`row_names`)."""
        w, _ = stage_weights(mass_ratios, structural_ratio)
        tw = thrust_to_weight_at_ignition(mass_ratios, structural_ratio, self.thrust_N, self.payload_kg, self.g0_mps2)
        mass = w * self.payload_kg

        # Absent bounds get a harmless stand-in inside the formula and a row of -1 outside
        # it, so neither the row nor its gradient meets an inf or a log of zero.
        def lower(bound, value, log):
            present = bound > 0.0
            b = jnp.where(present, bound, 1.0)
            row = jnp.log(b) - jnp.log(value) if log else (b - value) / b
            return jnp.where(present, row, -1.0)

        def upper(bound, value, log):
            present = jnp.isfinite(bound)
            b = jnp.where(present, bound, 1.0)
            row = jnp.log(value) - jnp.log(b) if log else (value - b) / b
            return jnp.where(present, row, -1.0)

        return jnp.concatenate([
            lower(self.min_thrust_to_weight, tw, True), upper(self.max_thrust_to_weight, tw, True),
            lower(self.min_stage_mass_kg, mass, False), upper(self.max_stage_mass_kg, mass, False),
        ])

    def present(self) -> Array:
        """(4n,) whether each row is a given bound."""
        return jnp.concatenate([self.min_thrust_to_weight > 0.0, jnp.isfinite(self.max_thrust_to_weight),
                                self.min_stage_mass_kg > 0.0, jnp.isfinite(self.max_stage_mass_kg)])
