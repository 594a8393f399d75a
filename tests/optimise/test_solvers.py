"""The solvers on small problems of known answer, through the problem interface alone
(as optax tests its optimisers on a parabola and Rosenbrock's function): SQP and the
augmented Lagrangian (L-BFGS, Adam, Levenberg–Marquardt inner solvers) against SciPy's
SLSQP, the best-iterate wrapper, and a second step that does not recompile."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize

from helpers import ROUNDING, assert_a_nan_iterate_stops_with_the_best, assert_rounding_robust, perturbed

from edla_jax.optimise import (
    SQP,
    AbstractConstrainedProblem,
    AugmentedLagrangian,
    BestSoFar,
    Evaluation,
    OptimiserStatus,
    optimisation_step,
    run_steps,
    solve_optimisation,
)


class Rosenbrock(AbstractConstrainedProblem):
    """min (1 - x)^2 + 100 (y - x^2)^2  s.t.  x + 2 y = 1.5 (equality), x^2 + y^2 <= 0.8."""

    shift: jax.Array

    def initial_z(self):
        return jnp.asarray([-0.5, 0.8])

    def num_equalities(self):
        return 1

    def evaluate(self, z):
        x, y = z[0] + self.shift, z[1]
        f = (1.0 - x) ** 2 + 100.0 * (y - x * x) ** 2
        c = jnp.stack([x + 2.0 * y - 1.5])
        g = jnp.stack([x * x + y * y - 0.8])
        return Evaluation(objective=f, equalities=c, inequalities=g, ok=jnp.isfinite(f), info=None,
                          objective_residuals=jnp.stack([1.0 - x, 10.0 * (y - x * x)]))


@pytest.fixture(scope="module")
def reference():
    ref = minimize(lambda v: (1 - v[0]) ** 2 + 100 * (v[1] - v[0] ** 2) ** 2, np.asarray([-0.5, 0.8]), method="SLSQP",
                   tol=1e-14, constraints=[{"type": "eq", "fun": lambda v: v[0] + 2 * v[1] - 1.5},
                                           {"type": "ineq", "fun": lambda v: 0.8 - v[0] ** 2 - v[1] ** 2}])
    assert ref.success
    return ref.x


SOLVERS = {
    "sqp": SQP(constraint_tolerance=1e-10, gradient_tolerance=1e-10, objective_tolerance=0.0),
    "lbfgs": AugmentedLagrangian(method="lbfgs", inner_iterations=60, constraint_tolerance=1e-9, gradient_tolerance=1e-10,
                                 objective_tolerance=1e-15, penalty_initial=10.0),
    "levenberg_marquardt": AugmentedLagrangian(method="levenberg_marquardt", inner_iterations=1, outer_iterations=25,
                                               penalty_initial=100.0, penalty_growth=1.0),
}


class StartedRosenbrock(Rosenbrock):
    """The same problem from a given initial guess."""

    start: jax.Array

    def initial_z(self):
        return self.start


#: Each solver's whole run, compiled once for the tests below (the guess is an argument).
SOLVES = {name: jax.jit(lambda p, name=name: solve_optimisation(p, BestSoFar(SOLVERS[name]), 2000))
          for name in SOLVERS}
GUESS = np.asarray([-0.5, 0.8])


@pytest.mark.parametrize("name", sorted(SOLVERS))
def test_solvers_reach_the_constrained_minimum(name, reference):
    problem = StartedRosenbrock(shift=jnp.asarray(0.0), start=jnp.asarray(GUESS))
    np.testing.assert_array_equal(np.asarray(problem.initial_z()), np.asarray(Rosenbrock(shift=0.0).initial_z()))
    state = SOLVES[name](problem)
    assert state.status == OptimiserStatus.converged, int(state.status)
    # The constrained optimum is a regular KKT point: every solver reaches it to its
    # tolerances (1e-10 scaled violation), 1e-6 in z being far above that and far below
    # the distance to any other point satisfying the constraints.
    z = state.best.z if name != "levenberg_marquardt" else state.inner.z
    np.testing.assert_allclose(np.asarray(z), reference, atol=1e-6)


@pytest.mark.parametrize("name", sorted(SOLVERS))
def test_the_minimum_does_not_follow_a_rounding_level_change_of_the_guess(name, reference):
    # Another CPU's rounding, as a relative 1e-12 on the guess (each component in turn,
    # both signs): each solver still converges, to within the 1e-6 asserted above of the
    # unperturbed answer (a converged answer moves by about the solver's tolerance).
    solve = SOLVES[name]
    z0 = GUESS

    def run(change):
        start = z0.copy()
        if change is not None:
            k, relative = change
            start[k] = perturbed(start[k], relative)
        return solve(StartedRosenbrock(shift=jnp.asarray(0.0), start=jnp.asarray(start)))

    def z_of(state):
        return {"z": np.asarray(state.best.z if name != "levenberg_marquardt" else state.inner.z)}

    def check(state):
        assert state.status == OptimiserStatus.converged, int(state.status)
        np.testing.assert_allclose(z_of(state)["z"], reference, atol=1e-6)

    reference_state = run(None)
    check(reference_state)
    assert_rounding_robust(run, [(0, ROUNDING), (0, -ROUNDING), (1, ROUNDING), (1, -ROUNDING)], z_of, {"z": 1e-6},
                           reference=reference_state, check=check)


def test_a_solver_sees_only_the_interface():
    """A problem class the solvers have never heard of: its evaluate is all they call."""
    calls = []

    class Counting(Rosenbrock):
        def evaluate(self, z):
            calls.append(1)  # at trace time only
            return super().evaluate(z)

    solver = BestSoFar(SOLVERS["sqp"])
    problem = Counting(shift=jnp.asarray(0.0))
    state = solver.init(problem)
    step = eqx.filter_jit(optimisation_step)
    state, _ = step(problem, solver, state)
    traced = len(calls)
    assert traced > 0
    # A second step with new numbers in the problem and the state does not recompile.
    state, _ = step(eqx.tree_at(lambda p: p.shift, problem, jnp.asarray(1e-3)), solver, state)
    assert len(calls) == traced


def test_a_non_finite_step_of_the_lbfgs_augmented_lagrangian_stops_with_the_best_iterate():
    """A NaN iterate (a failed flight) under the driver's compiled step, as
    tests/optimise/test_optimise.py checks it on the glide: the L-BFGS augmented
    Lagrangian stops with status non_finite, keeps its last finite best iterate, and stays
    stopped."""
    assert_a_nan_iterate_stops_with_the_best(Rosenbrock(shift=jnp.asarray(0.0)), BestSoFar(SOLVERS["lbfgs"]))


def test_best_so_far_returns_the_best_iterate_after_a_failure():
    class FailsLater(Rosenbrock):
        def evaluate(self, z):
            ev = super().evaluate(z)
            # Beyond x = 0.2 the "flight" fails: the objective is NaN.
            bad = z[0] > 0.2
            return eqx.tree_at(lambda e: (e.objective, e.ok), ev, (jnp.where(bad, jnp.nan, ev.objective), ~bad & ev.ok))

    problem = FailsLater(shift=jnp.asarray(0.0))
    run = run_steps(problem, BestSoFar(AugmentedLagrangian(method="adam", learning_rate=0.2, inner_iterations=50)), 500)
    assert run.state.status == OptimiserStatus.non_finite
    best = run.state.best
    assert np.isfinite(float(best.objective)) and float(best.z[0]) <= 0.2
    # The best is the lowest violation among the finite iterates seen (none is feasible
    # to the tolerance here), as the history's rows show.
    worst = run.history.column("worst_violation")
    finite = np.isfinite(run.history.column("objective"))
    assert float(best.violation) == pytest.approx(np.min(worst[finite]))


def test_history_columns_are_named():
    run = run_steps(Rosenbrock(shift=jnp.asarray(0.0)), BestSoFar(SOLVERS["sqp"]), 5)
    assert run.history.columns[:3] == ["iteration", "line_search_halvings", "objective"]
    assert run.history.columns[-1] == "wall_time_s"
    np.testing.assert_array_equal(run.history.column("iteration"), np.arange(len(run.history.rows)))


def test_relaxed_qp_solves_a_linearisation_the_box_cannot_meet():
    """A row that no step inside the box can meet (d0 + d1 <= -1 with |d| <= 0.1): the
    plain interior point returns a point outside its constraints (what the SQP's
    inconsistency test sees), the relaxed QP the solution of the elastic problem (scipy's
    SLSQP on the QP with one slack per row), inside the box, with multipliers weight x
    slack; a 1e-12 relative change of the data moves it by rounding only."""
    from edla_jax.optimise.solvers import interior_point_qp, qp_residual, relaxed_qp

    B = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 3.0]])
    q = np.array([1.0, -1.0, 0.5])
    E, e = np.zeros((0, 3)), np.zeros(0)
    G, h = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]]), np.array([-1.0, -0.05])
    lo, hi = np.full(3, -0.1), np.full(3, 0.1)
    w = 1e3
    args = tuple(jnp.asarray(a) for a in (B, q, E, e, G, h, lo, hi))
    plain, _, _ = jax.jit(interior_point_qp)(*args)
    assert float(qp_residual(plain, *args[2:])) > 1e-3
    relaxed = jax.jit(lambda *a: relaxed_qp(*a, weight=w))
    d, _, y = relaxed(*args)
    d, y = np.asarray(d), np.asarray(y)

    def cost(x):
        return 0.5 * x[:3] @ B @ x[:3] + q @ x[:3] + 0.5 * w * x[3:] @ x[3:]

    ref = minimize(cost, np.concatenate([np.zeros(3), np.maximum(-h, 0.0)]), method="SLSQP", tol=1e-15,
                   bounds=[*zip(lo, hi), (0.0, None), (0.0, None)],
                   constraints=[{"type": "ineq", "fun": lambda x: h - G @ x[:3] + x[3:]}])
    # SLSQP to 1e-15 in the cost of an O(1) problem: its point is good to ~1e-8.
    np.testing.assert_allclose(d, ref.x[:3], atol=1e-8)
    assert np.all(d >= lo - 1e-12) and np.all(d <= hi + 1e-12)
    slack = np.maximum(G @ d - h, 0.0)
    np.testing.assert_allclose(y[:2], w * slack, rtol=1e-6, atol=1e-6)
    # Stationarity in d with the multipliers of the rows and the bounds.
    A = np.concatenate([G, np.eye(3), -np.eye(3)])
    np.testing.assert_allclose(B @ d + q + A.T @ y, 0.0, atol=1e-7)
    moved = tuple(jnp.asarray(a * (1.0 + 1e-12)) for a in (B, q, E, e, G, h, lo, hi))
    d2, _, _ = relaxed(*moved)
    np.testing.assert_allclose(np.asarray(d2), d, rtol=0, atol=1e-10)
