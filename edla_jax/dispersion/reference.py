"""The adaptive reference flights of a dispersion: one compiled program of one flight.

The automatic step's check (:func:`~edla_jax.dispersion.choose_rk4_step`) flies a few
samples with the adaptive solver, and the footprint figure marks where the undispersed
flight lands. Both are flights of a problem of the dispersion's own structure (the
nominal wrapped by :func:`~edla_jax.dispersion.nominal_problem`, with or without a
sample's inputs written in), so both run one program: :func:`reference_outcome`, the
outcome of :func:`~edla_jax.simulation.simulate` on one problem.

The samples' problems are built by one small vmapped program (the model's ``apply``) and
read back to the host; each is then flown through the one-flight program. A vmapped
adaptive flight would be a second, larger program: its batched ``while`` loops and event
searches take longer to trace and compile than the one flight's, and it would serve the
check alone. Flown one by one, the few reference samples cost milliseconds each.

Where the command line keeps executables, the one-flight program is kept on disk
(:func:`~edla_jax.simulation.executable_cache.cached_program`), so a later command that
needs only the nominal (a run whose step choice is already known) loads it instead of
tracing the adaptive solver.
"""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np

from ..simulation import EntryProblem, FlightOutcome, simulate
from ..simulation.executable_cache import cached_program
from .model import DispersionInputs, DispersionModel, nominal_problem
from .runner import outcome_of_trajectory

__all__ = ["nominal_outcome", "reference_outcome", "reference_outcomes"]


def reference_outcome(problem: EntryProblem, levels_m) -> FlightOutcome:
    """The adaptive flight of one (dispersed or nominal) problem as a
    :class:`~edla_jax.simulation.FlightOutcome`, the envelope altitudes at the speeds
    ``levels_m`` (m/s): what the dispersion's ``"diffrax"`` integrator computes per sample."""
    return outcome_of_trajectory(simulate(problem), levels_m)


_reference_jit = eqx.filter_jit(reference_outcome)


@jax.jit
def _dispersed_problems(model: DispersionModel, problem: EntryProblem, inputs: DispersionInputs) -> EntryProblem:
    return jax.vmap(lambda x: model.apply(problem, x))(inputs)


def _on_host(tree):
    # Every leaf a NumPy array (0-d ones too), so that the nominal and each sample are
    # arguments of one structure and one kept program.
    return jax.tree_util.tree_map(np.asarray, jax.device_get(tree))


def _program(problem, levels_m):
    return cached_program(reference_outcome, _reference_jit, (problem, levels_m), name="dispersion-reference")


def reference_outcomes(model: DispersionModel, problem: EntryProblem, levels_m, inputs: DispersionInputs) -> FlightOutcome:
    """The adaptive flights of the samples ``inputs`` (a leading batch axis), one by one
    through :func:`reference_outcome`'s program, stacked on the host (NumPy leaves).

    Args:
        model: the dispersion model.
        problem: the nominal problem wrapped by :func:`~edla_jax.dispersion.nominal_problem`.
        levels_m: the envelope's speed levels, m/s.
        inputs: the samples' inputs (e.g. ``model.sample_batch(indices)``).
    """
    batched = _on_host(_dispersed_problems(model, problem, inputs))
    count = int(np.shape(inputs.values)[0])
    levels = np.asarray(levels_m, dtype=float)
    samples = [jax.tree_util.tree_map(lambda leaf, i=i: leaf[i], batched) for i in range(count)]
    program = _program(samples[0], levels)
    outcomes = jax.device_get([program(p, levels) for p in samples])  # dispatched back to back
    return jax.tree_util.tree_map(lambda *leaves: np.stack(leaves), *outcomes)


def nominal_outcome(model: DispersionModel, problem: EntryProblem, levels_m) -> FlightOutcome:
    """The adaptive flight of the undispersed problem (``problem`` unwrapped; the wrapping's
    factors 1 and zero perturbations leave its physics exactly the nominal's), through the
    reference samples' program (NumPy leaves)."""
    levels = np.asarray(levels_m, dtype=float)
    wrapped = _on_host(nominal_problem(problem, model))
    return jax.device_get(_program(wrapped, levels)(wrapped, levels))
