"""Batched, sharded execution of a dispersion, with a checkpoint per batch and resume.

Samples are processed in batches of a fixed size, so memory is bounded by the batch size
whatever the sample count (10^6 samples run in the memory of one batch plus the
per-sample outcomes, about 0.5 kB each). Every batch is one call of a single compiled
program: ``vmap`` over sample indices of ``sample -> apply -> integrate -> outcome``,
with the index array sharded over a 1-D :class:`jax.sharding.Mesh` of every device JAX
sees (``jax.devices()``: one CPU, several GPUs, or every device of every host after
``jax.distributed.initialize``); the batch is padded to a multiple of the device count
and the last batch to the batch size (the padding repeats the last index and is
discarded), so nothing recompiles.

Several processes (:mod:`edla_jax.distributed`): each process builds the global index
array from the same host indices (each puts its own devices' shards), runs the same
program, and gathers every outcome back (an all-gather onto every device), so every
process holds every sample and the same statistics; the stopping rule's decision is
process 0's (:mod:`edla_jax.dispersion.distributed`).

A sample's outcome depends only on its index (its random numbers come from
``fold_in(key(seed), i)``), so the batch size, the device count and a resume do not
change any result.

Long runs: after each batch, ``on_batch`` receives its inputs and outcomes (a caller
writes its checkpoint there, and shows progress); a run given the batches of an earlier
run (``done``) continues after them. The results do not depend on where a run was
interrupted.
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..guidance import GuidedSimulation
from ..simulation import (
    EntryProblem,
    FlightOutcome,
    Trajectory,
    TrajectoryStatus,
    simulate,
    simulate_fixed_step,
    simulate_fixed_step_lanes,
)
from ..simulation.executable_cache import cached_program, compile_cached
from .batches import Batch
from .distributed import from_first
from .model import DispersionInputs, DispersionModel, nominal_problem

__all__ = [
    "ACCELERATOR_LANES",
    "CPU_LANES",
    "Batch",
    "RunRecord",
    "SharedFixedStepBatches",
    "batch_rows",
    "default_lanes",
    "first_crossing",
    "guided_outcome",
    "navigation_error",
    "make_batch_function",
    "outcome_of_trajectory",
    "outcomes_for_inputs",
    "padded_indices",
    "run_samples",
    "sample_outcome",
]


def first_crossing(x: jax.Array, y: jax.Array, levels: jax.Array) -> jax.Array:
    """``y`` at the first downward crossing of each level by ``x`` along a sequence
    (linear interpolation in the interval); NaN where ``x`` never crosses the level."""
    ok = (x[None, :-1] > levels[:, None]) & (x[None, 1:] <= levels[:, None])
    k = jnp.argmax(ok, axis=1)
    found = jnp.any(ok, axis=1)
    x0, x1, y0, y1 = x[k], x[k + 1], y[k], y[k + 1]
    w = (x0 - levels) / jnp.where(found, x0 - x1, 1.0)
    return jnp.where(found, y0 + w * (y1 - y0), jnp.nan)


def outcome_of_trajectory(traj: Trajectory, levels_m: jax.Array) -> FlightOutcome:
    """The :class:`~edla_jax.simulation.FlightOutcome` of an adaptive trajectory, with the
    altitude at the first downward crossing of each speed level."""
    # simulate() fills the grid points after the end with the final state, so the grid
    # read in full is "flown points, then the end": its last crossing interval runs from
    # the last flown point to the exact final state.
    fields = {name: getattr(traj, name) for name in FlightOutcome.__dataclass_fields__ if name != "envelope_altitude_m"}
    return FlightOutcome(**fields, envelope_altitude_m=first_crossing(traj.state[:, 3], traj.state[:, 0], levels_m))


def sample_outcome(problem: EntryProblem, integrator: str, rk4_dt_s: float, levels_m: jax.Array) -> FlightOutcome:
    """Integrate one (already dispersed) problem and keep its outcome.

    ``integrator`` is ``"diffrax"`` (:func:`edla_jax.simulation.simulate`, the nominal's
    solver, tolerances, events and refined peaks unchanged) or ``"rk4"``
    (:func:`edla_jax.simulation.simulate_fixed_step` with step ``rk4_dt_s``).
    """
    if integrator == "diffrax":
        return outcome_of_trajectory(simulate(problem), levels_m)
    if integrator != "rk4":
        raise ValueError(f"integrator: expected 'diffrax' or 'rk4' (choose an 'auto' step with "
                         f"choose_rk4_step first), got {integrator!r}")
    return simulate_fixed_step(problem, rk4_dt_s, levels_m)


#: The stream of ``fold_in(key(seed), sample)`` a guided sample's navigation error is
#: drawn from (apart from the dispersion's inputs, which use streams below 30 000).
NAVIGATION_STREAM = 30_000


def navigation_error(model: DispersionModel, guidance: GuidedSimulation, index) -> jax.Array:
    """Sample ``index``'s constant navigation error, (7,) in the state's units."""
    key = jax.random.fold_in(jax.random.fold_in(jax.random.key(model.seed), index), NAVIGATION_STREAM)
    return guidance.navigation_sigma * jax.random.normal(key, guidance.navigation_sigma.shape, dtype=float)


def guided_outcome(model: DispersionModel, problem: EntryProblem, guidance: GuidedSimulation, levels_m, index,
                   history: bool = False):
    """One guided sample: its inputs, and the flight of the dispersed problem with the
    guidance in the loop (the navigation error drawn from the sample's own stream), with
    its per-cycle history when ``history`` (static)."""
    inputs = model.sample(index)
    error = navigation_error(model, guidance, index)
    return inputs, guidance(model.apply(problem, inputs), navigation_error=error, envelope_speeds_mps=levels_m,
                            history=history)


def _guided_batch(model: DispersionModel, problem: EntryProblem, guidance: GuidedSimulation, levels_m, indices):
    return jax.vmap(lambda i: guided_outcome(model, problem, guidance, levels_m, i))(indices)


_guided_batch_jit = jax.jit(_guided_batch)


def _mesh(devices=None) -> Mesh:
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.asarray(devices), ("samples",))


@functools.partial(jax.jit, static_argnames=("integrator", "rk4_dt_s"))
def _batch(model: DispersionModel, problem: EntryProblem, levels_m, indices, integrator: str, rk4_dt_s: float):
    # One compiled program per (model structure, problem structure, shapes, integrator):
    # the model and problem are arguments, not constants, so a second run (another
    # batch, a resume, a test) reuses the compilation.
    def one(index):
        inputs = model.sample(index)
        return inputs, sample_outcome(model.apply(problem, inputs), integrator, rk4_dt_s, levels_m)

    return jax.vmap(one)(indices)


@functools.partial(jax.jit, static_argnames=("integrator",))
def outcomes_for_inputs(model: DispersionModel, problem: EntryProblem, levels_m, inputs: DispersionInputs,
                        integrator: str, rk4_dt_s: float) -> FlightOutcome:
    """The batched path for given inputs (a leading batch axis on ``inputs``) instead of
    drawn ones: what :func:`run_samples` computes after sampling (to plant samples, or to
    differentiate through them). The fixed step ``rk4_dt_s`` (s) is an argument of the
    program, not a constant of it: one compilation serves every step (the step
    selection's candidates)."""
    return jax.vmap(lambda x: sample_outcome(model.apply(problem, x), integrator, rk4_dt_s, levels_m))(inputs)


def _lanes_batch(model: DispersionModel, problem: EntryProblem, levels_m, rk4_dt_s, indices, lanes: int,
                 state_form: str = "auto"):
    # One device's share of a batch on the rk4 path: the samples stream through `lanes`
    # trajectories at a time (simulate_fixed_step_lanes), so no lane waits for the
    # longest flight of the batch; the outcomes equal sample_outcome's. The step is an
    # argument (a traced scalar, s): one compilation serves every step, the step
    # selection's candidates and the run alike.
    inputs = jax.vmap(model.sample)(indices)
    return inputs, simulate_fixed_step_lanes(lambda x: model.apply(problem, x), inputs, rk4_dt_s, levels_m,
                                             state_form=state_form, lanes=lanes)


@functools.lru_cache(maxsize=16)
def _sharded_lanes_batch(mesh: Mesh, lanes: int, state_form: str = "auto"):
    # Cached per (mesh, lanes, state form), so that later runs of the same process (another
    # dispersion, a resume, a test) reuse the traced and compiled program, as _batch's
    # module-level jit does for the vmapped path.
    return jax.jit(
        jax.shard_map(
            functools.partial(_lanes_batch, lanes=lanes, state_form=state_form),
            mesh=mesh,
            in_specs=(PartitionSpec(), PartitionSpec(), PartitionSpec(), PartitionSpec(), PartitionSpec("samples")),
            out_specs=PartitionSpec("samples"),
            # The per-device loop carries values that differ per device; nothing in it
            # communicates across devices.
            check_vma=False,
        )
    )


# What a batch returns, as a tree definition built without tracing the program.
_OUTPUT_STRUCTURE = jax.tree_util.tree_structure(
    (DispersionInputs(0.0, 0.0, 0.0), FlightOutcome(*([0.0] * len(FlightOutcome.__dataclass_fields__))))
)


#: Trajectories in flight at once per device on the rk4 path. On a CPU device (one core)
#: larger lane counts are split across the cores' threads and compete with the other
#: devices, smaller ones pay the loop's per-operation overhead
#: (experiments/bench_dispersion.py measures it). An accelerator wants the whole
#: per-device batch in flight.
CPU_LANES = 1024
ACCELERATOR_LANES = 1 << 16


def default_lanes(devices=None) -> int:
    """The rk4 lane count for the platform of ``devices`` (default: JAX's devices)."""
    devices = jax.devices() if devices is None else list(devices)
    return CPU_LANES if devices[0].platform == "cpu" else ACCELERATOR_LANES


def make_batch_function(
    model: DispersionModel,
    problem: EntryProblem,
    integrator: str,
    rk4_dt_s: float,
    levels_m: np.ndarray,
    devices=None,
    lanes: int | None = None,
    state_form: str = "auto",
    guidance: GuidedSimulation | None = None,
) -> tuple[Callable[[np.ndarray], tuple[DispersionInputs, FlightOutcome]], int]:
    """A compiled ``indices (B,) -> (inputs, outcomes)`` sharded over ``devices`` (default:
    every device), and the device count (B must be a multiple of it).

    The index array is sharded along the mesh axis ``samples``; the model, the problem
    and the levels are replicated; the outputs come back sharded like the indices and
    are gathered to the host (from every process, under ``jax.distributed``). The
    ``diffrax`` path is one vmap partitioned by XLA; the ``rk4`` path runs
    :func:`edla_jax.simulation.simulate_fixed_step_lanes` on each device's share
    (``shard_map``) with ``lanes`` trajectories in flight (default :func:`default_lanes`),
    integrating ``state_form`` (:func:`edla_jax.simulation.simulate_fixed_step`). With
    ``guidance``, every sample is flown in closed loop instead
    (:func:`guided_outcome`; ``integrator`` is not used).

    The function has three attributes: ``launch(indices, dt_s=None)`` dispatches a batch
    (the rk4 path's step is an argument of its program: ``dt_s`` overrides ``rk4_dt_s``
    without a new compilation), ``fetch(out)`` waits for it and brings it to the host,
    and ``prepare(B)`` builds the program for batches of B samples ahead of the first.
    """
    if guidance is None and integrator not in ("diffrax", "rk4"):
        raise ValueError(f"integrator: expected 'diffrax' or 'rk4' (choose an 'auto' step with "
                         f"choose_rk4_step first), got {integrator!r}")
    mesh = _mesh(devices)
    sharded = NamedSharding(mesh, PartitionSpec("samples"))
    replicated = NamedSharding(mesh, PartitionSpec())
    model_r, problem_r, levels_r = jax.device_put((model, problem, jnp.asarray(levels_m, dtype=float)), replicated)
    if guidance is not None:
        guidance_r = jax.device_put(guidance, replicated)
        program = _guided_batch_jit
        integrator = "guided"
    elif integrator == "rk4":
        lanes = default_lanes(mesh.devices.flat) if lanes is None else int(lanes)
        program = _sharded_lanes_batch(mesh, lanes, state_form)
    else:
        program = functools.partial(_batch, integrator=integrator, rk4_dt_s=float(rk4_dt_s))
    compiled: dict[tuple, Callable] = {}
    # A background thread may build a shape's program (prepare) while this one launches.
    building = threading.Lock()

    def arguments(indices: np.ndarray, dt_s: float | None) -> tuple:
        global_indices = jax.make_array_from_callback(indices.shape, sharded, lambda idx: indices[idx])
        if integrator == "guided":
            return (model_r, problem_r, guidance_r, levels_r, global_indices)
        if integrator == "rk4":
            step = jax.device_put(jnp.asarray(float(rk4_dt_s if dt_s is None else dt_s), dtype=float), replicated)
            return (model_r, problem_r, levels_r, step, global_indices)
        return (model_r, problem_r, levels_r, global_indices)

    def build(shape: tuple, args: tuple) -> None:
        with building:
            if shape in compiled:
                return
            if integrator == "guided":
                # Kept as the rk4 batch is: tracing the closed loop of every sample (the
                # law, its predictor and the predictor's derivative) takes seconds.
                compiled[shape] = cached_program(_guided_batch, _guided_batch_jit, args, name="dispersion-guided")
            elif integrator == "rk4":
                # Kept on disk when the persistent cache is on (the CLI): a repeated run
                # loads the executable instead of tracing the program again.
                compiled[shape] = compile_cached(program, args, _OUTPUT_STRUCTURE, name="dispersion-rk4",
                                                 extra=f"lanes={lanes} form={state_form}")

    def launch(indices: np.ndarray, dt_s: float | None = None):
        """Dispatch the batch (JAX runs it asynchronously); :func:`fetch` waits for it.
        ``dt_s``: the rk4 path's step for this batch (default: ``rk4_dt_s``), s."""
        indices = np.asarray(indices, dtype=np.int64)
        args = arguments(indices, dt_s)
        if indices.shape not in compiled:
            build(indices.shape, args)
        return compiled.get(indices.shape, program)(*args)

    def prepare(batch: int) -> None:
        """Build (compile, or load where kept) the program for batches of ``batch``
        samples without running it: a caller may do this on another thread while it does
        other work (XLA compiles without holding Python's lock)."""
        build((batch,), arguments(np.zeros(batch, dtype=np.int64), None))

    # Several processes: one program copies every output to every device (all-gathers),
    # and each process reads its own copy; one collective per batch, not one per leaf.
    gather = jax.jit(lambda tree: tree, out_shardings=replicated) if jax.process_count() > 1 else None

    def fetch(out):
        if gather is not None:
            return jax.tree.map(lambda x: np.asarray(x.addressable_data(0)), gather(out))
        return jax.device_get(out)

    def run(indices: np.ndarray):
        return fetch(launch(indices))

    run.launch, run.fetch, run.prepare = launch, fetch, prepare
    return run, mesh.devices.size


class SharedFixedStepBatches:
    """The rk4 batch program of one run, shared by its step check and the run itself.

    ``integrator = "auto"`` chooses the step (:func:`~edla_jax.dispersion.choose_rk4_step`)
    by flying a few samples with the adaptive solver and then with the fixed-step
    integrator. Built by this class, the fixed-step flights of the check are the run's
    own first batch, through the run's own program: :meth:`start` builds that program
    (compiles it, or loads it where it is kept) on a background thread while the check
    flies its adaptive reference; :meth:`__call__` flies the first batch at a candidate
    step (one program for every step: the step is its argument) and keeps it, and
    :meth:`first_output` hands it to :func:`run_samples` when that step is the one
    chosen, so the run does not fly it again. The first batch's samples are the run's
    samples ``0 .. min(batch, samples) - 1``, padded as the run pads them.

    In several processes (:mod:`edla_jax.distributed`) the check flies no batch (the
    program spans every process's devices, and a process that reads its choice from the
    cache would not join a check another flies): :meth:`__call__` answers None and the
    check takes its vmapped path; the run still uses the program.

    Args:
        model: the run's model.
        problem: the run's nominal problem; the flights are of ``problem`` wrapped by
            :func:`~edla_jax.dispersion.nominal_problem` (the attribute ``problem``).
        num_samples, batch_size: the run's sample count and batch size.
        levels_m, devices, lanes, state_form: as :func:`run_samples`.
    """

    def __init__(self, model: DispersionModel, problem: EntryProblem, num_samples: int, batch_size: int,
                 levels_m: np.ndarray, devices=None, lanes: int | None = None, state_form: str = "auto"):
        self.model, self.nominal, self.num_samples = model, problem, int(num_samples)
        self.problem = nominal_problem(problem, model)
        self.levels_m = np.asarray(levels_m, dtype=float)
        self.run, self.devices = make_batch_function(model, self.problem, "rk4", 1.0, self.levels_m, devices, lanes,
                                                     state_form)
        self.batch = batch_rows(batch_size, self.devices)
        self.first_indices = padded_indices(0, self.batch, self.num_samples)
        self._thread: threading.Thread | None = None
        self._kept: tuple[float, object, float] | None = None

    def require(self, model: DispersionModel, *, nominal: EntryProblem | None = None,
                problem: EntryProblem | None = None, num_samples: int | None = None, batch_size: int | None = None,
                levels_m: np.ndarray | None = None) -> None:
        """Raise ValueError unless this was built for the given model and for each of the
        other arguments given (the nominal problem, the wrapped one, the sample count, the
        batch size, the envelope levels)."""
        wrong = [name for name, ok in (
            ("model", self.model is model),
            ("problem", nominal is None or self.nominal is nominal),
            ("problem", problem is None or self.problem is problem),
            ("sample count", num_samples is None or self.num_samples == num_samples),
            ("batch size", batch_size is None or self.batch == batch_rows(batch_size, self.devices)),
            ("levels", levels_m is None or np.array_equal(self.levels_m, levels_m)),
        ) if not ok]
        if wrong:
            raise ValueError(f"shared: built for another {', '.join(dict.fromkeys(wrong))}")

    def start(self) -> None:
        """Build the batch program on a background thread (idempotent; nothing in several
        processes, where the check flies no batch)."""
        if self._thread is None and jax.process_count() == 1:
            self._thread = threading.Thread(target=self._prepare, name="edla-batch-compile", daemon=True)
            self._thread.start()

    def _prepare(self) -> None:
        try:
            self.run.prepare(self.batch)
        except Exception:  # launching builds it again in the caller, where an error is seen
            pass

    def __call__(self, dt_s: float, samples: int) -> dict[str, np.ndarray] | None:
        """The outcomes (name -> array, leading axis the sample) of samples
        ``0 .. samples - 1`` flown at step ``dt_s`` (s) in the run's first batch, or None
        when the first batch holds fewer samples or several processes run."""
        if samples > min(self.batch, self.num_samples) or jax.process_count() > 1:
            return None
        if self._thread is not None:
            self._thread.join()
        self._kept = None  # a rejected step's batch is not kept
        start = time.perf_counter()
        out = self.run.launch(self.first_indices, float(dt_s))
        _, outcome = self.run.fetch(out)
        self._kept = (float(dt_s), out, time.perf_counter() - start)
        return {name: value[:samples] for name, value in _leaves(outcome).items()}

    def first_output(self, dt_s: float) -> tuple[object, float] | None:
        """The first batch flown at ``dt_s`` (as :func:`make_batch_function`'s ``launch``
        returns it) and the seconds its flight took, or None if it was not the last
        flown; handed over once."""
        kept, self._kept = self._kept, None
        return kept[1:] if kept is not None and kept[0] == float(dt_s) else None


def batch_rows(batch_size: int, n_devices: int) -> int:
    """The samples of one compiled call: ``batch_size`` rounded up to a multiple of the
    device count."""
    return max(n_devices, -(-batch_size // n_devices) * n_devices)


def padded_indices(first: int, batch: int, num_samples: int) -> np.ndarray:
    """The indices of the batch that starts at sample ``first``: ``batch`` of them, the
    padding past the last sample repeating it (its outcomes are discarded)."""
    last = min(first + batch, num_samples) - 1
    return np.minimum(np.arange(first, first + batch), last)


@dataclass
class RunRecord:
    """The raw result of :func:`run_samples`: per-sample leaves (NumPy, leading axis the
    sample index 0..n-1) and timings."""

    inputs: dict[str, np.ndarray]
    outcomes: dict[str, np.ndarray]
    num_samples: int
    wall_time_s: float
    first_batch_s: float
    batches: int
    resumed_samples: int
    devices: int
    stopped_early: bool = False
    history: list[dict] = field(default_factory=list)


def _leaves(tree) -> dict[str, np.ndarray]:
    return {name: np.asarray(getattr(tree, name)) for name in tree.__dataclass_fields__
            if getattr(tree, name) is not None}


def _concat(parts: list[dict]) -> dict:
    if not parts:
        return {}
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def run_samples(
    model: DispersionModel,
    problem: EntryProblem,
    num_samples: int,
    batch_size: int,
    *,
    integrator: str = "diffrax",
    rk4_dt_s: float = 1.0,
    levels_m: np.ndarray | None = None,
    devices=None,
    done: Sequence[Batch] = (),
    on_batch: Callable[[Batch, int], None] | None = None,
    stop_rule: Callable[[dict[str, np.ndarray], dict[str, np.ndarray]], tuple[bool, dict]] | None = None,
    lanes: int | None = None,
    state_form: str = "auto",
    guidance: GuidedSimulation | None = None,
    shared: SharedFixedStepBatches | None = None,
) -> RunRecord:
    """Run samples ``0 .. num_samples-1`` in batches; see the module docstring.

    Args:
        done: the batches an earlier run finished (from sample 0, contiguous): they are
            kept and the run continues after them.
        on_batch: ``on_batch(batch, num_samples)`` after each batch (a checkpoint, a
            progress bar).
        stop_rule: called after each batch with the inputs and outcomes so far; returns
            (stop now?, a record for the convergence history) — adaptive stopping.
        lanes: rk4 only: trajectories in flight per device (default :func:`default_lanes`);
            it changes the speed, not the results.
        guidance: fly every sample with this guidance in the loop (see
            :func:`make_batch_function`).
        shared: the rk4 path: the program (and the first batch, where it was flown at
            ``rk4_dt_s``) of the step check that chose ``rk4_dt_s``; it must have been
            built for this run's model, problem, sample count, batch size and levels.
    """
    levels = np.zeros(2) if levels_m is None else np.asarray(levels_m, dtype=float)
    taken = None
    if shared is not None and integrator == "rk4" and guidance is None:
        shared.require(model, problem=problem, num_samples=num_samples, batch_size=batch_size, levels_m=levels)
        run, n_dev, batch = shared.run, shared.devices, shared.batch
        taken = shared.first_output(rk4_dt_s)
        launch = functools.partial(run.launch, dt_s=float(rk4_dt_s))
    else:
        run, n_dev = make_batch_function(model, problem, integrator, rk4_dt_s, levels, devices, lanes, state_form,
                                         guidance)
        batch = batch_rows(batch_size, n_dev)
        launch = run.launch
    done_inputs: list[dict] = []
    done_outcomes: list[dict] = []
    next_start = 0
    for b in done:
        if b.start != next_start or b.start >= num_samples:
            break
        keep = min(b.stop, num_samples) - b.start
        done_inputs.append({k: v[:keep] for k, v in b.inputs.items()})
        done_outcomes.append({k: v[:keep] for k, v in b.outcomes.items()})
        next_start = b.start + keep
    resumed = next_start
    # The check's first batch, unless it is among the finished ones; its flight's time
    # counts as this run's (the rates in the summary are of every sample flown).
    pending, carried_s = taken if taken is not None and not resumed else (None, 0.0)
    start_time = time.perf_counter()
    first_batch_s = float("nan")
    batches = 0
    history: list[dict] = []
    stopped = False

    def padded(first: int) -> np.ndarray:
        return padded_indices(first, batch, num_samples)

    while next_start < num_samples:
        stop = min(next_start + batch, num_samples)
        t0 = time.perf_counter()
        out = pending if pending is not None else launch(padded(next_start))
        # The next batch is dispatched before this one is fetched, so that the devices
        # integrate it while the host converts, checkpoints and reports this one (a
        # batch dispatched when the stopping rule then halts is discarded).
        pending = launch(padded(stop)) if stop < num_samples else None
        inputs, outcome = run.fetch(out)
        n = stop - next_start
        finished = Batch(next_start, stop, {k: v[:n] for k, v in _leaves(inputs).items()},
                         {k: v[:n] for k, v in _leaves(outcome).items()})
        finished.outcomes["status"] = np.where(model.out_of_range(finished.inputs["values"]),
                                               np.int32(TrajectoryStatus.invalid_input),
                                               finished.outcomes["status"]).astype(np.int32)
        if batches == 0:
            first_batch_s = time.perf_counter() - t0 + carried_s
        batches += 1
        done_inputs.append(finished.inputs)
        done_outcomes.append(finished.outcomes)
        next_start = stop
        if on_batch is not None:
            on_batch(finished, num_samples)
        if stop_rule is not None and next_start < num_samples:
            halt, record = stop_rule(_concat(done_inputs), _concat(done_outcomes))
            halt = bool(from_first(np.int32(bool(halt))))  # several processes: where process 0 stops
            history.append({"samples": next_start, **record})
            if halt:
                stopped = True
                break
    return RunRecord(
        inputs=_concat(done_inputs),
        outcomes=_concat(done_outcomes),
        num_samples=next_start,
        wall_time_s=time.perf_counter() - start_time + carried_s,
        first_batch_s=first_batch_s,
        batches=batches,
        resumed_samples=resumed,
        devices=n_dev,
        stopped_early=stopped,
        history=history,
    )
