"""Batched optimisation: one optimisation problem for a whole batch of entry states or
vehicle parameters, e.g. the Shuttle maximum-crossrange problem over a grid of entry
flight-path angles and speeds (an entry corridor / reachable-footprint map).

A member is the base problem with the member's values of the batch keys written in
(:data:`BATCH_KEYS`: the dispersible inputs less the control nodes and offsets, which are
the optimiser's unknowns), by a dispersion model's ``apply`` inside the vmapped function:
only the member values are batched, every other leaf of the problem is shared. The initial
guess of the controls, the final-time guess and the objective scales are the base
problem's, for every member.

Drivers (:func:`optimise_batch`):

* ``"one_call"``: ``jit(vmap(solve_optimisation))``: a vmapped ``while_loop`` runs until its slowest
  member has finished, computing every member's step each time (finished members are
  carried unchanged), so its cost is members x the slowest member's iterations;
* ``"steps"``: ``jit(vmap(step))`` per iteration from Python, with a callback after each
  (progress, checkpoints); with ``compact`` only the running members are stepped,
  gathered into batches of at most ``chunk`` members padded to a power of two (one
  compile per size), so the cost follows the sum of the members' iterations; the numbers
  are those of the full-batch step to rounding (a different batch size is a different
  compiled program).

Every timing excludes compilation, which is timed apart by ahead-of-time lowering and
compiling the same functions.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..dispersion import DISPERSIBLE_KEYS, Dispersion, DispersionInputs, DispersionKeyError, DispersionModel, Normal
from ..dispersion import build_dispersion_model, nominal_problem
from .nominal import TrajectoryOptimisation
from .solvers import AbstractSolver, OptimiserStatus, finish, restart, solve_optimisation, worst_violation

__all__ = [
    "BATCH_KEYS",
    "HISTORY_COLUMNS",
    "BatchProblem",
    "BatchRun",
    "MemberEvaluation",
    "build_batch",
    "bucket_size",
    "evaluate_members",
    "init_members",
    "optimise_batch",
    "solve_member",
    "solve_members",
    "step_members",
    "step_subset",
]

#: The dispersible inputs less the control offsets (the controls are the unknowns).
BATCH_KEYS = tuple(k for k in DISPERSIBLE_KEYS if not k.startswith("controls."))
# Keys that need the models wrapped (nominal_problem) to have a leaf to write.
_WRAPPED_KEYS = {k for k in BATCH_KEYS if k.startswith(("vehicle.aero.", "vehicle.heating.", "atmosphere."))
                 } | {"vehicle.nose_radius_m"}


class MemberEvaluation(eqx.Module):
    """One member's decision vector evaluated (a leading member axis when batched; SI)."""

    objective: jax.Array
    worst_violation: jax.Array
    final_state: jax.Array
    t_final_s: jax.Array
    peak_heat_rate_W_m2: jax.Array
    peak_load_factor_g: jax.Array
    downrange_m: jax.Array
    alpha_nodes_rad: jax.Array
    bank_nodes_rad: jax.Array
    alpha_span_s: jax.Array
    bank_span_s: jax.Array
    z: jax.Array


class BatchProblem(eqx.Module):
    """The shared optimisation problem and how a member's values are written into it.

    ``order`` maps the batch's key order to ``model.keys`` (sorted)."""

    prob: TrajectoryOptimisation
    model: DispersionModel
    order: tuple[int, ...] = eqx.field(static=True)

    def member(self, values: jax.Array) -> TrajectoryOptimisation:
        """The problem of one member (``values``: (keys,), the batch's key order)."""
        inputs = DispersionInputs(values=values[jnp.asarray(self.order)], log_density_nodes=jnp.zeros((0,)),
                                  wind_nodes_mps=jnp.zeros((2, 0)))
        base = self.model.apply(self.prob.base, inputs)
        return eqx.tree_at(lambda p: p.base, self.prob, base)


def build_batch(optimisation: TrajectoryOptimisation, keys: Sequence[str], *, entry_frame: str = "relative",
                entry_position: str = "altitude", nominal: Mapping[str, float] | None = None) -> BatchProblem:
    """The :class:`BatchProblem` of ``optimisation`` over the inputs ``keys`` (names of
    :data:`BATCH_KEYS`, in the unit of their names): a member's values are written into the
    problem by a dispersion model's ``apply`` (:func:`~edla_jax.dispersion.build_dispersion_model`;
    ``entry_frame``, ``entry_position`` and ``nominal`` as there).

    Raises:
        DispersionKeyError: for a key that is not a batch key, or not for this problem.
    """
    keys = tuple(keys)
    for key in keys:
        if key not in BATCH_KEYS:
            hint = " (the control nodes are the optimiser's unknowns)" if key.startswith("controls.") else ""
            raise DispersionKeyError(key, "a batch key: one of " + ", ".join(BATCH_KEYS) + hint)
    base = optimisation.base
    dispersion = Dispersion(vary={k: Normal(std=0.0) for k in keys})
    model = build_dispersion_model(base, dispersion, entry_frame=entry_frame, entry_position=entry_position,
                                   nominal=nominal)
    if any(k in _WRAPPED_KEYS for k in keys):
        # Scale factors of 1 and a zero density perturbation: the nominal's physics, with
        # a leaf for every such key.
        optimisation = eqx.tree_at(lambda p: p.base, optimisation, nominal_problem(base, model))
    order = tuple(keys.index(k) for k in model.keys)
    return BatchProblem(optimisation, model, order)


# ------------------------------------------------------------------ pure solves

def solve_member(batch: BatchProblem, solver: AbstractSolver, iterations: int, values: jax.Array):
    """One member alone: :func:`~edla_jax.optimise.solve_optimisation` of ``batch.member(values)``."""
    return solve_optimisation(batch.member(values), solver, iterations)


def solve_members(batch: BatchProblem, solver: AbstractSolver, iterations: int, values: jax.Array):
    """Every member (``values``: (members, keys)): ``vmap`` of :func:`solve_member` over
    the values only (the problem's other leaves are shared). Returns the batched final
    state."""
    return jax.vmap(lambda v: solve_member(batch, solver, iterations, v))(values)


def init_members(batch: BatchProblem, solver: AbstractSolver, values: jax.Array):
    """Batched initial solver state."""
    return jax.vmap(lambda v: solver.init(batch.member(v)))(values)


def step_members(batch: BatchProblem, solver: AbstractSolver, values: jax.Array, states, max_iterations: jax.Array):
    """One iteration of every member still running below ``max_iterations`` (traced, so
    a resume with more iterations does not recompile); the others are carried unchanged,
    as the batched ``while_loop`` of :func:`solve_members` does. Returns the states and
    each member's worst scaled violation at the point its step evaluated."""

    def one(v, s):
        new, report = solver.step(batch.member(v), s)
        go = (s.status == OptimiserStatus.running) & (s.iteration < max_iterations)
        return jax.tree.map(lambda a, b: jnp.where(go, a, b), new, s), report.worst_violation

    return jax.vmap(one)(values, states)


def step_subset(batch: BatchProblem, solver: AbstractSolver, values: jax.Array, states, max_iterations: jax.Array,
                pad: jax.Array):
    """:func:`step_members` of the members ``pad`` (indices, repeats allowed) only, written
    back into the full batched ``states``. A repeated index computes the same step twice
    and writes the same numbers twice (the pad to a bucket size)."""
    sub = jax.tree.map(lambda x: x[pad], states)
    new, worst = step_members(batch, solver, values[pad], sub, max_iterations)
    return jax.tree.map(lambda full, x: full.at[pad].set(x), states, new), worst


def bucket_size(running: int, members: int) -> int:
    """The compacted batch size for ``running`` members: the next power of two, at most
    ``members`` (one compile per size: at most log2(members) of them)."""
    size = 1
    while size < running:
        size *= 2
    return min(size, members)


def evaluate_members(batch: BatchProblem, values: jax.Array, z: jax.Array) -> MemberEvaluation:
    """Objective, worst scaled violation, final state and path peaks of each member's
    decision vector ``z`` (members, n)."""

    def one(v, zz):
        p = batch.member(v)
        ev = p.evaluate(zz)
        info = ev.info
        problem, t_final, _ = p.unpack(zz)
        return MemberEvaluation(
            objective=ev.objective, worst_violation=worst_violation(p.violations(ev)), final_state=info.final_state,
            t_final_s=info.t_final_s, peak_heat_rate_W_m2=info.peak_heat_rate_W_m2,
            peak_load_factor_g=info.peak_load_factor_g, downrange_m=info.downrange_m,
            alpha_nodes_rad=problem.controls.alpha.nodes_rad, bank_nodes_rad=problem.controls.bank.nodes_rad,
            alpha_span_s=jnp.stack([problem.controls.alpha.start, problem.controls.alpha.end]),
            bank_span_s=jnp.stack([problem.controls.bank.start, problem.controls.bank.end]),
            z=zz,
        )

    return jax.vmap(one)(values, z)


class _Compiled:
    """AOT-compiled jitted functions of the batch (the problem passed as an argument, so
    its numbers are not baked into the program as constants), with their compile times."""

    def __init__(self, batch: BatchProblem, solver: AbstractSolver, iterations: int):
        self.dyn, self.static = eqx.partition(batch, eqx.is_array)
        self.solver, self.iterations = solver, iterations
        self.compile_s: dict[str, float] = {}
        self._fns: dict[str, Any] = {}

    def _batch(self, dyn) -> BatchProblem:
        return eqx.combine(dyn, self.static)

    def get(self, name: str, *args):
        """The compiled function ``name`` (``step_<size>``: :func:`step_subset` of that many
        members), compiled for ``args`` on first use."""
        if name not in self._fns:
            o, n = self.solver, self.iterations
            if name.startswith("step_"):
                fn = lambda d, v, s, m, p: step_subset(self._batch(d), o, v, s, m, p)  # noqa: E731
            else:
                fn = {
                    "single": lambda d, v: solve_member(self._batch(d), o, n, v),
                    "solve": lambda d, v: solve_members(self._batch(d), o, n, v),
                    "init": lambda d, v: init_members(self._batch(d), o, v),
                    "step": lambda d, v, s, m: step_members(self._batch(d), o, v, s, m),
                    "evaluate": lambda d, v, z: evaluate_members(self._batch(d), v, z),
                }[name]
            t0 = time.perf_counter()
            self._fns[name] = self._compile(name, fn, args)
            self.compile_s[name] = time.perf_counter() - t0
        return self._fns[name]

    def _compile(self, name: str, fn, args):
        # Kept where the command line keeps executables (a repeated command loads the
        # batched steps instead of tracing them); the key holds what the arguments do not
        # show: the solver, the iteration limit and the batch's non-array leaves. Loops over
        # the members' vectors run faster by XLA:CPU's fusion emitters than by the
        # elemental ones that the optimise command's process takes for its other programs.
        from ..simulation.executable_cache import cache_directory, compile_cached, fusion_emitters

        if cache_directory() is None:
            return jax.jit(fn).lower(self.dyn, *args).compile()
        extra = (f"{name} iterations={self.iterations} solver={self.solver!r} "
                 f"static={jax.tree_util.tree_leaves(self.static)!r}")
        return compile_cached(fn, (self.dyn, *args), name="optimise-batch", extra=extra,
                              compiler_options=fusion_emitters())

    def __call__(self, name: str, *args):
        return self.get(name, *args)(self.dyn, *args)


@dataclass
class BatchRun:
    """What :func:`optimise_batch` returns (host values).

    Attributes:
        states: the batched final solver states (a leading member axis).
        single: the final state of ``single_member`` solved alone (unbatched).
        members: every member's best decision vector evaluated (:class:`MemberEvaluation`).
        single_member: the single solve's answer evaluated.
        history: per iteration (``steps`` driver; one row for ``one_call``): the columns of
            :data:`HISTORY_COLUMNS`.
        single_wall_time_s, batch_wall_time_s: the solves' wall times, compile excluded.
        compile_s: compile time of each compiled function.
        resumed_from_iteration: the iteration a resumed run continued from.
    """

    states: Any
    single: Any
    members: MemberEvaluation
    single_member: MemberEvaluation
    history: list[list[float]]
    single_wall_time_s: float
    batch_wall_time_s: float
    compile_s: dict[str, float]
    resumed_from_iteration: int


#: Columns of a batch run's history.
HISTORY_COLUMNS = ["iteration", "running", "converged", "non_finite", "max_worst_violation_running", "batch_size",
                   "wall_time_s"]


def optimise_batch(
    batch: BatchProblem,
    solver: AbstractSolver,
    values: np.ndarray,
    iterations: int,
    *,
    single_member: int = 0,
    driver: str = "steps",
    compact: bool = True,
    chunk: int = 32,
    states=None,
    history: list[list[float]] | None = None,
    on_iteration: Callable[[Any, list[list[float]]], None] | None = None,
) -> BatchRun:
    """Solve ``batch`` for every member (``values``: (members, keys), the batch's key
    order) and member ``single_member`` alone (timed in the same run).

    Args:
        solver: the solver (e.g. ``SolverOptions(...).solver()``).
        iterations: the iteration limit per member.
        driver: ``"steps"`` or ``"one_call"`` (see the module docstring).
        compact, chunk: the steps driver's compaction.
        states, history: continue a steps run (a checkpoint).
        on_iteration: ``on_iteration(states, history)`` after every steps iteration.
    """
    values = jnp.asarray(values, dtype=float)
    members = int(values.shape[0])
    if driver not in ("steps", "one_call"):
        raise ValueError(f"driver: expected 'steps' or 'one_call', got {driver!r}")
    if not 0 <= single_member < members:
        raise ValueError(f"single_member: expected a member index below {members}, got {single_member}")
    fns = _Compiled(batch, solver, iterations)

    # One member alone (unbatched solve), timed after its compile.
    v_single = values[single_member]
    fns.get("single", v_single)
    t0 = time.perf_counter()
    single = jax.block_until_ready(fns("single", v_single))
    single_s = time.perf_counter() - t0

    history = [] if history is None else list(history)
    resumed_from = 0
    if driver == "one_call":
        fns.get("solve", values)
        t0 = time.perf_counter()
        states = jax.block_until_ready(fns("solve", values))
        batch_s = time.perf_counter() - t0
        history.append(_batch_history_row(states, 0.0, batch_s, members))
    else:
        if states is None:
            states = fns("init", values)
        else:
            resumed_from = int(np.max(np.asarray(states.iteration)))
            states = restart(states)  # members stopped by the iteration limit may go on
        limit = jnp.asarray(iterations, dtype=states.iteration.dtype)
        if not compact:
            fns.get("step", values, states, limit)
        wall0 = history[-1][-1] if history else 0.0

        def running(s):
            return (np.asarray(s.status) == OptimiserStatus.running) & (np.asarray(s.iteration) < iterations)

        run = running(states)
        last_worst = np.zeros(members)
        t0 = time.perf_counter()
        compile_in_loop = 0.0
        while run.any():
            idx = np.flatnonzero(run)
            if not compact:
                size = members
                states, worst = fns("step", values, states, limit)
                last_worst[idx] = np.asarray(worst)[idx]
            else:
                # Compaction: step only the running members, in chunks of at most `chunk`
                # (each padded to a power of two by repeating one of its members), so that
                # the cost follows the running count, not the slowest member.
                size = 0
                for lo in range(0, len(idx), chunk):
                    part = idx[lo:lo + chunk]
                    bucket = bucket_size(len(part), min(chunk, members))
                    size += bucket
                    pad = jnp.asarray(np.concatenate([part, np.full(bucket - len(part), part[0])]))
                    name = f"step_{bucket}"
                    if name not in fns.compile_s:
                        fns.get(name, values, states, limit, pad)
                        compile_in_loop += fns.compile_s[name]
                    states, worst = fns(name, values, states, limit, pad)
                    last_worst[part] = np.asarray(worst)[:len(part)]
            run = running(states)  # the host sync of this iteration
            worst_running = float(np.max(last_worst[run])) if run.any() else 0.0
            now = time.perf_counter()
            history.append(_batch_history_row(states, worst_running, wall0 + now - t0 - compile_in_loop, size))
            if on_iteration is not None:
                on_iteration(states, history)
        batch_s = time.perf_counter() - t0 - compile_in_loop
        states = finish(states, iterations)

    # Each member's best iterate (its initial guess if none was finite).
    z0 = jax.vmap(lambda v: batch.member(v).initial_z())(values)
    finite = jnp.isfinite(states.best.objective)[:, None]
    best_z = jnp.where(finite, states.best.z, z0)
    # One evaluation of every member and (last row) of the single solve's answer.
    both = jax.tree.map(np.asarray, fns("evaluate", jnp.concatenate([values, v_single[None]]),
                                        jnp.concatenate([best_z, single.best.z[None]])))
    return BatchRun(
        states=states, single=single, members=jax.tree.map(lambda x: x[:-1], both),
        single_member=jax.tree.map(lambda x: x[-1], both), history=history, single_wall_time_s=single_s,
        batch_wall_time_s=batch_s, compile_s=dict(fns.compile_s), resumed_from_iteration=resumed_from,
    )


def _batch_history_row(states, worst_running: float, wall: float, size: int) -> list[float]:
    """One row of :data:`HISTORY_COLUMNS`."""
    status = np.asarray(states.status)
    running = status == OptimiserStatus.running
    return [float(np.max(np.asarray(states.iteration))), float(running.sum()),
            float((status == OptimiserStatus.converged).sum()), float((status == OptimiserStatus.non_finite).sum()),
            worst_running, float(size), wall]
