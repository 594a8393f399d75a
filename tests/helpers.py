"""What the tests share: the repository's folders, one central-difference helper, and a
summary without its wall times (to compare two runs of one command).

Central differences ``(f(x + h) - f(x - h)) / 2h`` in float64 have a truncation error
O(h^2 f''') and a rounding error O(eps f / h); each test chooses ``h`` for its function's
scale and states the tolerance that follows.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
DATA = ROOT / "tests" / "data"


def without_wall_times(summary):
    """``summary`` (a ``summary.json``'s content) less every ``wall_time_s`` entry, at any
    depth: what two runs of one command must agree on."""
    if isinstance(summary, dict):
        return {k: without_wall_times(v) for k, v in summary.items() if k != "wall_time_s"}
    if isinstance(summary, list):
        return [without_wall_times(v) for v in summary]
    return summary


def central_difference(f, x, step):
    """d f / d x at ``x`` by a central difference of ``step`` (f scalar or array valued;
    ``x`` a scalar, or an array moved along ``step`` as a direction)."""
    return (np.asarray(f(x + step)) - np.asarray(f(x - step))) / (2.0 * np.linalg.norm(np.atleast_1d(step))
                                                                    if np.ndim(step) else 2.0 * step)


def central_difference_jacobian(f, z, step):
    """The Jacobian ``d f / d z`` (outputs x inputs) of a vector function of a vector by
    central differences, ``step`` a scalar or one step per input."""
    z = np.asarray(z, dtype=float)
    steps = np.broadcast_to(np.asarray(step, dtype=float), z.shape)
    eye = np.eye(z.shape[0])
    columns = [(np.asarray(f(z + steps[k] * eye[k])) - np.asarray(f(z - steps[k] * eye[k]))) / (2.0 * steps[k])
               for k in range(z.shape[0])]
    return np.stack(columns, axis=-1)


#: The relative change of an input that stands for another CPU's rounding: a few ulps of
#: float64 (2.2e-16), more than any reordering of a sum or a fused multiply-add moves a
#: value by, so that an answer steady under it is steady on any machine.
ROUNDING = 1e-12


def perturbed(x, relative=ROUNDING):
    """``x`` (a number or an array) times ``1 + relative``, in float64."""
    return np.asarray(x, dtype=float) * (1.0 + relative) if np.ndim(x) else float(x) * (1.0 + relative)


def assert_rounding_robust(run, perturbations, quantities, tol, reference=None, check=None):
    """Assert that an optimisation's asserted quantities survive a rounding-level change of
    its inputs: what a test asserts must hold on any CPU, so it must be a converged answer
    or a property with a margin that such a change cannot cross.

    Args:
        run: ``run(perturbation)`` solves the test's problem with its inputs changed as
            ``perturbation`` says (``None``: unchanged) and returns the result.
        perturbations: what ``run`` is called with, e.g. ``[("guess", +1e-12),
            ("entry_speed", -1e-12)]``.
        quantities: ``quantities(result)`` returns a dict of the asserted quantities
            (numbers or arrays).
        tol: name -> the absolute tolerance the test asserts that quantity to (in its
            unit); a perturbed value must lie within it of the unperturbed one.
        reference: the unperturbed result (default ``run(None)``): the test's own.
        check: ``check(result)`` runs the test's own assertions on a perturbed result.

    Returns:
        perturbation -> name -> the largest absolute change, for the record.
    """
    base = quantities(run(None) if reference is None else reference)
    moved = {}
    for p in perturbations:
        result = run(p)
        if check is not None:
            check(result)
        values = quantities(result)
        moved[p] = {}
        for name, limit in tol.items():
            change = float(np.max(np.abs(np.asarray(values[name], dtype=float) - np.asarray(base[name], dtype=float))))
            moved[p][name] = change
            if os.environ.get("ROUNDING_REPORT"):  # the changes, printed for a record (with pytest -s)
                print(f"rounding check: {p!r} moved {name} by {change:.3g} (tolerance {limit:.3g})")
            assert change <= limit, (f"{name} moved by {change:.3g} (> {limit:.3g}) under the input change {p!r}: "
                                     "the answer follows the rounding")
    return moved


def assert_a_nan_iterate_stops_with_the_best(problem, solver) -> None:
    """Three steps of ``solver`` on ``problem`` by the optimisation driver's compiled step,
    then a NaN iterate (a failed flight makes one, as a NaN gradient step would): the run
    stops with status non_finite, keeps its last finite best iterate, and stays stopped."""
    import equinox as eqx
    import jax.numpy as jnp

    from edla_jax.optimise import OptimiserStatus
    from edla_jax.optimise.solvers import driver

    step = driver._step_jit  # the driver's compiled step (shared compile)
    state = solver.init(problem)
    for _ in range(3):
        state, _ = step(problem, solver, state)
    assert state.status == OptimiserStatus.running
    finite_best = np.asarray(state.best.z)
    state = eqx.tree_at(lambda s: s.inner.z, state, jnp.full_like(state.z, jnp.nan))
    state, _ = step(problem, solver, state)
    assert state.status == OptimiserStatus.non_finite
    assert np.all(np.isfinite(np.asarray(state.best.z)))
    np.testing.assert_array_equal(np.asarray(state.best.z), finite_best)
    again, _ = step(problem, solver, state)
    assert int(again.iteration) == int(state.iteration)


class LosesAnInterrupt:
    """An object whose finaliser takes a SIGINT: what a ``__del__`` raises (as what a
    garbage-collector callback raises) Python ignores, so an interrupt is lost there.
    Made and dropped in one statement, it loses one at once."""

    def __del__(self):
        signal.raise_signal(signal.SIGINT)
